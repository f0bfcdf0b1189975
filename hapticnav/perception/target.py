"""Image-target identification (descriptors + RANSAC homography) and ray-based localisation.

Paper, "Image-Target Localization": keypoints and descriptors of the target image are computed
off-line (SURF or BRIEF in the paper; here ORB, i.e. oriented FAST + rotated BRIEF, by default,
SIFT optionally; SURF is non-free in OpenCV); in each image they are matched "with a
RANSAC-based algorithm", and the target is "statistically identified" when the number of inliers
exceeds a threshold that "depends on the dimension and on the texture appearance of the target
(i.e. on the number of features extracted off-line ...)": 20 for a target with about 30
features. Then "the center of mass of the matching keypoints" gives an observation ray; the rays
are buffered and, once they have "a suitable spatial distribution", a least-squares point nearest
to all rays is the target; rays "far from the current estimation with respect to the
measurements' standard deviation" are discarded and the estimate repeated; new rays refine it.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import cv2
import numpy as np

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
from hapticnav.perception._validation import (
    as_gray_image,
    as_vector,
    finite,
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

    def __post_init__(self):
        self.validate(type(self).__name__)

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
        if n_full_scale < 4:
            raise ValueError(
                f"target_gray_image has too little texture: {n_full_scale} keypoints "
                f"found, at least 4 needed"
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


@dataclass
class LocalizerParams:
    """Parameters of :class:`TargetLocalizer`."""

    # Rays needed before the first estimate (paper: "a number of observation rays").
    min_rays: int = 5
    # "Suitable spatial distribution" (paper), both required: RMS angle of the rays about the
    # least-squares direction, deg ...
    min_spread_deg: float = 2.0
    # ... and largest distance between two ray origins, m.
    min_baseline_m: float = 0.2
    # A ray is discarded when its distance to the estimate exceeds this many standard
    # deviations of the other rays' distances (paper: "far from the current estimation with
    # respect to the measurements' standard deviation") ...
    reject_sigma: float = 3.0
    # ... and this absolute floor, m (so noise-free rays are never discarded).
    reject_floor_m: float = 0.01
    # Rays kept in the buffer (the oldest are dropped first).
    max_rays: int = 300
    # A ray without a range whose origin lies within this of the last buffered ray's origin
    # is not buffered, m (as the map's same-viewpoint guard: hovering in front of the target
    # must not flood the buffer with one viewpoint and squeeze out the spread; 0 = buffer
    # every ray). A ranged ray is always buffered: from the same viewpoint it still adds an
    # independent range, and the estimate does not rest on the spread.
    min_ray_spacing_m: float = 0.02
    # Weight of a ray's range residual against its perpendicular one, when the ray carries a
    # range (the target of known physical size, its outline's pose: see
    # :func:`plate_range_m`). A range from the outline's four corners (about 1 px each, on a
    # plate 100-300 px across) is several times less certain than the position across the
    # ray from its bearing: (1/4)^2 ~ 0.06. A ranged ray fixes the depth along itself, so
    # ``min_rays`` ranged rays give an estimate whatever their spread (an approach straight
    # at the target gives rays of almost one direction, which alone cannot place it).
    # 0 = rays only, the paper's method.
    range_weight: float = 0.06

    def __post_init__(self):
        self.validate(type(self).__name__)

    def validate(self, prefix: str = "localizer") -> None:
        """Check every value; raises ConfigError naming ``prefix.field``, value and range."""
        check_int(dotted(prefix, "min_rays"), self.min_rays, 2)
        check_int(dotted(prefix, "max_rays"), self.max_rays, self.min_rays)
        names = ("min_spread_deg", "min_baseline_m", "reject_floor_m", "min_ray_spacing_m")
        check_fields(check_nonnegative, prefix, self, names)
        check_range(dotted(prefix, "range_weight"), self.range_weight, 0.0, 1.0)
        check_positive(dotted(prefix, "reject_sigma"), self.reject_sigma)


def nearest_point_to_rays(
    origins: np.ndarray,
    dirs_unit: np.ndarray,
    ranges_m: np.ndarray | None = None,
    range_weight: float = 0.0,
    weights: np.ndarray | None = None,
) -> np.ndarray:
    """Least-squares point (3,) m minimising the summed squared distances to the rays.

    Solves ``sum_i (I - d_i d_i^T) p = sum_i (I - d_i d_i^T) o_i`` (lines, unit ``d_i``).
    With ``ranges_m`` (N,) (NaN where a ray has none) and ``range_weight`` w > 0, each ranged
    ray adds ``w (d_i . (p - o_i) - r_i)^2``: its range along itself. ``weights`` (N,) scale
    each ray's terms (default 1).
    """
    eye = np.eye(3)
    outer = dirs_unit[:, :, None] * dirs_unit[:, None, :]
    projectors = eye[None] - outer
    if weights is not None:
        projectors = projectors * weights[:, None, None]
    A = projectors.sum(axis=0)
    b = np.einsum("nij,nj->i", projectors, origins)
    if ranges_m is not None and range_weight > 0.0:
        ranged = np.isfinite(ranges_m)
        if ranged.any():
            d, o, r = dirs_unit[ranged], origins[ranged], ranges_m[ranged]
            k = range_weight * (np.ones(len(d)) if weights is None else weights[ranged])
            A = A + (k[:, None, None] * outer[ranged]).sum(axis=0)
            b = b + (k[:, None] * d * (np.einsum("ij,ij->i", d, o) + r)[:, None]).sum(axis=0)
    return np.linalg.solve(A, b)


def ray_distances(
    point: np.ndarray,
    origins: np.ndarray,
    dirs_unit: np.ndarray,
    ranges_m: np.ndarray | None = None,
    range_weight: float = 0.0,
    weights: np.ndarray | None = None,
) -> np.ndarray:
    """Distances (N,) m from ``point`` to the lines through ``origins`` along ``dirs_unit``;
    with ranges (as :func:`nearest_point_to_rays`), the residual
    ``sqrt(perpendicular^2 + w (along - r)^2)`` of each ranged ray; with ``weights``, each
    residual times ``sqrt(weight)``."""
    offset = point - origins
    along = np.einsum("ij,ij->i", offset, dirs_unit)
    squared = np.einsum("ij,ij->i", *(2 * [offset - along[:, None] * dirs_unit]))
    if ranges_m is not None and range_weight > 0.0:
        squared = squared + range_weight * np.nan_to_num((along - ranges_m) ** 2, nan=0.0)
    if weights is not None:
        squared = squared * weights
    return np.sqrt(squared)


#: An outline with a corner farther than this share of the image's larger side beyond the
#: image gives no range (:func:`plate_range_m`): its corners are extrapolated from keypoints
#: on the visible part, or the homography is degenerate, and a wrong scale there gives a
#: range far too short (a plate seen too near to be wholly in view).
OUTLINE_MAX_OUTSIDE_FRACTION = 0.1


def plate_range_m(corners_uv, size_m, camera_matrix, image_size_px=None) -> float:
    """Distance (m) from the camera to the centre of a planar rectangle of known size seen
    with its four corners at ``corners_uv`` (4, 2) px (top-left, top-right, bottom-right,
    bottom-left of the target image), by the planar pose (``cv2.SOLVEPNP_IPPE``) of the
    ``size_m`` (width, height) m rectangle; NaN when no pose is found, or, with
    ``image_size_px`` (width, height) given, when a corner lies beyond the image by more than
    ``OUTLINE_MAX_OUTSIDE_FRACTION`` of its larger side."""
    corners = np.asarray(corners_uv, np.float64).reshape(4, 2)
    if image_size_px is not None:
        width, height = float(image_size_px[0]), float(image_size_px[1])
        slack = OUTLINE_MAX_OUTSIDE_FRACTION * max(width, height)
        low, high = -0.5 - slack, np.array([width, height]) - 0.5 + slack
        if not (np.all(corners >= low) and np.all(corners <= high)):
            return math.nan
    w, h = 0.5 * float(size_m[0]), 0.5 * float(size_m[1])
    plate = np.array([[-w, -h, 0.0], [w, -h, 0.0], [w, h, 0.0], [-w, h, 0.0]])
    ok, _, tvec = cv2.solvePnP(
        plate,
        corners.reshape(4, 1, 2),
        np.asarray(camera_matrix, np.float64),
        None,
        flags=cv2.SOLVEPNP_IPPE,
    )
    if not ok or not np.all(np.isfinite(tvec)) or float(tvec[2, 0]) <= 0.0:
        return math.nan
    return float(np.linalg.norm(tvec))


def _weighted_median(points: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Per-coordinate weighted median (3,) of ``points`` (N, 3) with ``weights`` (N,)."""
    order = np.argsort(points, axis=0)
    cumulative = np.cumsum(weights[order], axis=0)
    half = 0.5 * cumulative[-1]
    rows = np.argmax(cumulative >= half, axis=0)
    return points[order[rows, np.arange(3)], np.arange(3)]


#: Ranges below this weigh as this, m (a ray from 10 cm would otherwise outweigh all others).
MIN_WEIGHT_RANGE_M = 0.3


class TargetLocalizer:
    """Least-squares intersection of buffered observation rays with iterative outlier rejection.

    Args:
        params: localiser parameters (default :class:`LocalizerParams`).
    """

    def __init__(self, params: LocalizerParams | None = None):
        self.params = params or LocalizerParams()
        self._origins: deque = deque(maxlen=self.params.max_rays)
        self._dirs: deque = deque(maxlen=self.params.max_rays)
        self._times: deque = deque(maxlen=self.params.max_rays)
        self._ranges: deque = deque(maxlen=self.params.max_rays)
        self._estimate: np.ndarray | None = None
        self._used = np.zeros(0, bool)
        self._dirty = False

    def __len__(self) -> int:
        """Number of buffered rays."""
        return len(self._origins)

    def clear(self) -> None:
        """Forget every ray and the estimate."""
        self._origins.clear()
        self._dirs.clear()
        self._times.clear()
        self._ranges.clear()
        self._estimate = None
        self._used = np.zeros(0, bool)
        self._dirty = False

    def add_ray(self, origin_W, dir_W, time_s: float, range_m: float | None = None) -> bool:
        """Buffer an observation ray: origin (3,) m (camera position) and direction (3,) in W,
        and optionally the target's range along it, m (None or NaN: a bearing only).

        Returns False (ray not buffered) when it has no range and its origin is within
        ``min_ray_spacing_m`` of the last buffered ray's origin.
        """
        origin = as_vector(origin_W, "origin_W")
        direction = as_vector(dir_W, "dir_W")
        norm = np.linalg.norm(direction)
        if norm <= 0.0:
            raise ValueError(f"dir_W must be a non-zero vector; got {direction.tolist()}")
        time_s = finite(time_s, "time_s")
        if range_m is None:
            range_m = math.nan
        elif math.isnan(float(range_m)):
            range_m = math.nan
        else:
            range_m = finite(range_m, "range_m")
            if range_m <= 0.0:
                raise ValueError(f"range_m must be > 0 m, None or NaN; got {range_m}")
        spacing = self.params.min_ray_spacing_m
        if spacing > 0 and self._origins and math.isnan(range_m):
            if np.linalg.norm(origin - self._origins[-1]) < spacing:
                return False
        self._origins.append(origin)
        self._dirs.append(direction / norm)
        self._times.append(time_s)
        self._ranges.append(float(range_m))
        self._dirty = True
        return True

    def rays(self) -> tuple[np.ndarray, np.ndarray]:
        """All buffered rays: origins (N, 3) m and unit directions (N, 3)."""
        if not self._origins:
            return np.zeros((0, 3)), np.zeros((0, 3))
        return np.array(self._origins), np.array(self._dirs)

    def ranges(self) -> np.ndarray:
        """The buffered rays' ranges (N,) m, NaN where a ray has none."""
        return np.array(self._ranges, float)

    def used_rays(self) -> tuple[np.ndarray, np.ndarray]:
        """The rays used by the current estimate (not discarded): origins, unit directions."""
        self.estimate()
        origins, dirs = self.rays()
        if len(self._used) != len(origins):
            return np.zeros((0, 3)), np.zeros((0, 3))
        return origins[self._used], dirs[self._used]

    def spread(self) -> tuple[float, float]:
        """Spread of the buffered rays: (RMS angle about the mean direction, deg; baseline, m).

        The angle is ``asin(sqrt(lambda_min / N))`` with ``lambda_min`` the smallest eigenvalue
        of ``sum (I - d d^T)``; the baseline is the largest distance between two origins.
        """
        origins, dirs = self.rays()
        return self._spread(origins, dirs)

    @staticmethod
    def _spread(origins, dirs) -> tuple[float, float]:
        n = len(origins)
        if n < 2:
            return 0.0, 0.0
        A = n * np.eye(3) - dirs.T @ dirs
        lam = max(float(np.linalg.eigvalsh(A)[0]), 0.0)
        angle = math.degrees(math.asin(min(1.0, math.sqrt(lam / n))))
        centred = origins - origins.mean(axis=0)
        # Extent of the origins along their principal axis (O(N); <= the largest pairwise
        # distance, and equal to it for origins on a line).
        _, _, vt = np.linalg.svd(centred, full_matrices=False)
        extent = centred @ vt[0]
        baseline = float(extent.max() - extent.min())
        return angle, baseline

    def estimate(self) -> tuple[np.ndarray | None, int]:
        """Target position (3,) m, or None before the rays' spread suffices; and rays used.

        Re-estimates from all buffered rays when rays were added: rays far from a robust first
        guess are set aside (``reject_sigma`` robust standard deviations); then the
        least-squares point, and the ray farthest from it is discarded while its distance
        exceeds ``reject_sigma`` standard deviations (RMS) of the other rays' distances and
        ``reject_floor_m``; repeated until no ray is discarded (at least ``min_rays`` kept).
        """
        if not self._dirty:
            return (None if self._estimate is None else self._estimate.copy()), int(
                self._used.sum()
            )
        self._dirty = False
        p = self.params
        origins, dirs = self.rays()
        ranges = self.ranges() if p.range_weight > 0.0 else np.full(len(origins), np.nan)
        w = p.range_weight
        n = len(origins)
        self._estimate = None
        self._used = np.zeros(n, bool)
        if n < p.min_rays:
            return None, 0
        angle, baseline = self._spread(origins, dirs)
        spread_ok = angle >= p.min_spread_deg and baseline >= p.min_baseline_m
        if not spread_ok and np.count_nonzero(np.isfinite(ranges)) < p.min_rays:
            return None, 0
        weights = self._weights(ranges)
        used = self._robust_initial_inliers(origins, dirs, ranges, weights)
        if np.count_nonzero(used) < p.min_rays:
            used = np.ones(n, bool)
        for _ in range(n):
            index = np.flatnonzero(used)
            try:
                point = nearest_point_to_rays(
                    origins[index], dirs[index], ranges[index], w, weights[index]
                )
            except np.linalg.LinAlgError:
                return None, 0
            distances = ray_distances(
                point, origins[index], dirs[index], ranges[index], w, weights[index]
            )
            if len(index) <= p.min_rays:
                break
            worst = int(np.argmax(distances))
            others = np.delete(distances, worst)
            sigma = float(np.sqrt(np.mean(others**2)))
            if distances[worst] > max(p.reject_sigma * sigma, p.reject_floor_m):
                used[index[worst]] = False
            else:
                break
        index = np.flatnonzero(used)
        point = nearest_point_to_rays(origins[index], dirs[index], ranges[index], w, weights[index])
        angle, _ = self._spread(origins[index], dirs[index])
        if angle < p.min_spread_deg and np.count_nonzero(np.isfinite(ranges[index])) < p.min_rays:
            return None, 0
        self._estimate = point
        self._used = used
        return point.copy(), int(used.sum())

    @staticmethod
    def _weights(ranges: np.ndarray) -> np.ndarray:
        """Inverse-variance weights of the rays: a ray's bearing and its range are both
        uncertain in proportion to the distance (a pixel subtends ``r / f``; the outline's
        scale error is a share of ``r``), so ``1 / r^2``, with ``r`` a ray's range, or the
        rays' median range where it has none (all 1 without ranges). Near views, which are
        far more precise, then dominate far ones."""
        ranged = np.isfinite(ranges)
        if not ranged.any():
            return np.ones(len(ranges))
        r = np.where(ranged, ranges, np.median(ranges[ranged]))
        r = np.maximum(r, MIN_WEIGHT_RANGE_M)
        w = 1.0 / (r * r)
        return w / w.max()

    def _robust_initial_inliers(
        self, origins: np.ndarray, dirs: np.ndarray, ranges: np.ndarray, weights: np.ndarray
    ) -> np.ndarray:
        """Rays consistent with a robust first guess (median of pairwise ray midpoints, or
        the weighted median of the ranged rays' points when at least ``min_rays`` carry a
        range).

        A least-squares start can be dragged far along the viewing direction by a few gross
        outliers (depth is the poorly constrained direction), after which inliers and outliers
        have similar distances; the median of up to 256 pairwise "intersections" (pairs with
        at least 1 deg between them; fixed seed, so results are reproducible) is not.
        """
        p = self.params
        n = len(origins)
        ranged = np.isfinite(ranges)
        if np.count_nonzero(ranged) >= p.min_rays:
            points = origins[ranged] + ranges[ranged, None] * dirs[ranged]
            guess = _weighted_median(points, weights[ranged])
            return self._consistent(guess, origins, dirs, ranges, weights)
        rng = np.random.default_rng(0)
        n_pairs = min(256, n * (n - 1) // 2)
        i = rng.integers(0, n, size=4 * n_pairs)
        j = rng.integers(0, n, size=4 * n_pairs)
        cos = np.einsum("ij,ij->i", dirs[i], dirs[j])
        keep = (i != j) & (cos < math.cos(math.radians(1.0)))
        i, j = i[keep][:n_pairs], j[keep][:n_pairs]
        if len(i) == 0:
            return np.ones(n, bool)
        d1, d2, w = dirs[i], dirs[j], origins[i] - origins[j]
        b = np.einsum("ij,ij->i", d1, d2)
        d = np.einsum("ij,ij->i", d1, w)
        e = np.einsum("ij,ij->i", d2, w)
        denominator = 1.0 - b * b
        s = (b * e - d) / denominator
        t = (e - b * d) / denominator
        midpoints = 0.5 * (origins[i] + s[:, None] * d1 + origins[j] + t[:, None] * d2)
        guess = np.median(midpoints, axis=0)
        return self._consistent(guess, origins, dirs, ranges, weights)

    def _consistent(self, guess, origins, dirs, ranges, weights) -> np.ndarray:
        """Rays within ``reject_sigma`` robust standard deviations of ``guess``."""
        p = self.params
        distances = ray_distances(guess, origins, dirs, ranges, p.range_weight, weights)
        sigma = 1.4826 * float(np.median(distances))
        return distances <= max(p.reject_sigma * sigma, p.reject_floor_m)

    def residual_rms_m(self) -> float:
        """RMS distance (m) of the used rays to the estimate (NaN without an estimate)."""
        estimate, _ = self.estimate()
        if estimate is None:
            return math.nan
        origins, dirs = self.used_rays()
        return float(np.sqrt(np.mean(ray_distances(estimate, origins, dirs) ** 2)))
