"""Image-target identification: descriptors of the target image matched in each camera image
with a RANSAC homography.

Paper, "Image-Target Localization": keypoints and descriptors of the target image are computed
off-line (SURF or BRIEF in the paper; here ORB, i.e. oriented FAST + rotated BRIEF, by default,
SIFT optionally; SURF is non-free in OpenCV); in each image they are matched "with a
RANSAC-based algorithm", and the target is "statistically identified" when the number of inliers
exceeds a threshold that "depends on the dimension and on the texture appearance of the target
(i.e. on the number of features extracted off-line ...)": 20 for a target with about 30
features. The detection's rays are localised by
:class:`~hapticnav.perception.target_localizer.TargetLocalizer`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from hapticnav.common.arrays import as_gray_image
from hapticnav.common.errors import (
    check,
    check_choice,
    check_fields,
    check_int,
    check_interval,
    check_nonnegative,
    check_positive,
    check_range,
    dotted,
)


@dataclass
class TargetParams:
    """Parameters of :class:`TargetDetector`."""

    # Descriptor: "orb" (default: binary, fast) or "sift" (an order of magnitude slower: too
    # slow for 30 Hz, offered for off-line use).
    feature: str = "orb"
    # Keypoints extracted off-line from the target image (ORB nfeatures / SIFT nfeatures).
    target_features: int = 500
    # The target image is described at these scales (a "collection of images of the desired
    # target", paper): ORB's own pyramid covers a 1.2^7 ~ 3.6x range per scale, so 0.5 extends
    # detection to targets seen ~2x farther, and 0.7 between them adds descriptors sampled
    # between the pyramid's levels (on procedural rooms' real photographs at 3.2-3.8 m: 18 of
    # 20 targets identified against 14 with [1.0, 0.5]). Keypoints are mapped back to
    # full-scale pixels; a scene keypoint counts once, for its closest template descriptor.
    target_scales: list[float] = field(default_factory=lambda: [1.0, 0.7, 0.5])
    # Keypoints extracted from each camera image.
    scene_features: int = 1000
    # ORB pyramid levels and scale factor (scale invariance range 1.2^7 ~ 3.6).
    orb_levels: int = 8
    orb_scale_factor: float = 1.2
    # ORB FAST threshold (intensity difference, grey levels 0..255). A rendered or photographed
    # target under room light has a fraction of its photograph's contrast (a dark photograph
    # such as a night launch pad keeps almost no corner above 20); ORB keeps the
    # ``scene_features`` strongest corners anyway, so a low threshold only widens the pool.
    orb_fast_threshold: int = 12
    # Lowe ratio test: best match kept if its distance < ratio * second-best distance.
    ratio: float = 0.8
    # RANSAC homography inlier threshold, px.
    ransac_reprojection_px: float = 4.0
    # Identification threshold on the homography inliers (identified when inliers exceed it).
    # 0 = automatic: derived from the target's keypoint count: max(min_inliers_floor,
    # ceil(min_inlier_fraction * n_target_keypoints)). The paper uses 20 for ~30 target
    # features (2/3), with SURF/BRIEF on a small logo; ORB extracts hundreds of keypoints on a
    # textured target and far fewer survive at a distance, hence a lower fraction with a floor
    # that chance matches do not reach. Counting each scene keypoint once, searches for a
    # photograph that is not in the image (960 renders of 20 procedural rooms, 10 real
    # photographs; 120 real-photo scenes with look-alikes) gave at most 6 inliers, and true
    # targets at 3.2-3.8 m 11-200; 15 is 2.5x the largest chance count.
    min_inliers: int = 0
    min_inlier_fraction: float = 0.03
    min_inliers_floor: int = 15
    # The projected target outline must cover at least this many pixels (area, px^2) ...
    min_area_px2: float = 100.0
    # ... and the homography must keep orientation (det of its 2x2 block > 0) and map the
    # target to a convex quadrilateral.
    # A windowed search (``detect(..., roi, upsample=2)``) on a target whose last outline's
    # larger side is below this many pixels draws the window at twice its size before the
    # keypoints are extracted, px (0 = never): a far target spans too few pixels for FAST's
    # corners at the image's own scale (a 1 m plate at 3.6 m is ~150 px wide at 752 px);
    # the feature budget follows the upsampled area, so the density is a full frame's.
    window_upsample_below_px: float = 200.0

    def validate(self, prefix: str = "target") -> None:
        """Check every value; raises ConfigError naming ``prefix.field``, value and range."""
        check_choice(dotted(prefix, "feature"), self.feature, ("orb", "sift"))
        names = ("target_features", "scene_features", "orb_levels", "orb_fast_threshold")
        check_fields(check_int, prefix, self, names, 1)
        check_interval(dotted(prefix, "orb_scale_factor"), self.orb_scale_factor, above=1)
        scales = self.target_scales
        check(bool(scales), dotted(prefix, "target_scales"), scales, "a non-empty list")
        for i, scale in enumerate(scales):
            check_interval(f"{dotted(prefix, 'target_scales')}[{i}]", scale, above=0, at_most=1)
        check_interval(dotted(prefix, "ratio"), self.ratio, above=0, at_most=1)
        check_positive(dotted(prefix, "ransac_reprojection_px"), self.ransac_reprojection_px)
        check_int(dotted(prefix, "min_inliers"), self.min_inliers, 0)
        check(
            self.min_inliers == 0 or self.min_inliers >= 4,
            dotted(prefix, "min_inliers"),
            self.min_inliers,
            "0 (automatic) or an integer >= 4 (homography)",
        )
        fraction = self.min_inlier_fraction
        check_range(dotted(prefix, "min_inlier_fraction"), fraction, 0.0, 1.0)
        check_int(dotted(prefix, "min_inliers_floor"), self.min_inliers_floor, 4)
        check_nonnegative(dotted(prefix, "min_area_px2"), self.min_area_px2)
        check_nonnegative(dotted(prefix, "window_upsample_below_px"), self.window_upsample_below_px)


@dataclass
class TargetDetection:
    """An identified target in one image.

    Attributes:
        centroid_uv: (2,) centroid of the inlier keypoints in the image, px (the paper's
            "center of mass of the matching keypoints").
        center_uv: (2,) the target image's centre mapped by the homography, px: the same
            physical point in every view (used by default for the observation ray).
        inliers: number of homography inliers.
        n_matches: number of ratio-test matches fed to RANSAC.
        homography: 3x3 homography from target-image pixels to image pixels.
        corners_uv: (4, 2) the target image's corners in the image, px.
        inlier_uv: (inliers, 2) the inlier keypoints in the image, px.
    """

    centroid_uv: np.ndarray
    center_uv: np.ndarray
    inliers: int
    n_matches: int
    homography: np.ndarray
    corners_uv: np.ndarray
    inlier_uv: np.ndarray


#: Smallest side of a search window of :meth:`TargetDetector.detect`, px (ORB ignores a 31 px
#: border of every pyramid level, so a smaller window holds almost no keypoints).
MIN_ROI_PX = 64
#: Smallest feature budget of a search window (a small window keeps enough keypoints for the
#: identification threshold).
MIN_ROI_FEATURES = 100


def _check_roi(roi, shape) -> tuple[int, int, int, int]:
    """``roi`` as four ints ``(u0, v0, u1, v1)`` inside an image of ``shape``; else ValueError."""
    try:
        values = [int(x) for x in roi]
        exact = all(float(x) == int(x) for x in roi)
    except (TypeError, ValueError, OverflowError) as error:
        raise ValueError(f"roi must be 4 integers (u0, v0, u1, v1); got {roi!r}") from error
    height, width = shape
    if len(values) != 4 or not exact:
        raise ValueError(f"roi must be 4 integers (u0, v0, u1, v1); got {roi!r}")
    u0, v0, u1, v1 = values
    if not (0 <= u0 and u1 <= width and 0 <= v0 and v1 <= height):
        raise ValueError(f"roi must lie inside the {width} x {height} image; got {values}")
    if u1 - u0 < MIN_ROI_PX or v1 - v0 < MIN_ROI_PX:
        raise ValueError(f"roi sides must be at least {MIN_ROI_PX} px; got {values}")
    return u0, v0, u1, v1


def _is_convex_quad(corners: np.ndarray) -> bool:
    """True if the 4 corners (in order) form a convex, non-degenerate quadrilateral."""
    edges = np.roll(corners, -1, axis=0) - corners
    following = np.roll(edges, -1, axis=0)
    cross = edges[:, 0] * following[:, 1] - edges[:, 1] * following[:, 0]
    return bool(np.all(cross > 0) or np.all(cross < 0))


#: Keypoints the target image needs at its largest scale (a homography needs 4 matches).
MIN_TARGET_KEYPOINTS = 4


class TargetTextureError(ValueError):
    """A target image with fewer than :data:`MIN_TARGET_KEYPOINTS` keypoints at its largest
    scale: nothing to identify it by (a plain or very smooth picture)."""


class TargetDetector:
    """Identifies a known planar target image in camera images.

    Args:
        target_gray_image: uint8 grayscale image of the target (computed once, off-line).
        params: detector parameters (default :class:`TargetParams`).

    Attributes:
        n_target_keypoints: keypoints found on the target image at its largest scale (the
            identification threshold is relative to it).
        threshold: identification threshold: a detection needs more inliers than this.
    """

    def __init__(self, target_gray_image: np.ndarray, params: TargetParams | None = None):
        self.params = params or TargetParams()
        image = as_gray_image(target_gray_image, "target_gray_image")
        p = self.params
        if p.feature == "orb":
            self._target_extractor = cv2.ORB_create(
                nfeatures=p.target_features,
                scaleFactor=p.orb_scale_factor,
                nlevels=p.orb_levels,
                fastThreshold=p.orb_fast_threshold,
            )
            self._scene_extractor = cv2.ORB_create(
                nfeatures=p.scene_features,
                scaleFactor=p.orb_scale_factor,
                nlevels=p.orb_levels,
                fastThreshold=p.orb_fast_threshold,
            )
            norm = cv2.NORM_HAMMING
        else:
            self._target_extractor = cv2.SIFT_create(nfeatures=p.target_features)
            self._scene_extractor = cv2.SIFT_create(nfeatures=p.scene_features)
            norm = cv2.NORM_L2
        self._norm = norm
        points, descriptor_sets, n_full_scale = [], [], 0
        for scale in p.target_scales:
            scaled = image
            if scale != 1.0:
                size = (
                    max(8, round(image.shape[1] * scale)),
                    max(8, round(image.shape[0] * scale)),
                )
                scaled = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
            keypoints, descriptors = self._target_extractor.detectAndCompute(scaled, None)
            if descriptors is None or len(keypoints) == 0:
                continue
            factor = np.array([image.shape[1] / scaled.shape[1], image.shape[0] / scaled.shape[0]])
            pts = (cv2.KeyPoint_convert(keypoints).astype(np.float64) + 0.5) * factor - 0.5
            points.append(pts.astype(np.float32))
            descriptor_sets.append(descriptors)
            if scale == max(p.target_scales):
                n_full_scale = len(keypoints)
        if n_full_scale < MIN_TARGET_KEYPOINTS:
            raise TargetTextureError(
                f"target_gray_image has too little texture: {n_full_scale} keypoints "
                f"found, at least {MIN_TARGET_KEYPOINTS} needed"
            )
        self._target_points = np.concatenate(points)
        self._target_descriptors = np.concatenate(descriptor_sets)
        height, width = image.shape
        self.target_size_px = (width, height)
        self._target_corners = np.array(
            [[-0.5, -0.5], [width - 0.5, -0.5], [width - 0.5, height - 0.5], [-0.5, height - 0.5]],
            np.float64,
        )
        self._target_center = np.array([(width - 1) / 2.0, (height - 1) / 2.0])
        self.n_target_keypoints = n_full_scale
        if p.min_inliers != 0:
            self.threshold = p.min_inliers
        else:
            self.threshold = max(
                p.min_inliers_floor, math.ceil(p.min_inlier_fraction * self.n_target_keypoints)
            )

    def detect(self, gray: np.ndarray, roi=None, upsample: int = 1) -> TargetDetection | None:
        """The target in ``gray`` (uint8 image), or None when it is not identified.

        Args:
            gray: uint8 grayscale image (H, W).
            roi: optional search window ``(u0, v0, u1, v1)`` (integer pixel bounds, half-open:
                columns ``u0..u1-1``, rows ``v0..v1-1``, inside the image, each side at least
                :data:`MIN_ROI_PX`): keypoints are extracted only there, with the scene
                feature budget scaled by the window's share of the image area (the keypoint
                density of a full-frame search, so the identification threshold keeps its
                meaning), at a cost roughly proportional to the area. Everything returned is
                in full-image pixels.
            upsample: 1, or 2 with a ``roi``: the window is resized to twice its size
                (bilinear) before the keypoints are extracted, with the feature budget of the
                resized area (see ``TargetParams.window_upsample_below_px``).
        """
        gray = as_gray_image(gray, "gray")
        if upsample not in (1, 2) or (upsample == 2 and roi is None):
            raise ValueError(f"upsample must be 1, or 2 with a roi; got {upsample!r}")
        u0 = v0 = 0
        image = gray
        n_features = self.params.scene_features
        if roi is not None:
            u0, v0, u1, v1 = _check_roi(roi, gray.shape)
            image = gray[v0:v1, u0:u1]
            share = upsample * upsample * (u1 - u0) * (v1 - v0) / float(gray.size)
            n_features = max(MIN_ROI_FEATURES, math.ceil(share * n_features))
            if upsample == 2:
                image = cv2.resize(image, None, fx=2.0, fy=2.0, interpolation=cv2.INTER_LINEAR)
        if self.params.feature == "orb":
            self._scene_extractor.setMaxFeatures(n_features)
        else:
            self._scene_extractor.setNFeatures(n_features)
        keypoints, descriptors = self._scene_extractor.detectAndCompute(image, None)
        if descriptors is None or len(keypoints) < self.threshold:
            return None
        if len(keypoints) < 2:
            return None
        # Two nearest scene descriptors of every target descriptor, in one vectorised call.
        distances, nearest = cv2.batchDistance(
            self._target_descriptors,
            descriptors,
            dtype=cv2.CV_32S if self._norm == cv2.NORM_HAMMING else cv2.CV_32F,
            normType=self._norm,
            K=2,
        )
        good = (nearest[:, 0] >= 0) & (distances[:, 0] < self.params.ratio * distances[:, 1])
        target_index = np.flatnonzero(good)
        scene_index = nearest[target_index, 0]
        # One match per scene keypoint (its closest target descriptor): the same physical point
        # described at several template scales would otherwise count several times as inliers.
        order = np.lexsort((distances[target_index, 0], scene_index))
        _, first = np.unique(scene_index[order], return_index=True)
        target_index, scene_index = target_index[order[first]], scene_index[order[first]]
        n_matches = len(target_index)
        if n_matches <= self.threshold:
            return None
        scene_points = cv2.KeyPoint_convert(keypoints).astype(np.float32)
        if upsample == 2:
            # Pixel centres: upsampled (x + 0.5) / 2 - 0.5 in the window.
            scene_points = (scene_points + 0.5) * 0.5 - 0.5
        if u0 or v0:
            scene_points += np.float32([u0, v0])
        source = self._target_points[target_index]
        destination = scene_points[scene_index]
        H, mask = cv2.findHomography(
            source, destination, cv2.USAC_MAGSAC, self.params.ransac_reprojection_px
        )
        if H is None or mask is None:
            return None
        inlier_mask = mask.reshape(-1).astype(bool)
        n_inliers = int(np.count_nonzero(inlier_mask))
        if n_inliers <= self.threshold:
            return None
        if np.linalg.det(H[:2, :2]) <= 0:
            return None
        corners = cv2.perspectiveTransform(self._target_corners.reshape(-1, 1, 2), H).reshape(4, 2)
        if not np.all(np.isfinite(corners)) or not _is_convex_quad(corners):
            return None
        if cv2.contourArea(corners.astype(np.float32)) < self.params.min_area_px2:
            return None
        center = cv2.perspectiveTransform(self._target_center.reshape(1, 1, 2), H).reshape(2)
        inlier_uv = destination[inlier_mask].astype(np.float64)
        return TargetDetection(
            centroid_uv=inlier_uv.mean(axis=0),
            center_uv=center,
            inliers=n_inliers,
            n_matches=n_matches,
            homography=H,
            corners_uv=corners,
            inlier_uv=inlier_uv,
        )
