"""Keyframe matching: pyramidal Lucas-Kanade, RANSAC on the epipolar constraint, known-pose gate.

Paper, "Obstacle Localization": the keypoints of the first keyframe are matched into the second
"using a Pyramidal Lucas-Kanade algorithm [14]"; outliers are reduced by "a RANSAC-based outlier
rejection algorithm on the epipolar constraint [17]"; then normalised image coordinates are
computed. Here:

1. ``cv2.calcOpticalFlowPyrLK`` tracks the first keyframe's corners into the second image, and
   back (forward-backward check: a track is kept if it returns within ``fb_max_error_px``).
2. ``cv2.findEssentialMat`` with a USAC variant (MAGSAC++ or USAC_FAST; plain RANSAC at
   p = 0.999 is slow with many outliers) on normalised coordinates rejects matches off the
   estimated epipolar geometry.
3. The relative pose is known from the odometry, so the essential matrix ``E = [t]x R`` of the
   two poses gates every match by its Sampson distance (converted to pixels).

Too few points never raise: the result is simply empty (``ok`` False) with the reason in
``diagnostics``.
"""

from __future__ import annotations

import math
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
    dotted,
)
from hapticnav.common.rotation import skew
from hapticnav.perception.camera_model import CameraIntrinsics, relative_pose
from hapticnav.perception.epipolar_search import (
    epipolar_segments,
    lk_levels_for_residual,
    pyramid_level,
    search_segments,
)
from hapticnav.perception.keyframes import Keyframe
from hapticnav.perception.triangulation import Triangulation, TriangulationFilter, triangulate_rays

#: Nearest depth searched when the triangulation filter's minimum depth is 0, m (the segment
#: is clipped to the image anyway, so any small value searches the same pixels).
MIN_SEARCH_DEPTH_M = 1e-3

#: ``ransac_method`` names accepted by :class:`MatchParams` and the OpenCV flag of each.
RANSAC_METHODS = {
    "magsac": cv2.USAC_MAGSAC,
    "fast": cv2.USAC_FAST,
    "accurate": cv2.USAC_ACCURATE,
    "ransac": cv2.RANSAC,
    "none": None,
}

#: ``lk_initial_guess`` values accepted by :class:`MatchParams`.
LK_INITIAL_GUESSES = ("epipolar_search", "depth_prior", "none")


@dataclass
class MatchParams:
    """Parameters of :func:`match_keyframes` (all pixel quantities at full resolution)."""

    # Side of the LK search window, px (OpenCV default 21; 11 costs a quarter of it: LK is
    # the largest cost of the map update, and the depth-prior starting guess leaves LK only a
    # small residual motion to find. Replayed default-scenario flight: 15 -> 11 px halves the
    # LK time for precision 0.998 -> 0.994, recall 0.81 -> 0.79).
    lk_window_px: int = 11
    # After LK, a second pass at full resolution only, from LK's result, with this smaller
    # window, px (0 = off). A corner on an object's outline has its window straddling the
    # object and what lies behind it, which moves differently; the larger window's match
    # drifts towards the dominant side by a pixel or two, the smaller one much less
    # (Middlebury Motorcycle, full-resolution corners: 11 px alone 89.9 % of the points within
    # 1 px of the true disparity, 11 then 7 px 93.1 %). Skipped where the small window leaves
    # either image. Off here (the pipeline: with its half-resolution corners it gained little,
    # 83 -> 84 %, for one more LK call a frame, and it changes the default flight's map);
    # match_and_triangulate, which detects full-resolution corners, turns it on (7 px).
    lk_refine_window_px: int = 0
    # Number of pyramid levels used by LK (3 = levels 0..2, i.e. cv2 maxLevel=2); each level
    # doubles the trackable motion (~window/2 * 2^(levels-1) ~ 30 px here).
    lk_levels: int = 3
    # LK iteration stop: at most this many iterations per level...
    lk_max_iterations: int = 10
    # ... or when the update is below this many pixels.
    lk_epsilon_px: float = 0.03
    # LK tracks whose minimum eigenvalue of the spatial gradient matrix is below this are
    # dropped (cv2 minEigThreshold, normalised by the window area; OpenCV default 1e-4).
    lk_min_eigen_threshold: float = 1e-4
    # LK's starting guess in the second image, from the known relative pose:
    # "epipolar_search" (default): a corner with a per-corner depth estimate starts where that
    # depth puts it; every other corner is searched along its epipolar segment for the depth
    # interval (the triangulation filter's [min_depth_m, max_range_m] in the pipeline and in
    # match_and_triangulate), clipped to the image, on a coarse pyramid level (see
    # hapticnav.perception.epipolar_search); the backward track of the forward-backward check
    # is searched the same way, independently. "depth_prior": every corner without a
    # per-corner depth starts where ``depth_prior_m`` puts it (one depth for all: only for
    # scenes of known depth). "none": zero-motion start (the pyramid alone must reach the
    # whole motion).
    lk_initial_guess: str = "epipolar_search"
    # Depth of the "depth_prior" starting guess, m (inf = rotation-only prediction); also
    # the fallback depth of the pipeline's target search window.
    depth_prior_m: float = 2.0
    # Pyramid level of the epipolar search (0 = full resolution; 2 = a quarter, where a
    # 741 px wide image is 185 px: the search costs 1/16 of full resolution and its guess is
    # within about 4 px, which LK's pyramid recovers; see lk_levels_for_residual).
    search_level: int = 2
    # Side of the patch compared along the segment at that level, px (odd; 7 at level 2 =
    # 28 px at full resolution).
    search_patch_px: int = 7
    # Spacing of the patches sampled along the segment at that level, px.
    search_step_px: float = 1.0
    # A corner whose best normalised cross-correlation along its segment is below this is not
    # tracked (no part of its segment looks like it: occluded, or outside the depth interval).
    search_min_ncc: float = 0.5
    # Distinctiveness of the best match along the segment: it must beat the best score
    # farther than a patch from it by this share of what that runner-up lacks to a perfect
    # score, ``best - second >= margin * (1 - second)`` (0 = off): a repeated pattern along
    # the segment is ambiguous and is not tracked.
    search_min_margin: float = 0.1
    # Forward-backward check: a track is kept if tracking it back lands within this many
    # pixels of where it started, for an image of ``fb_reference_diagonal_px``; on a larger
    # image the threshold grows with the diagonal (the same fraction of the image: its blur
    # and its motions are as many pixels larger), on a smaller one it stays (LK's sub-pixel
    # noise does not shrink with the image).
    fb_max_error_px: float = 1.0
    # Image diagonal at which ``fb_max_error_px`` applies, px (the paper's 752 x 480 camera).
    fb_reference_diagonal_px: float = 892.2
    # Epipolar RANSAC variant: "magsac" (USAC MAGSAC++), "fast" (USAC_FAST), "accurate",
    # "ransac" (plain, slow with many outliers) or "none" (skip the step and
    # rely on the known-pose gate only).
    ransac_method: str = "magsac"
    # RANSAC inlier threshold on the epipolar distance, px (converted to normalised
    # coordinates by the mean focal length).
    ransac_threshold_px: float = 1.0
    # RANSAC confidence (probability that the returned model is outlier-free).
    ransac_confidence: float = 0.999
    # RANSAC iteration cap.
    ransac_max_iterations: int = 1000
    # Gate on the known essential matrix from the two poses: a match is kept when its Sampson
    # distance is below this many pixels (0 disables the gate). It absorbs odometry error, so
    # it is looser than the RANSAC threshold.
    known_pose_gate_px: float = 2.0
    # The known-pose gate is skipped when the baseline is below this, m (E is then ill-posed).
    known_pose_min_baseline_m: float = 1e-3
    # Fewer surviving matches than this = "no matches": the pair fails (the 5-point solver
    # needs 5; 8 gives a margin).
    min_matches: int = 8

    def validate(self, prefix: str = "matching") -> None:
        """Check every value; raises ConfigError naming ``prefix.field``, value and range."""
        check_int(dotted(prefix, "lk_window_px"), self.lk_window_px, 3)
        refine = self.lk_refine_window_px
        check_int(dotted(prefix, "lk_refine_window_px"), refine, 0)
        check(
            refine == 0 or refine >= 3,
            dotted(prefix, "lk_refine_window_px"),
            refine,
            "0 (off) or an integer >= 3",
        )
        check_fields(check_int, prefix, self, ("lk_levels", "lk_max_iterations"), 1)
        check_fields(check_positive, prefix, self, ("lk_epsilon_px", "lk_min_eigen_threshold"))
        check_choice(dotted(prefix, "lk_initial_guess"), self.lk_initial_guess, LK_INITIAL_GUESSES)
        check_interval(dotted(prefix, "depth_prior_m"), self.depth_prior_m, above=0, inf=True)
        check_int(dotted(prefix, "search_level"), self.search_level, 0, 6)
        patch = self.search_patch_px
        check_int(dotted(prefix, "search_patch_px"), patch, 3)
        check(patch % 2 == 1, dotted(prefix, "search_patch_px"), patch, "an odd integer >= 3")
        check_positive(dotted(prefix, "search_step_px"), self.search_step_px)
        check_interval(dotted(prefix, "search_min_ncc"), self.search_min_ncc, at_least=-1, below=1)
        margin = self.search_min_margin
        check_interval(dotted(prefix, "search_min_margin"), margin, at_least=0, below=1)
        check_fields(check_positive, prefix, self, ("fb_max_error_px", "fb_reference_diagonal_px"))
        check_choice(dotted(prefix, "ransac_method"), self.ransac_method, list(RANSAC_METHODS))
        check_positive(dotted(prefix, "ransac_threshold_px"), self.ransac_threshold_px)
        confidence = self.ransac_confidence
        check_interval(dotted(prefix, "ransac_confidence"), confidence, above=0, below=1)
        check_int(dotted(prefix, "ransac_max_iterations"), self.ransac_max_iterations, 1)
        names = ("known_pose_gate_px", "known_pose_min_baseline_m")
        check_fields(check_nonnegative, prefix, self, names)
        check_int(dotted(prefix, "min_matches"), self.min_matches, 5)


@dataclass
class MatchDiagnostics:
    """Counts at every stage of :func:`match_keyframes` (and why it failed, if it did)."""

    n_corners: int = 0  # corners of the first keyframe
    n_tracked: int = 0  # LK forward status OK and inside the second image
    n_fb_ok: int = 0  # ... and passing the forward-backward check
    n_ransac_inliers: int = 0  # ... and inliers of the estimated essential matrix
    n_gate_inliers: int = 0  # ... and within the known-pose Sampson gate (= final inliers)
    failure: str = ""  # empty on success, else a short reason


@dataclass
class MatchResult:
    """Matches between two keyframes.

    Attributes:
        pts1: (M, 2) float64 pixels in the first keyframe of tracks passing the
            forward-backward check.
        pts2: (M, 2) float64 pixels of the same tracks in the second keyframe.
        inliers: (M,) bool, True for matches that also pass RANSAC and the known-pose gate.
        E_estimated: the RANSAC essential matrix (3x3, ``x2^T E x1 = 0`` on normalised
            coordinates), or None when RANSAC was skipped or failed.
        diagnostics: counts per stage.
        track_index: (M,) int, the row of each match among the forward tracks
            (:attr:`ForwardTracks.p0`) it comes from.
    """

    pts1: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    pts2: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    inliers: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    E_estimated: np.ndarray | None = None
    diagnostics: MatchDiagnostics = field(default_factory=MatchDiagnostics)
    track_index: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    @property
    def ok(self) -> bool:
        """True when the pair produced inlier matches (``diagnostics.failure`` empty)."""
        return not self.diagnostics.failure

    @property
    def n_inliers(self) -> int:
        """Number of inlier matches."""
        return int(np.count_nonzero(self.inliers))

    @property
    def uv_1(self) -> np.ndarray:
        """(N, 2) inlier pixels in the first image."""
        return self.pts1[self.inliers]

    @property
    def uv_2(self) -> np.ndarray:
        """(N, 2) inlier pixels in the second image."""
        return self.pts2[self.inliers]


def essential_from_poses(X_WC1, X_WC2) -> np.ndarray:
    """Essential matrix with ``x2^T E x1 = 0`` for normalised points ``x1``, ``x2`` (3-vectors).

    With ``X_C2C1 = (R, t)`` (so ``p_C2 = R p_C1 + t``), ``E = [t]x R`` (OpenCV's convention);
    ``t`` is normalised to unit length (E is defined up to scale). Returns zeros if the two
    camera positions coincide.
    """
    X_C2C1 = relative_pose(X_WC2, X_WC1)
    R, t = X_C2C1[:3, :3], X_C2C1[:3, 3]
    norm = np.linalg.norm(t)
    if norm == 0.0:
        return np.zeros((3, 3))
    return skew(t / norm) @ R


def sampson_distance_px(F: np.ndarray, pts1_px: np.ndarray, pts2_px: np.ndarray) -> np.ndarray:
    """Sampson distance (N,) px of pixel matches to the fundamental matrix ``F`` (``x2^T F x1``).

    ``d = |x2^T F x1| / sqrt((F x1)_1^2 + (F x1)_2^2 + (F^T x2)_1^2 + (F^T x2)_2^2)``: the
    first-order geometric distance of the match to the epipolar constraint, in pixels: the
    smallest joint displacement of both points that satisfies it (an error of ``e`` px in one
    image only gives ~``e / sqrt(2)``).
    """
    n = len(pts1_px)
    x1 = np.column_stack((pts1_px, np.ones(n)))
    x2 = np.column_stack((pts2_px, np.ones(n)))
    Fx1 = x1 @ F.T
    Ftx2 = x2 @ F
    numerator = np.abs(np.einsum("ij,ij->i", x2, Fx1))
    denominator = np.sqrt(Fx1[:, 0] ** 2 + Fx1[:, 1] ** 2 + Ftx2[:, 0] ** 2 + Ftx2[:, 1] ** 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        distance = numerator / denominator
    distance[~np.isfinite(distance)] = np.inf
    return distance


def fundamental_from_essential(E: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
    """Fundamental matrix ``F = K^-T E K^-1`` (pixels) of a camera with one set of intrinsics."""
    K_inv = np.linalg.inv(intrinsics.K)
    return K_inv.T @ E @ K_inv


def predict_pixels(
    intrinsics: CameraIntrinsics, X_WC_from, X_WC_to, pixels, depths_m
) -> np.ndarray:
    """Where ``pixels`` (N, 2) of one camera appear in another, for given depths (N,) m.

    Each pixel is back-projected at its depth (camera-frame z; ``inf`` = a point at infinity,
    i.e. the rotation-only homography) and projected into the other camera. Points that land
    behind the other camera keep their input position. Returns (N, 2) float64 pixels.
    """
    uv = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    if not np.all(np.isfinite(uv)):
        raise ValueError(f"pixels must be finite; got {np.count_nonzero(~np.isfinite(uv))} NaN/inf")
    depths = np.broadcast_to(np.asarray(depths_m, dtype=np.float64), (len(uv),))
    X_to_from = relative_pose(X_WC_to, X_WC_from)
    R, t = X_to_from[:3, :3], X_to_from[:3, 3]
    k = intrinsics
    # The normalised rays [x_n, y_n, 1] (CameraIntrinsics.normalize), written in place.
    rays = np.empty((len(uv), 3))
    np.subtract(uv[:, 0], k.cx, out=rays[:, 0])
    rays[:, 0] /= k.fx
    np.subtract(uv[:, 1], k.cy, out=rays[:, 1])
    rays[:, 1] /= k.fy
    rays[:, 2] = 1.0
    finite_depth = np.isfinite(depths)
    # p_to = R (z ray) + t; divide by z: R ray + t / z (t / z -> 0 at infinity).
    inverse_depth = np.where(finite_depth, 1.0 / np.where(finite_depth, depths, 1.0), 0.0)
    p = rays @ R.T + inverse_depth[:, None] * t
    mapped = uv.copy()  # points behind the other camera keep their input position
    ahead = p[:, 2] > 1e-9
    # CameraIntrinsics.project of the points ahead.
    with np.errstate(divide="ignore", invalid="ignore"):
        u = k.fx * p[:, 0] / p[:, 2] + k.cx
        v = k.fy * p[:, 1] / p[:, 2] + k.cy
    np.copyto(mapped[:, 0], u, where=ahead)
    np.copyto(mapped[:, 1], v, where=ahead)
    return mapped


def _predict(
    points: np.ndarray, intrinsics: CameraIntrinsics, X_WC_from, X_WC_to, depths_m
) -> np.ndarray:
    """LK starting guess (N,1,2 float32) in the other image, clamped into the image."""
    mapped = predict_pixels(intrinsics, X_WC_from, X_WC_to, points.reshape(-1, 2), depths_m)
    mapped[:, 0] = np.clip(mapped[:, 0], 0.0, intrinsics.width - 1.0)
    mapped[:, 1] = np.clip(mapped[:, 1], 0.0, intrinsics.height - 1.0)
    return mapped.reshape(-1, 1, 2).astype(np.float32)


def _lk(image_from, image_to, points, params: MatchParams, initial=None, levels=None):
    """Track ``points`` (N,1,2 float32) from ``image_from`` into ``image_to``: (points, ok).

    ``initial`` (N,1,2 float32), if given, is the starting guess in ``image_to``; ``levels``
    the pyramid levels (default ``params.lk_levels``).
    """
    criteria = (
        cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT,
        params.lk_max_iterations,
        params.lk_epsilon_px,
    )
    flags = 0 if initial is None else cv2.OPTFLOW_USE_INITIAL_FLOW
    tracked, status, _ = cv2.calcOpticalFlowPyrLK(
        image_from,
        image_to,
        points,
        None if initial is None else initial.copy(),
        winSize=(params.lk_window_px, params.lk_window_px),
        maxLevel=(levels or params.lk_levels) - 1,
        criteria=criteria,
        minEigThreshold=params.lk_min_eigen_threshold,
        flags=flags,
    )
    ok = status.reshape(-1).astype(bool)
    refine = params.lk_refine_window_px
    if refine and refine < params.lk_window_px and len(points):
        # Only where the small window lies inside both images (at the border LK's samples
        # outside the image bias the small window more than the large one).
        half = refine // 2 + 1
        h, w = image_from.shape
        inside = np.ones(len(points), bool)
        for uv in (points.reshape(-1, 2), tracked.reshape(-1, 2)):
            inside &= (uv[:, 0] >= half) & (uv[:, 0] <= w - 1 - half)
            inside &= (uv[:, 1] >= half) & (uv[:, 1] <= h - 1 - half)
        index = np.flatnonzero(inside & ok)
        if len(index):
            refined, status, _ = cv2.calcOpticalFlowPyrLK(
                image_from,
                image_to,
                np.ascontiguousarray(points[index]),
                np.ascontiguousarray(tracked[index]),
                winSize=(refine, refine),
                maxLevel=0,
                criteria=criteria,
                minEigThreshold=params.lk_min_eigen_threshold,
                flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
            )
            tracked[index] = refined
            ok[index] &= status.reshape(-1).astype(bool)
    return tracked, ok


def fb_threshold_px(params: MatchParams, intrinsics: CameraIntrinsics) -> float:
    """The forward-backward threshold for this image size, px: ``fb_max_error_px`` scaled by
    the image diagonal over ``fb_reference_diagonal_px``, never below ``fb_max_error_px``
    (LK's sub-pixel noise does not shrink with a smaller image)."""
    diagonal = math.hypot(intrinsics.width, intrinsics.height)
    return params.fb_max_error_px * max(1.0, diagonal / params.fb_reference_diagonal_px)


def _search_residual_px(params: MatchParams) -> float:
    """Largest distance (full-resolution px) between a search's guess and the true match: half
    a step plus one coarse pixel of patch misalignment, at the search level's scale."""
    return (0.5 * params.search_step_px + 1.0) * 2**params.search_level


def _search_into(initial, searched, pyramids, points, intrinsics, keyframes, depth_range, params):
    """The epipolar search (:func:`_search`) of ``points[searched]`` from the first of
    ``keyframes`` (and ``pyramids``) into the second: each pixel found becomes LK's starting
    guess in ``initial`` (N, 1, 2, in place). Returns the found mask of the searched points."""
    (pyramid_a, pyramid_b), (kf_a, kf_b) = pyramids, keyframes
    found = _search(
        pyramid_a,
        pyramid_b,
        points[searched],
        intrinsics,
        kf_a.X_WC,
        kf_b.X_WC,
        depth_range,
        params,
    )
    initial[searched, 0] = np.where(found.found[:, None], found.uv, initial[searched, 0]).astype(
        np.float32
    )
    return found.found


def _search(level_from, level_to, points, intrinsics, X_WC_from, X_WC_to, depth_range, params):
    """Epipolar search of ``points`` (M,1,2) from one image into the other."""
    uv = points.reshape(-1, 2).astype(np.float64)
    segments = epipolar_segments(intrinsics, X_WC_from, X_WC_to, uv, depth_range)
    return search_segments(
        level_from,
        level_to,
        params.search_level,
        uv,
        segments,
        patch_px=params.search_patch_px,
        step_px=params.search_step_px,
        min_ncc=params.search_min_ncc,
        min_margin=params.search_min_margin,
    )


def _bound_searched(searched, points, intrinsics, max_searched: int):
    """``(searched, skipped)``: at most ``max_searched`` of the ``searched`` corners (N,) kept,
    spread over the image (the first, i.e. strongest, corner of each cell of a grid of about
    ``max_searched`` cells, then the next ones in order), and the indices of the others."""
    index = np.flatnonzero(searched)
    if len(index) <= max_searched:
        return searched, np.zeros(0, np.int64)
    cell_px = math.sqrt(intrinsics.width * intrinsics.height / max_searched)
    uv = points.reshape(-1, 2)[index]
    n_cols = math.ceil(intrinsics.width / cell_px)
    cells = np.floor(uv[:, 1] / cell_px).astype(np.int64) * n_cols + np.floor(
        uv[:, 0] / cell_px
    ).astype(np.int64)
    _, first = np.unique(cells, return_index=True)
    is_first = np.zeros(len(index), bool)
    is_first[first] = True
    order = np.concatenate((np.flatnonzero(is_first), np.flatnonzero(~is_first)))
    bounded = np.zeros_like(searched)
    bounded[index[order[:max_searched]]] = True
    return bounded, index[order[max_searched:]]


@dataclass
class ForwardTracks:
    """The first half of a keyframe match (:func:`track_forward`): the first keyframe's corners
    tracked into the second image; :func:`complete_match` finishes it (backward tracks, RANSAC,
    known-pose gate). Splitting the match lets a caller spread it over two frames.

    Attributes:
        result: the :class:`MatchResult` being built: its ``diagnostics`` hold the corner and
            forward-track counts, and ``failure`` is already set when too few corners or
            tracks remain (``complete_match`` then returns it as it is).
        The others are the state the second half needs (tracked points and their
        first-image corners, which were searched along their epipolar segments, their depth
        estimates, the LK levels, the search pyramids and the depth interval).
    """

    kf1: Keyframe
    kf2: Keyframe
    intrinsics: CameraIntrinsics
    params: MatchParams
    result: MatchResult
    p0: np.ndarray | None = None
    p1: np.ndarray | None = None
    searched: np.ndarray | None = None
    depths_1: np.ndarray | None = None
    levels: int = 0
    pyramids: tuple | None = None
    depth_range: tuple[float, float] = (0.0, 0.0)

    @property
    def ok(self) -> bool:
        """True while the match can still succeed (enough forward tracks)."""
        return self.result.ok


def match_keyframes(
    kf1: Keyframe,
    kf2: Keyframe,
    intrinsics: CameraIntrinsics,
    params: MatchParams | None = None,
    *,
    corner_depths_m=None,
    depth_range_m: tuple[float, float] | None = None,
    max_searched_corners: int | None = None,
) -> MatchResult:
    """Match ``kf1``'s corners into ``kf2`` (LK + forward-backward + USAC + known-pose gate).

    Args:
        kf1: first keyframe (its corners are tracked; detected now if missing).
        kf2: second keyframe; its image must have the same size as ``kf1``'s.
        intrinsics: the camera intrinsics (same camera for both keyframes).
        params: matching parameters (defaults: :class:`MatchParams`).
        corner_depths_m: optional (N,) depth estimate (camera-1 z, m; inf allowed, NaN =
            unknown) of each of ``kf1``'s corners for the LK starting guess; corners without
            one are found as ``params.lk_initial_guess`` says (default: searched along their
            epipolar segment).
        depth_range_m: ``(near, far)`` depth interval of the scene, m, whose epipolar
            segments are searched (default: the :class:`TriangulationFilter` defaults
            ``(min_depth_m, max_range_m)``; points outside it would be filtered anyway).
        max_searched_corners: optional bound on the corners searched along their epipolar
            segments (the search's cost grows with their number): when more corners need the
            search, this many are searched, spread over the image (the strongest corner of each
            cell of a grid of about this many cells first, then the next strongest), and the
            others are left untracked. None (default) searches every one.

    Returns:
        A :class:`MatchResult`; empty with ``diagnostics.failure`` set (never raises) when
        there are too few corners, tracks or inliers (e.g. a textureless image).

    The same as ``complete_match(track_forward(...))`` with these arguments (the two halves
    of the match, for a caller that spreads them over two frames).
    """
    return complete_match(
        track_forward(
            kf1,
            kf2,
            intrinsics,
            params,
            corner_depths_m=corner_depths_m,
            depth_range_m=depth_range_m,
            max_searched_corners=max_searched_corners,
        )
    )


def track_forward(
    kf1: Keyframe,
    kf2: Keyframe,
    intrinsics: CameraIntrinsics,
    params: MatchParams | None = None,
    *,
    corner_depths_m=None,
    depth_range_m: tuple[float, float] | None = None,
    max_searched_corners: int | None = None,
) -> ForwardTracks:
    """The first half of :func:`match_keyframes` (same arguments): the corners' starting
    guesses (depth estimates, epipolar search) and the forward LK tracks. LK runs only on the
    corners it is to track (those searched and not found, or skipped by
    ``max_searched_corners``, are left out: each track is independent of the others)."""
    params = params or MatchParams()
    if not isinstance(kf1, Keyframe) or not isinstance(kf2, Keyframe):
        raise ValueError(f"kf1 and kf2 must be Keyframe; got {type(kf1)}, {type(kf2)}")
    if not isinstance(intrinsics, CameraIntrinsics):
        raise ValueError(f"intrinsics must be CameraIntrinsics; got {type(intrinsics)}")
    expected = (intrinsics.height, intrinsics.width)
    for name, kf in (("kf1", kf1), ("kf2", kf2)):
        if kf.gray.shape != expected:
            raise ValueError(
                f"{name}.gray must match the intrinsics' size {expected} (rows, cols); "
                f"got {kf.gray.shape}"
            )

    result = MatchResult()
    tracks = ForwardTracks(kf1, kf2, intrinsics, params, result)
    diag = result.diagnostics
    corners = kf1.ensure_corners()
    diag.n_corners = len(corners)
    if len(corners) < params.min_matches:
        diag.failure = f"too few corners ({len(corners)} < {params.min_matches})"
        return tracks

    p0 = corners.reshape(-1, 1, 2).astype(np.float32)
    if corner_depths_m is None:
        depths_1 = np.full(len(p0), np.nan)
    else:
        depths_1 = np.asarray(corner_depths_m, dtype=np.float64).reshape(-1)
        if depths_1.shape != (len(p0),) or np.any(depths_1 <= 0):
            raise ValueError(
                f"corner_depths_m must hold one depth per corner ({len(p0)}): > 0 m, inf "
                f"allowed, NaN = unknown; got shape {depths_1.shape}"
            )
    if depth_range_m is None:
        defaults = TriangulationFilter()
        depth_range_m = (max(defaults.min_depth_m, MIN_SEARCH_DEPTH_M), defaults.max_range_m)
    near, far = depth_range_m
    check_positive("depth_range_m[0] (near)", near)
    near = float(near)
    check_interval("depth_range_m[1] (far)", far, above=0, inf=True)
    far = float(far)
    if far <= near:
        raise ValueError(f"depth_range_m must have near < far; got ({near}, {far})")
    guess = params.lk_initial_guess
    unknown = np.isnan(depths_1)
    if guess == "depth_prior":
        depths_1[unknown] = params.depth_prior_m
        unknown[:] = False
    searched = unknown if guess == "epipolar_search" else np.zeros(len(p0), bool)
    skipped = np.zeros(0, np.int64)
    if max_searched_corners is not None:
        check_int("max_searched_corners", max_searched_corners, 1)
        max_searched_corners = int(max_searched_corners)
        searched, skipped = _bound_searched(searched, p0, intrinsics, max_searched_corners)
    levels = params.lk_levels
    if guess == "none":
        initial = None
    else:
        initial = _predict(p0, intrinsics, kf1.X_WC, kf2.X_WC, np.where(searched, np.inf, depths_1))
    pyramid_1 = pyramid_2 = None
    if np.any(searched):
        pyramid_1 = pyramid_level(kf1.gray, params.search_level)
        pyramid_2 = pyramid_level(kf2.gray, params.search_level)
        found = _search_into(
            initial,
            searched,
            (pyramid_1, pyramid_2),
            p0,
            intrinsics,
            (kf1, kf2),
            (near, far),
            params,
        )
        not_found = np.concatenate((np.flatnonzero(searched)[~found], skipped))
        levels = max(
            levels, lk_levels_for_residual(_search_residual_px(params), params.lk_window_px)
        )
    else:
        not_found = skipped
    p1, ok_forward = _lk_subset(kf1.gray, kf2.gray, p0, params, initial, levels, not_found)
    inside = intrinsics.in_image(p1.reshape(-1, 2))
    ok_forward &= inside
    diag.n_tracked = int(np.count_nonzero(ok_forward))
    if diag.n_tracked < params.min_matches:
        diag.failure = f"too few LK tracks ({diag.n_tracked} < {params.min_matches})"
        return tracks
    tracks.p0, tracks.p1 = p0[ok_forward], p1[ok_forward]
    tracks.searched, tracks.depths_1 = searched[ok_forward], depths_1[ok_forward]
    tracks.levels, tracks.pyramids = levels, (pyramid_1, pyramid_2)
    tracks.depth_range = (near, far)
    return tracks


def _lk_subset(image_from, image_to, points, params, initial, levels, left_out):
    """:func:`_lk` of ``points`` (N,1,2) except those of index ``left_out``, whose results are
    (their input points, not OK): the same tracks as LK of every point, for the others."""
    if len(left_out) == 0:
        return _lk(image_from, image_to, points, params, initial, levels)
    track = np.ones(len(points), bool)
    track[left_out] = False
    tracked = points.copy()
    ok = np.zeros(len(points), bool)
    if np.any(track):
        tracked[track], ok[track] = _lk(
            image_from,
            image_to,
            np.ascontiguousarray(points[track]),
            params,
            None if initial is None else np.ascontiguousarray(initial[track]),
            levels,
        )
    return tracked, ok


def complete_match(tracks: ForwardTracks) -> MatchResult:
    """The second half of :func:`match_keyframes`, from :func:`track_forward`'s tracks: the
    backward tracks and the forward-backward check, RANSAC and the known-pose gate."""
    result = tracks.result
    if not result.ok:
        return result
    diag = result.diagnostics
    kf1, kf2, intrinsics, params = tracks.kf1, tracks.kf2, tracks.intrinsics, tracks.params
    p0, p1, searched, depths_1 = tracks.p0, tracks.p1, tracks.searched, tracks.depths_1
    pyramid_1, pyramid_2 = tracks.pyramids
    guess = params.lk_initial_guess
    # Backward guess: for a corner with a depth estimate, the forward track's motion undone
    # at that depth (its depth in camera 2 is approximated by its depth in camera 1); for a
    # searched corner, an independent search of the tracked point's own epipolar segment in
    # the first image (so a wrong forward match does not return to its start by design).
    if guess == "none":
        initial = None
    else:
        initial = _predict(p1, intrinsics, kf2.X_WC, kf1.X_WC, np.where(searched, np.inf, depths_1))
    ok_search_back = np.ones(len(p1), bool)
    if np.any(searched):
        found = _search_into(
            initial,
            searched,
            (pyramid_2, pyramid_1),
            p1,
            intrinsics,
            (kf2, kf1),
            tracks.depth_range,
            params,
        )
        ok_search_back[np.flatnonzero(searched)[~found]] = False
    p0_back, ok_backward = _lk_subset(
        kf2.gray, kf1.gray, p1, params, initial, tracks.levels, np.flatnonzero(~ok_search_back)
    )
    fb_error = np.linalg.norm((p0_back - p0).reshape(-1, 2), axis=1)
    keep = ok_backward & ok_search_back & (fb_error < fb_threshold_px(params, intrinsics))
    diag.n_fb_ok = int(np.count_nonzero(keep))
    if diag.n_fb_ok < params.min_matches:
        diag.failure = f"too few forward-backward tracks ({diag.n_fb_ok} < {params.min_matches})"
        return result

    pts1 = p0[keep].reshape(-1, 2).astype(np.float64)
    pts2 = p1[keep].reshape(-1, 2).astype(np.float64)
    result.pts1, result.pts2 = pts1, pts2
    result.track_index = np.flatnonzero(keep)
    inliers = np.ones(len(pts1), bool)

    method = RANSAC_METHODS[params.ransac_method]
    if method is not None:
        xn1 = intrinsics.normalize(pts1)
        xn2 = intrinsics.normalize(pts2)
        E, mask = cv2.findEssentialMat(
            xn1,
            xn2,
            cameraMatrix=np.eye(3),
            method=method,
            prob=params.ransac_confidence,
            threshold=params.ransac_threshold_px / intrinsics.focal_mean_px,
            maxIters=params.ransac_max_iterations,
        )
        if E is None or mask is None or E.shape[0] < 3:
            inliers[:] = False
        else:
            result.E_estimated = E[:3].copy()
            inliers &= mask.reshape(-1).astype(bool)
    diag.n_ransac_inliers = int(np.count_nonzero(inliers))

    if params.known_pose_gate_px > 0.0:
        baseline = np.linalg.norm(kf1.X_WC[:3, 3] - kf2.X_WC[:3, 3])
        if baseline >= params.known_pose_min_baseline_m:
            F = fundamental_from_essential(essential_from_poses(kf1.X_WC, kf2.X_WC), intrinsics)
            inliers &= sampson_distance_px(F, pts1, pts2) < params.known_pose_gate_px
    diag.n_gate_inliers = int(np.count_nonzero(inliers))
    result.inliers = inliers
    if diag.n_gate_inliers < params.min_matches:
        diag.failure = f"too few inliers ({diag.n_gate_inliers} < {params.min_matches})"
        result.inliers = np.zeros(len(pts1), bool)
    return result


def triangulate_match(
    kf1: Keyframe, kf2: Keyframe, match: MatchResult, intrinsics
) -> Triangulation:
    """The midpoint triangulation (:func:`triangulate_rays`) of the matches ``match`` between
    keyframes ``kf1`` and ``kf2`` (pixels normalised with the camera's ``intrinsics``): a
    :class:`Triangulation`."""
    return triangulate_rays(
        kf1.X_WC, kf2.X_WC, intrinsics.normalize(match.uv_1), intrinsics.normalize(match.uv_2)
    )
