"""Two posed images matched and triangulated (:func:`match_and_triangulate`), without the
pipeline's keyframe buffer, map or target; and the depth interval a keyframe pair's corners are
searched on (:func:`search_depth_range_m`), which the pipeline shares.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import cv2
import numpy as np

from hapticnav.common.arrays import as_gray_image, as_pose
from hapticnav.perception.camera_model import CameraIntrinsics
from hapticnav.perception.keyframes import Keyframe
from hapticnav.perception.matching import (
    MIN_SEARCH_DEPTH_M,
    MatchParams,
    MatchResult,
    match_keyframes,
    triangulate_match,
)
from hapticnav.perception.params import CornerParams
from hapticnav.perception.triangulation import TriangulationFilter, filter_points

#: LK refinement window of :func:`match_and_triangulate`, px (see
#: ``MatchParams.lk_refine_window_px``; off in the pipeline).
TWO_VIEW_REFINE_WINDOW_PX = 7


def search_depth_range_m(filter_params: TriangulationFilter) -> tuple[float, float]:
    """The depth interval whose epipolar segments LK's starting guesses are searched on, m:
    the triangulation filter's ``(min_depth_m, max_range_m)`` (a point outside it is rejected
    anyway; a range bounds the depth)."""
    return (max(filter_params.min_depth_m, MIN_SEARCH_DEPTH_M), filter_params.max_range_m)


@dataclass
class TwoViewResult:
    """Result of :func:`match_and_triangulate`.

    Attributes:
        p_W: (N, 3) world points of the inlier matches that pass the filters, m.
        uv_1: (N, 2) their pixels in image 1.
        uv_2: (N, 2) their pixels in image 2.
        match: the full :class:`MatchResult` (all tracks, masks, diagnostics).
    """

    p_W: np.ndarray
    uv_1: np.ndarray
    uv_2: np.ndarray
    match: MatchResult


def match_and_triangulate(
    image_1, image_2, K, X_WC1, X_WC2, *, K_2=None, **options
) -> TwoViewResult:
    """Match two posed grayscale images and triangulate the inlier matches.

    Args:
        image_1: uint8 grayscale image (H, W) seen from ``X_WC1``; its corners are tracked.
        image_2: uint8 grayscale image of the same size seen from ``X_WC2``.
        K: 3x3 intrinsic matrix (px) of the camera (of image 1 when ``K_2`` is given).
        X_WC1: 4x4 world-from-camera pose of image 1 (camera: x right, y down, z forward).
        X_WC2: 4x4 world-from-camera pose of image 2.
        K_2: optional 3x3 intrinsic matrix of image 2 when its camera differs from image 1's
            (e.g. a stereo rig whose principal points differ); image 2 is then resampled into
            ``K``'s pixel grid (the same rays: ``K K_2^-1`` is affine) before matching, and
            ``uv_2`` is returned in image 2's own pixels.
        **options: any field of :class:`CornerParams`, :class:`MatchParams` or
            :class:`TriangulationFilter` (e.g. ``max_corners=500``, ``ransac_method="fast"``,
            ``max_range_m=8.0``, ``z_floor_min_m=-inf``). Unlike the pipeline, corners are
            detected at full resolution (``downscale=1``) and LK's matches refined with a
            7 px window (``lk_refine_window_px=7``) unless these options are given.
            Corners are searched along their epipolar segments for depths in
            ``[min_depth_m, max_range_m]``: a point outside that interval is not found.

    Returns:
        A :class:`TwoViewResult` (empty arrays when nothing matches).
    """
    image_1 = as_gray_image(image_1, "image_1")
    image_2 = as_gray_image(image_2, "image_2")
    if image_1.shape != image_2.shape:
        raise ValueError(
            f"image_2 must have the shape of image_1 {image_1.shape}; got {image_2.shape}"
        )
    X_WC1 = as_pose(X_WC1, "X_WC1")
    X_WC2 = as_pose(X_WC2, "X_WC2")
    intrinsics = CameraIntrinsics.from_matrix(K, image_1.shape[1], image_1.shape[0])
    to_own_2 = None  # image-1-grid pixels -> image 2's own pixels (2x3 affine)
    if K_2 is not None:
        intrinsics_2 = CameraIntrinsics.from_matrix(K_2, image_2.shape[1], image_2.shape[0])
        if intrinsics_2 != intrinsics:
            to_grid = intrinsics.K @ np.linalg.inv(intrinsics_2.K)
            image_2 = cv2.warpAffine(
                image_2,
                to_grid[:2],
                (image_2.shape[1], image_2.shape[0]),
                flags=cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_CONSTANT,  # no made-up texture where image 2 ends
            )
            to_own_2 = (intrinsics_2.K @ np.linalg.inv(intrinsics.K))[:2]
    groups = {CornerParams: {}, MatchParams: {}, TriangulationFilter: {}}
    for name, value in options.items():
        for cls, values in groups.items():
            if name in {f.name for f in fields(cls)}:
                values[name] = value
                break
        else:
            allowed = sorted(f.name for cls in groups for f in fields(cls))
            raise ValueError(f"unknown option {name!r}; allowed: {allowed}")
    # Full-resolution corners unless asked otherwise: the pipeline detects on a half-size
    # image for its 30 Hz budget, but a corner found there can sit a pixel off the
    # full-resolution corner, on an edge along which LK's match slides (Middlebury Motorcycle:
    # 84 % of the points within 1 px of the true disparity with half-size corners, 93 % with
    # full-size ones; see docs/perception.md).
    groups[CornerParams].setdefault("downscale", 1)
    # ... and, for them, the small-window LK refinement (``MatchParams.lk_refine_window_px``).
    groups[MatchParams].setdefault("lk_refine_window_px", TWO_VIEW_REFINE_WINDOW_PX)
    corner_params = CornerParams(**groups[CornerParams])
    match_params = MatchParams(**groups[MatchParams])
    filter_params = TriangulationFilter(**groups[TriangulationFilter])
    for params in (corner_params, match_params, filter_params):
        params.validate("")  # the options as given: each error names the option alone
    corners = corner_params.detect(image_1)
    kf1 = Keyframe(time_s=0.0, gray=image_1, X_WC=X_WC1, corners=corners)
    kf2 = Keyframe(time_s=0.0, gray=image_2, X_WC=X_WC2)
    match = match_keyframes(
        kf1, kf2, intrinsics, match_params, depth_range_m=search_depth_range_m(filter_params)
    )
    if not match.ok:
        empty = np.zeros((0, 2))
        return TwoViewResult(p_W=np.zeros((0, 3)), uv_1=empty, uv_2=empty.copy(), match=match)
    uv_1, uv_2 = match.uv_1, match.uv_2
    triangulation = triangulate_match(kf1, kf2, match, intrinsics)
    keep = filter_points(triangulation, filter_params, focal_px=intrinsics.focal_mean_px)
    uv_2 = uv_2[keep]
    if to_own_2 is not None:
        uv_2 = uv_2 @ to_own_2[:, :2].T + to_own_2[:, 2]
    return TwoViewResult(p_W=triangulation.points_W[keep], uv_1=uv_1[keep], uv_2=uv_2, match=match)
