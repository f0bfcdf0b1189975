"""The per-frame perception flow on posed grayscale images (paper, Fig. 9 "Perception").

For every image with its camera pose ``X_WC`` (from the odometry, synchronised):

1. Shi-Tomasi corners; the frame becomes the newest keyframe of the buffer.
2. Pair selection (newest + latest keyframe beyond the baseline threshold, then a finite number
   of older ones); for each candidate pair until one matches: LK + forward-backward + USAC +
   known-pose gate, triangulation, filtering (behind, parallax, > 5 m, floor), insertion into
   the occupancy map with the newest camera position. If every pair fails to match, or the
   matched pair's points all fail the filters (``KeyframeParams.retry_after_filter_failure``),
   the map is not updated this step. The update is spread over two frames: the mapped frame
   detects the corners, tracks them forward into the first pair's older keyframe, triangulates
   and filters those tracks and samples their patches in the newest keyframe; the next frame
   (before it enters the buffer) tracks them back, runs RANSAC and the known-pose gate, takes
   the matches' points from those rows, checks them in the intermediate views and inserts
   them (with ``map_every_n_frames = 1`` each frame completes one update and starts the next).
3. Target: detection in the image; the observation ray of the detection is buffered; once the
   rays' spread suffices, the least-squares target estimate with outlier rejection; the map's
   target cube becomes TARGET and the cubes along the rays IGNORED.
4. Spatial/temporal vanishing around the camera position.

Depth prior for LK (our addition; the paper is silent on it). With the paper's 15-20 cm
baselines, an obstacle at 1 m moves ~80-100 px between the two keyframes, beyond what pyramidal
LK reliably recovers from a zero-motion start on repetitive texture. Each corner's LK search
therefore starts where the known relative pose puts it at a prior depth: the mean inverse depth,
in its 32-px image cell, of the last frame's triangulated points (with those refused only as too
uncertain for the map: a far surface's) and of the map's OBSTACLE cubes (else the median of
them). When no such point is in view, the update is a *bootstrap*: a pair
with a short baseline (~5 cm, small disparity), whose points only seed the prior of the next
update and are not inserted into the map (a bootstrap that seeds nothing is followed by an
update that matches its pair directly). Corners without any prior (nothing triangulated in
view yet) are searched along their epipolar segments for the triangulation filter's depth interval
``[min_depth_m, max_range_m]`` (see :mod:`hapticnav.perception.epipolar_search`).

This is the public API for real images with real poses; the Drake ``perception`` LeafSystem
wraps it.
"""

from __future__ import annotations

import math
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace

import numpy as np

# ``np.median`` imports ``numpy.ma`` on its first call (~0.1 s): here, at import, rather than in
# the first keyframe pair's depth prior, where it would stall a live flight's first map update.
import numpy.ma  # noqa: F401

from hapticnav.common.arrays import as_gray_image, as_pose, as_vector
from hapticnav.common.errors import check_finite
from hapticnav.perception.camera_model import CameraIntrinsics, pixel_rays_W
from hapticnav.perception.epipolar_search import patches_ncc, sample_patches
from hapticnav.perception.keyframes import Keyframe, KeyframeBuffer
from hapticnav.perception.matching import (
    ForwardTracks,
    MatchResult,
    complete_match,
    predict_pixels,
    track_forward,
    triangulate_match,
)
from hapticnav.perception.occupancy import CubeState, OccupancyMap
from hapticnav.perception.params import PerceptionParams
from hapticnav.perception.surface_fill import sample_triangles, surface_triangles
from hapticnav.perception.target_detector import MIN_ROI_PX, TargetDetection, TargetDetector
from hapticnav.perception.target_localizer import TargetLocalizer, plate_range_m
from hapticnav.perception.triangulation import (
    TriangulationFilter,
    filter_points,
    triangulate_rays,
)
from hapticnav.perception.two_view import search_depth_range_m

#: Smallest padding of the target search window around the predicted outline, px (one ORB
#: border: keypoints closer than 31 px to a window edge are not extracted).
TARGET_ROI_MIN_PAD_PX = 32
#: A search window covering more than this share of the image is replaced by the full frame.
TARGET_ROI_MAX_SHARE = 0.7


@dataclass
class FrameDiagnostics:
    """What :meth:`PerceptionPipeline.process` did with one frame (counts, times in ms)."""

    time_s: float = 0.0
    n_corners: int = 0  # Shi-Tomasi corners of the frame
    # A map update's figures are those of the frame that completes it (the frame after the
    # mapped one, see PerceptionPipeline.process); the mapped frame gives its corners and
    # depth prior.
    n_pairs_tried: int = 0  # candidate pairs whose match was completed this frame
    bootstrapped: bool = False  # a bootstrap pair seeded the LK depth prior this frame
    n_depth_prior: int = 0  # corners whose LK depth prior came from triangulated data
    map_updated: bool = False  # a pair succeeded and its points were inserted
    baseline_m: float = float("nan")  # baseline of the successful pair, m
    long_pair: bool = False  # the pairs tried were long ones (``keyframes.long_baseline_m``)
    n_tracked: int = 0  # LK tracks of the last pair tried
    n_fb_ok: int = 0  # ... after the forward-backward check
    n_ransac_inliers: int = 0  # ... after RANSAC
    n_inliers: int = 0  # ... after the known-pose gate (final matches)
    n_points: int = 0  # triangulated points passing the filters
    # ... of the triangulated points, those refused only for their poses' uncertainty (they
    # pass the filters with exact poses: ``triangulation.pose_uncertainty``)
    n_pose_refused: int = 0
    pose_sigma_position_m: float = 0.0  # the frame's pose standard deviations (m, rad)
    pose_sigma_attitude_rad: float = 0.0
    n_counted: int = 0  # cubes whose inlier count was incremented
    n_carved: int = 0  # cubes removed by the inserted points' free-space evidence
    n_mesh_triangles: int = 0  # triangles of the mesh between the points counted as surface
    n_vanished: int = 0  # cubes removed by vanishing
    target_searched: bool = False  # the target detector ran on this frame
    target_roi: bool = False  # ... on a window around the predicted target, not the full frame
    target_detected: bool = False  # target identified in this frame
    target_inliers: int = 0  # homography inliers of the detection
    target_valid: bool = False  # a target estimate exists (after this frame)
    n_target_rays: int = 0  # rays used by the target estimate
    failure: str = ""  # reason the map was not updated, if it was not
    ms_corners: float = 0.0
    # the frame's map-update work: the second half of the previous update (backward tracks,
    # RANSAC, intermediate views, insertion) and the first half of its own (depth prior,
    # forward tracks, their triangulation)
    ms_matching: float = 0.0
    ms_target: float = 0.0
    ms_total: float = 0.0


@dataclass
class _PendingUpdate:
    """A map update started at one frame, completed at the next (its pair's second half)."""

    tracks: ForwardTracks  # the forward tracks of the first pair
    pairs: list  # the candidate pairs (Keyframe, Keyframe), the first one started
    depths: np.ndarray  # the newest keyframe's corners' depth prior, m (NaN = none)
    bootstrap: bool  # the bootstrap pair (its points seed the depth prior only)
    long: bool = False  # long pairs (``keyframes.long_baseline_m``)
    triangulated: _Triangulated | None = None  # the first pair's forward tracks' points


@dataclass
class _ThirdView:
    """The first keyframe's part of the intermediate-view check of ``points_W`` (M, 3): the
    intermediate keyframes chosen, and each point's row among the patches sampled in the
    first keyframe (``first_patches``; -1: the point projects outside it)."""

    points_W: np.ndarray
    frames: list
    row: np.ndarray
    first_patches: tuple | None


@dataclass
class _Triangulated:
    """The forward tracks of a started pair triangulated and filtered ahead of its match's
    completion (each point's triangulation and filters depend on its own track only, so the
    matches' points are rows of these)."""

    points_W: np.ndarray  # (T, 3) every forward track's point, m
    keep: np.ndarray  # (T,) passing the filters
    refused: np.ndarray  # (T,) refused only for the poses' uncertainty
    far: np.ndarray  # (T,) refused only for their expected error (see _filter)
    view: _ThirdView | None  # the intermediate-view check's first part, of points_W[keep]
    view_row: np.ndarray  # (T,) each point's index in points_W[keep] (-1: filtered out)


class PerceptionPipeline:
    """Monocular obstacle mapping and target localisation on posed grayscale images.

    Args:
        intrinsics: the camera's pinhole intrinsics (images must have its size).
        params: all parameters (default :class:`PerceptionParams`).
        target_image: optional uint8 grayscale image of the target; without it no target is
            searched.
        target_size_m: optional (width, height) m of the physical target the image shows:
            each detection's outline then gives the target's range (:func:`plate_range_m`),
            which the localiser weighs with the ray (``localizer.range_weight``); without it,
            rays only (the paper's method).
        room_size_m: optional inner size [x, y, z] m of the room (centred in x and y, floor at
            z = 0): points within ``occupancy.wall_margin_m`` of its walls or ceiling, or beyond
            them, are not mapped (:func:`inside_room`); without it every point is.

    Attributes:
        map: the :class:`OccupancyMap`.
        target_estimate: (3,) estimated target position in W, m, or None.
        n_target_rays: rays used by the estimate.
        last_match: the :class:`MatchResult` of the last pair tried (for inspection).
        last_detection: the last :class:`TargetDetection` (or None).
        last_target_roi: the window ``(u0, v0, u1, v1)`` px of the last target search, or
            None when it searched the full frame (see ``PerceptionParams.target_roi_margin``).
        last_points_W: (N, 3) the points inserted into the map by the last frame (empty
            when it did not update the map), m; ``last_points_origin_W`` (3,) the camera
            position they were inserted with (e.g. to feed another map with the same points).
    """

    def __init__(
        self,
        intrinsics: CameraIntrinsics,
        params: PerceptionParams | None = None,
        target_image: np.ndarray | None = None,
        target_size_m=None,
        *,
        room_size_m=None,
    ):
        if not isinstance(intrinsics, CameraIntrinsics):
            raise ValueError(f"intrinsics must be CameraIntrinsics; got {type(intrinsics)}")
        self.intrinsics = intrinsics
        self.params = params or PerceptionParams()
        kp = self.params.keyframes
        self.keyframes = KeyframeBuffer(
            capacity=kp.capacity,
            baseline_min_m=kp.baseline_min_m,
            max_candidates=kp.max_candidates,
            baseline_max_m=kp.baseline_max_m,
        )
        self.map = OccupancyMap(self.params.occupancy)
        self.detector = (
            None if target_image is None else TargetDetector(target_image, self.params.target)
        )
        self.localizer = TargetLocalizer(self.params.localizer)
        self.target_size_m = _optional_sizes(target_size_m, "target_size_m", 2)
        self.room_size_m = _optional_sizes(room_size_m, "room_size_m", 3)
        self.target_estimate: np.ndarray | None = None
        self.n_target_rays = 0
        self.last_match: MatchResult | None = None
        self.last_detection: TargetDetection | None = None
        self.last_target_roi: tuple[int, int, int, int] | None = None
        self._roi_upsample = False
        self.last_points_W = np.zeros((0, 3))
        self.last_points_origin_W = np.zeros(3)
        self._frame_index = 0
        self._target_marked_rays = 0
        # (frame index, X_WC, outline corners (4, 2) px) of the last search's detection.
        self._target_track = None
        self._seed_points_W = np.zeros((0, 3))
        # The map update whose second half runs at the next frame (see _start_map_update).
        self._pending: _PendingUpdate | None = None
        self._bootstrap_failed = False
        self._long_pair_due = False  # the next map update takes a long pair
        self._executor = (
            ThreadPoolExecutor(max_workers=1, thread_name_prefix="target")
            if self.detector is not None and self.params.parallel_target
            else None
        )

    def close(self) -> None:
        """Stop the target worker thread (the pipeline can still be used, sequentially)."""
        if self._executor is not None:
            self._executor.shutdown(wait=True)
            self._executor = None

    def __del__(self):
        executor = getattr(self, "_executor", None)
        if executor is not None:
            executor.shutdown(wait=False)

    def process(self, time_s: float, gray: np.ndarray, X_WC, pose_sigma=None) -> FrameDiagnostics:
        """Process one frame: uint8 grayscale image at ``time_s`` s seen from pose ``X_WC``.

        ``pose_sigma``: ``(position std m, attitude std rad)`` of ``X_WC`` as the odometry
        gives them (None: an exact pose); a keyframe pair's points are weighed by its two
        poses' (``triangulation.pose_uncertainty``, :func:`expected_error_m`).

        Returns the frame's :class:`FrameDiagnostics`; the map and target estimate are
        updated in place.
        """
        start = time.perf_counter()
        check_finite("time_s", time_s)
        time_s = float(time_s)
        gray = as_gray_image(gray, "gray")
        X_WC = as_pose(X_WC, "X_WC")
        sigma_p, sigma_th = (0.0, 0.0) if pose_sigma is None else _pose_sigma(pose_sigma)
        expected = (self.intrinsics.height, self.intrinsics.width)
        if gray.shape != expected:
            raise ValueError(
                f"gray must have the intrinsics' size {expected} (rows, cols); got {gray.shape}"
            )
        diag = FrameDiagnostics(
            time_s=time_s, pose_sigma_position_m=sigma_p, pose_sigma_attitude_rad=sigma_th
        )
        cp = self.params.corners
        self.last_points_W = np.zeros((0, 3))

        run_target = (
            self.detector is not None and self._target_frame() and self._target_may_be_in_view(X_WC)
        )
        future = None
        roi = None
        if run_target:
            roi = self._target_roi(X_WC)
            run_target = roi is not None or self._tracked() or self._full_frame_search_due()
        if run_target:
            self.last_target_roi = roi
            diag.target_searched, diag.target_roi = True, roi is not None
        if run_target and self._executor is not None:
            future = self._executor.submit(self._timed_detect, gray, roi)

        # The second half of the map update started at the previous frame, before this frame
        # enters the keyframe buffer (which is then as that update saw it).
        t_finish = time.perf_counter()
        if self._pending is not None:
            self._complete_map_update(diag)
        t_finished = time.perf_counter()

        map_frame = self._frame_index % self.params.map_every_n_frames == 0
        corners = cp.detect(gray) if map_frame else None
        diag.n_corners = 0 if corners is None else len(corners)
        keyframe = Keyframe(
            time_s=time_s,
            gray=gray,
            X_WC=X_WC,
            corners=corners,
            sigma_position_m=sigma_p,
            sigma_attitude_rad=sigma_th,
        )
        self.keyframes.add(keyframe)
        t_corners = time.perf_counter()
        diag.ms_corners = 1e3 * (t_corners - t_finished)
        if map_frame:
            self._start_map_update(diag)
        t_map = time.perf_counter()
        diag.ms_matching = 1e3 * ((t_map - t_corners) + (t_finished - t_finish))

        if run_target:
            if future is not None:
                detection, diag.ms_target = future.result()
            else:
                detection, diag.ms_target = self._timed_detect(gray, roi)
            self._update_target(diag, time_s, detection, X_WC)
        diag.target_valid = self.target_estimate is not None
        diag.n_target_rays = self.n_target_rays

        if self.params.vanish:
            diag.n_vanished = self.map.vanish(X_WC[:3, 3], time_s)
        self._frame_index += 1
        diag.ms_total = 1e3 * (time.perf_counter() - start)
        return diag

    def _target_frame(self) -> bool:
        """True on the frames of the target search: every ``target_every_n_frames``-th,
        ``map_every_n_frames // 2`` frames after a map update (between two of them)."""
        offset = self.params.map_every_n_frames // 2
        return (self._frame_index - offset) % self.params.target_every_n_frames == 0

    def _tracked(self) -> bool:
        """True when the previous search frame identified the target (its window may still be
        too large, or out of the image, for a windowed search)."""
        track = self._target_track
        return track is not None and self._frame_index - track[0] <= (
            self.params.target_every_n_frames
        )

    def _full_frame_search_due(self) -> bool:
        """True on the search frames that may search the full frame: every
        ``target_full_frame_every_n_searches``-th one."""
        offset = self.params.map_every_n_frames // 2
        search = (self._frame_index - offset) // self.params.target_every_n_frames
        return search % self.params.target_full_frame_every_n_searches == 0

    def _target_may_be_in_view(self, X_WC) -> bool:
        """False only when a target estimate exists and projects outside the image (by more
        than ``target_view_margin`` of its size) or lies behind the camera or beyond the
        triangulation range: the detector is then not run (it cannot see the target)."""
        margin = self.params.target_view_margin
        if self.target_estimate is None or not math.isfinite(margin):
            return True
        p_C = (self.target_estimate - X_WC[:3, 3]) @ X_WC[:3, :3]
        if p_C[2] <= 0.05 or np.linalg.norm(p_C) > self.params.triangulation.max_range_m + 1.0:
            return False
        uv = self.intrinsics.project(p_C.reshape(1, 3))
        w, h = self.intrinsics.width, self.intrinsics.height
        u, v = uv[0]
        return bool(-margin * w <= u <= (1 + margin) * w and -margin * h <= v <= (1 + margin) * h)

    def _timed_detect(self, gray, roi=None):
        start = time.perf_counter()
        upsample = 2 if roi is not None and self._roi_upsample else 1
        detection = self.detector.detect(gray, roi, upsample)
        return detection, 1e3 * (time.perf_counter() - start)

    def _target_roi(self, X_WC) -> tuple[int, int, int, int] | None:
        """Search window ``(u0, v0, u1, v1)`` for this frame's target search, or None for the
        full frame: see ``PerceptionParams.target_roi_margin``. Sets ``_roi_upsample``: the
        predicted outline is smaller than ``target.window_upsample_below_px``."""
        self._roi_upsample = False
        margin = self.params.target_roi_margin
        track = self._target_track
        if track is None or not math.isfinite(margin):
            return None
        index, X_then, corners = track
        if self._frame_index - index > self.params.target_every_n_frames:
            return None  # not found by the previous search (skipped out of view since)
        depth = self.params.matching.depth_prior_m
        if self.target_estimate is not None:
            z = float((self.target_estimate - X_then[:3, 3]) @ X_then[:3, 2])
            if z > 0.05:
                depth = z
        uv = predict_pixels(self.intrinsics, X_then, X_WC, corners, depth)
        if not np.all(np.isfinite(uv)):
            return None
        low, high = uv.min(axis=0), uv.max(axis=0)
        size = float(np.max(high - low))
        pad = max(margin * size, TARGET_ROI_MIN_PAD_PX)
        w, h = self.intrinsics.width, self.intrinsics.height
        u0, v0 = max(0, math.floor(low[0] - pad)), max(0, math.floor(low[1] - pad))
        u1, v1 = min(w, math.ceil(high[0] + pad)), min(h, math.ceil(high[1] + pad))
        if u1 - u0 < MIN_ROI_PX or v1 - v0 < MIN_ROI_PX:
            return None  # predicted (almost) outside the image: search it all
        if (u1 - u0) * (v1 - v0) > TARGET_ROI_MAX_SHARE * w * h:
            return None  # hardly cheaper than the full frame
        self._roi_upsample = size < self.params.target.window_upsample_below_px
        return u0, v0, u1, v1

    def _depth_prior(self, keyframe: Keyframe) -> tuple[np.ndarray, int]:
        """Per-corner LK depth prior (m; NaN = unknown) from seeds and OBSTACLE cubes; and how
        many corners had data in their own cell (the others get the median of those in view)."""
        corners = keyframe.corners
        # No triangulated point in view: every corner's depth is unknown (NaN), and the
        # matcher's ``lk_initial_guess`` decides (default: search its epipolar segment).
        unknown = np.nan
        points = self._seed_points_W
        obstacles = self.map.centers(CubeState.OBSTACLE)
        if len(obstacles):
            points = np.concatenate((points, obstacles))
        if len(points) == 0 or len(corners) == 0:
            return np.full(len(corners), unknown), 0
        X = keyframe.X_WC
        p_C = (points - X[:3, 3]) @ X[:3, :3]
        p_C = p_C[p_C[:, 2] > 0.05]
        uv = self.intrinsics.project(p_C) if len(p_C) else np.zeros((0, 2))
        inside = self.intrinsics.in_image(uv)
        uv, inverse_depth = uv[inside], 1.0 / p_C[inside, 2]
        if len(uv) == 0:
            return np.full(len(corners), unknown), 0
        cell = self.params.depth_prior_cell_px
        n_cols = -(-self.intrinsics.width // cell)
        n_rows = -(-self.intrinsics.height // cell)

        def cell_index(pixels):
            cols = np.clip((pixels[:, 0] + 0.5) // cell, 0, n_cols - 1).astype(np.int64)
            rows = np.clip((pixels[:, 1] + 0.5) // cell, 0, n_rows - 1).astype(np.int64)
            return rows * n_cols + cols

        cells = cell_index(uv)
        sums = np.bincount(cells, weights=inverse_depth, minlength=n_rows * n_cols)
        counts = np.bincount(cells, minlength=n_rows * n_cols)
        corner_cells = cell_index(corners.astype(np.float64))
        have = counts[corner_cells] > 0
        inverse = np.full(len(corners), np.median(inverse_depth))
        inverse[have] = sums[corner_cells[have]] / counts[corner_cells[have]]
        return 1.0 / inverse, int(np.count_nonzero(have))

    def _third_view_consistent(self, first: Keyframe, second: Keyframe, points_W) -> np.ndarray:
        """(M,) True for the points whose patches in the buffered keyframes between ``first``
        and ``second`` match, on average, their patch in ``first`` (``third_view_fractions``,
        ``third_view_min_ncc``)."""
        return self._third_view_finish(self._third_view_start(first, second, points_W))

    def _third_view_start(self, first: Keyframe, second: Keyframe, points_W) -> _ThirdView:
        """The first keyframe's part of :meth:`_third_view_consistent`: the intermediate
        keyframes chosen and the points' patches in ``first``."""
        points_W = np.asarray(points_W, float).reshape(-1, 3)
        view = _ThirdView(points_W, [], np.full(len(points_W), -1), None)
        baseline = np.linalg.norm(first.p_WC - second.p_WC)
        frames = [f for f in self.keyframes if f is not first and f is not second]
        if not frames or baseline <= 0:
            return view
        distances = np.linalg.norm(np.array([f.p_WC for f in frames]) - first.p_WC, axis=1)
        chosen: list[int] = []
        for fraction in self.params.third_view_fractions:
            i = int(np.argmin(np.abs(distances - fraction * baseline)))
            if abs(distances[i] - fraction * baseline) <= 0.15 * baseline and i not in chosen:
                chosen.append(i)
        if not chosen:
            return view
        view.frames = [frames[i] for i in chosen]
        patch = self.params.third_view_patch_px
        uv_first = self._project_inside(first.X_WC, points_W, patch // 2 + 1)
        in_first = np.flatnonzero(np.all(np.isfinite(uv_first), axis=1))
        view.row[in_first] = np.arange(len(in_first))
        view.first_patches = sample_patches(first.gray, uv_first[in_first], patch)
        return view

    def _third_view_finish(self, view: _ThirdView, subset=None) -> np.ndarray:
        """The rest of :meth:`_third_view_consistent` for the points ``subset`` (indices into
        ``view.points_W``; None: all): (len(subset),) True for those kept."""
        subset = np.arange(len(view.points_W)) if subset is None else np.asarray(subset, int)
        keep = np.ones(len(subset), bool)
        rows = view.row[subset]
        index = np.flatnonzero(rows >= 0)
        if not view.frames or len(index) == 0:
            return keep
        patch = self.params.third_view_patch_px
        margin = patch // 2 + 1
        points_W = view.points_W[subset[index]]
        patches, norms = view.first_patches
        patches, norms = patches[rows[index]], norms[rows[index]]
        ncc_sum = np.zeros(len(index))
        n_views = np.zeros(len(index), int)
        for frame in view.frames:
            uv = self._project_inside(frame.X_WC, points_W, margin)
            inside = np.all(np.isfinite(uv), axis=1)
            if inside.any():
                ncc_sum[inside] += patches_ncc(
                    (patches[inside], norms[inside]),
                    sample_patches(frame.gray, uv[inside], patch),
                )
                n_views[inside] += 1
        seen = n_views > 0
        keep[index[seen]] = ncc_sum[seen] / n_views[seen] >= self.params.third_view_min_ncc
        return keep

    def _project_inside(self, X_WC, points_W, margin_px: int) -> np.ndarray:
        """(M, 2) pixels of ``points_W`` in the camera ``X_WC``; NaN rows behind the camera or
        within ``margin_px`` of the image's border."""
        p_C = (points_W - X_WC[:3, 3]) @ X_WC[:3, :3]
        k, z = self.intrinsics, p_C[:, 2]
        ahead = z > 0.05
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = np.column_stack((k.fx * p_C[:, 0] / z + k.cx, k.fy * p_C[:, 1] / z + k.cy))
        uv[~(ahead & k.in_image(uv, margin_px))] = np.nan
        return uv

    def _bootstrap_partner(self) -> Keyframe | None:
        """The keyframe of the bootstrap pair with the newest one: the one nearest to
        ``keyframes.bootstrap_baseline_m`` from it, at least half of that away; else None."""
        frames = list(self.keyframes)
        newest = frames[-1]
        older = frames[-2::-1]
        if not older:
            return None
        distances = np.array([np.linalg.norm(f.X_WC[:3, 3] - newest.X_WC[:3, 3]) for f in older])
        target = self.params.keyframes.bootstrap_baseline_m
        eligible = np.flatnonzero(distances >= 0.5 * target)
        if len(eligible) == 0:
            return None
        return older[eligible[np.argmin(np.abs(distances[eligible] - target))]]

    def _track_forward(self, first: Keyframe, second: Keyframe, depths) -> ForwardTracks:
        return track_forward(
            first,
            second,
            self.intrinsics,
            self.params.matching,
            corner_depths_m=depths,
            depth_range_m=search_depth_range_m(self.params.triangulation),
            max_searched_corners=self.params.search_max_corners or None,
        )

    def _start_map_update(self, diag: FrameDiagnostics) -> None:
        """The first half of the map update of the newest keyframe: its pairs, its corners'
        depth prior and the forward tracks of its first pair (:func:`track_forward`); the
        next frame completes it (:meth:`_complete_map_update`).

        With no triangulated point in view (no depth prior) the update is a *bootstrap*: the
        pair is the short-baseline one (``keyframes.bootstrap_baseline_m``), whose points only
        seed the depth prior of the next update; when a bootstrap seeds nothing, the next
        update without a prior matches its first pair directly, its corners searched along
        their epipolar segments (``search_max_corners`` of them).

        After a short pair that refused many points as too far for its baseline, the pairs are
        long ones (``keyframes.long_baseline_m``), when the buffer has them."""
        pairs = []
        if self._long_pair_due:
            pairs = self.keyframes.candidate_pairs(self.params.keyframes.long_baseline_m)
        self._long_pair_due = False
        long = bool(pairs)
        pairs = pairs or self.keyframes.candidate_pairs()
        if not pairs:
            diag.failure = "no keyframe beyond the baseline threshold"
            return
        newest = pairs[0][0]
        depths, diag.n_depth_prior = self._depth_prior(newest)
        partner = None
        if diag.n_depth_prior == 0 and not self._bootstrap_failed:
            partner = self._bootstrap_partner()
        self._bootstrap_failed = False
        if partner is not None:
            tracks = self._track_forward(newest, partner, None)
            self._pending = _PendingUpdate(tracks, [(newest, partner)], depths, bootstrap=True)
        else:
            tracks = self._track_forward(*pairs[0], depths)
            self._pending = _PendingUpdate(tracks, pairs, depths, bootstrap=False, long=long)
            if tracks.ok:
                self._pending.triangulated = self._triangulate_tracks(*pairs[0], tracks)

    def _filter(self, triangulation, first: Keyframe, second: Keyframe):
        """``(keep, refused, far)``: the points of ``triangulation`` passing the filters, those
        refused only for the two poses' uncertainty (``triangulation.pose_uncertainty``), and
        those refused only for their expected error (``triangulation.max_range_error_m``: the
        pair's baseline too short for their range; counted when ``keyframes.long_baseline_m``
        > 0, else none)."""
        keep = filter_points(
            triangulation,
            self.params.triangulation,
            focal_px=self.intrinsics.focal_mean_px,
            pose_sigma_1=first.pose_sigma,
            pose_sigma_2=second.pose_sigma,
        )
        refused = np.zeros(len(keep), bool)
        if self.params.triangulation.pose_uncertainty and (
            any(first.pose_sigma) or any(second.pose_sigma)
        ):
            exact = filter_points(
                triangulation,
                self.params.triangulation,
                focal_px=self.intrinsics.focal_mean_px,
            )
            refused = exact & ~keep
        far = np.zeros(len(keep), bool)
        if self.params.keyframes.long_baseline_m > 0:
            loose = filter_points(
                triangulation,
                replace(self.params.triangulation, max_range_error_m=math.inf),
                focal_px=self.intrinsics.focal_mean_px,
            )
            far = loose & ~keep
        return keep, refused, far

    def _triangulate_tracks(self, first, second, tracks: ForwardTracks) -> _Triangulated:
        """Every forward track of a started pair triangulated and filtered, and the first
        keyframe's part of the intermediate-view check of those kept: the work of the
        update's second half that does not wait for the backward tracks."""
        normalize = self.intrinsics.normalize
        triangulation = triangulate_rays(
            first.X_WC,
            second.X_WC,
            normalize(tracks.p0.reshape(-1, 2).astype(np.float64)),
            normalize(tracks.p1.reshape(-1, 2).astype(np.float64)),
        )
        keep, refused, far = self._filter(triangulation, first, second)
        view_row = np.full(len(keep), -1)
        view_row[keep] = np.arange(np.count_nonzero(keep))
        view = None
        if self.params.third_view_min_ncc > 0:
            view = self._third_view_start(first, second, triangulation.points_W[keep])
        return _Triangulated(triangulation.points_W, keep, refused, far, view, view_row)

    def _complete_map_update(self, diag: FrameDiagnostics) -> None:
        """The second half of the pending map update (:meth:`_start_map_update`): its first
        pair's match completed (:func:`complete_match`), then, until one succeeds, the next
        pairs matched whole; the points triangulated, filtered and inserted."""
        pending, self._pending = self._pending, None
        if pending.bootstrap:
            self._complete_bootstrap(diag, pending)
            return
        diag.long_pair = pending.long
        for k, (first, second) in enumerate(pending.pairs):
            diag.n_pairs_tried += 1
            if k == 0:
                match = complete_match(pending.tracks)
                triangulated = pending.triangulated
            else:
                match = complete_match(self._track_forward(first, second, pending.depths))
                triangulated = None
            if self._insert_match(diag, first, second, match, triangulated, pending.long):
                return

    def _complete_bootstrap(self, diag: FrameDiagnostics, pending: _PendingUpdate) -> None:
        """The bootstrap pair's match completed and triangulated: its points seed the depth
        prior (not inserted in the map)."""
        newest, partner = pending.pairs[0]
        match = complete_match(pending.tracks)
        self.last_match = match
        self._match_diagnostics(diag, match)
        diag.n_pairs_tried = 1
        if match.ok:
            triangulation = triangulate_match(newest, partner, match, self.intrinsics)
            seed_filter = TriangulationFilter(
                **{
                    **self.params.triangulation.__dict__,
                    "min_parallax_deg": 0.2,
                    "max_range_error_m": math.inf,  # seeds only start LK: accuracy is not needed
                }
            )
            keep = filter_points(triangulation, seed_filter, focal_px=self.intrinsics.focal_mean_px)
            if np.any(keep):
                self._seed_points_W = triangulation.points_W[keep]
                diag.bootstrapped = True
                diag.failure = "bootstrap pair (its points seed the depth prior)"
                return
        diag.failure = f"bootstrap pair: {match.diagnostics.failure or 'no seed point'}"
        self._bootstrap_failed = True

    @staticmethod
    def _match_diagnostics(diag: FrameDiagnostics, match: MatchResult) -> None:
        d = match.diagnostics
        diag.n_tracked, diag.n_fb_ok = d.n_tracked, d.n_fb_ok
        diag.n_ransac_inliers, diag.n_inliers = d.n_ransac_inliers, d.n_gate_inliers

    def _insert_match(
        self,
        diag,
        first: Keyframe,
        second: Keyframe,
        match: MatchResult,
        triangulated=None,
        long_pair: bool = False,
    ) -> bool:
        """Triangulate, filter and insert the points of a pair's ``match`` (taken from
        ``triangulated``, its forward tracks' :class:`_Triangulated`, if given); True when the
        step ends (points inserted, or all refused without ``retry_after_filter_failure``).
        A short pair (not ``long_pair``) that refused, for their expected error alone, at
        least ``keyframes.long_pair_refused_fraction`` of the points that passed every other
        check makes the next update's pairs long ones."""
        self.last_match = match
        self._match_diagnostics(diag, match)
        if not match.ok:
            diag.failure = match.diagnostics.failure
            return False
        check_view = self.params.third_view_min_ncc > 0
        if triangulated is None:
            triangulation = triangulate_match(first, second, match, self.intrinsics)
            keep, refused, far = self._filter(triangulation, first, second)
            points = triangulation.points_W[keep]
            far_points = triangulation.points_W[far]
            if check_view and len(points):
                points = points[self._third_view_consistent(first, second, points)]
        else:
            rows = match.track_index[match.inliers]
            keep, refused = triangulated.keep[rows], triangulated.refused[rows]
            far = triangulated.far[rows]
            points = triangulated.points_W[rows[keep]]
            far_points = triangulated.points_W[rows[far]]
            if check_view and len(points):
                subset = triangulated.view_row[rows[keep]]
                points = points[self._third_view_finish(triangulated.view, subset)]
        diag.n_pose_refused = int(np.count_nonzero(refused))
        if not long_pair:
            n_far = int(np.count_nonzero(far))
            fraction = self.params.keyframes.long_pair_refused_fraction
            self._long_pair_due = n_far > 0 and n_far >= fraction * (n_far + np.count_nonzero(keep))
        diag.n_points = len(points)
        # Every point seeds the next depth prior, and so do those refused only for their
        # expected error: too uncertain for the map, they still start LK near a far surface,
        # where the next (long) pair finds them; the median depth of the nearer points would
        # start it tens of pixels off.
        if len(points) or len(far_points):
            self._seed_points_W = np.concatenate((points, far_points))
        if len(points) == 0:
            diag.failure = "no triangulated point passed the filters"
            if diag.n_pose_refused:
                diag.failure += f" ({diag.n_pose_refused} refused for the poses' uncertainty)"
            return not self.params.keyframes.retry_after_filter_failure
        # Points on the room's known walls and ceiling are not mapped
        # (``occupancy.wall_margin_m``).
        if self.room_size_m is not None:
            margin = self.params.occupancy.wall_margin_m
            points = points[inside_room(points, self.room_size_m, margin)]
        fill = None
        if self.params.fill_max_edge_m > 0:
            triangles = surface_triangles(
                points,
                first.X_WC,
                self.intrinsics,
                self.params.fill_max_edge_m,
                self.params.fill_max_incidence_deg,
            )
            diag.n_mesh_triangles = len(triangles)
            fill = sample_triangles(triangles, self.params.fill_spacing_m)
        diag.n_counted = self.map.insert_points(points, first.X_WC[:3, 3], first.time_s, fill)
        diag.n_carved = self.map.last_carved
        self.last_points_W = points
        self.last_points_origin_W = first.X_WC[:3, 3].copy()
        diag.map_updated = True
        diag.baseline_m = float(np.linalg.norm(first.X_WC[:3, 3] - second.X_WC[:3, 3]))
        diag.failure = ""
        return True

    def _update_target(self, diag, time_s, detection, X_WC) -> None:
        self.last_detection = detection
        if detection is None:
            self._target_track = None
            return
        self._target_track = (self._frame_index, X_WC, detection.corners_uv)
        diag.target_detected = True
        diag.target_inliers = detection.inliers
        pixel = (
            detection.center_uv
            if self.params.target_ray_pixel == "center"
            else (detection.centroid_uv)
        )
        origin, direction = pixel_rays_W(self.intrinsics, X_WC, pixel.reshape(1, 2))
        range_m = None
        if self.target_size_m is not None:
            # The range to the plate's centre, along the ray through its centre pixel, from an
            # outline (nearly) wholly in the image; otherwise only the bearing.
            range_m = plate_range_m(
                detection.corners_uv,
                self.target_size_m,
                self.intrinsics.K,
                image_size_px=(self.intrinsics.width, self.intrinsics.height),
            )
        if not self.localizer.add_ray(origin, direction[0], time_s, range_m):
            return  # from (nearly) the viewpoint of the last ray: nothing new
        estimate, n_used = self.localizer.estimate()
        if estimate is None:
            # Too little spread (yet, or among the buffered rays after older ones left the
            # buffer): an earlier estimate is kept, later rays refine it.
            return
        self.target_estimate, self.n_target_rays = estimate, n_used
        origins, dirs = self.localizer.used_rays()
        # IGNORED cubes: all rays at the first estimate, then only the newest ray (the earlier
        # ones are already marked; re-marking hundreds of rays every frame would cost ms).
        if self._target_marked_rays == 0:
            self.map.set_target(estimate, origins, dirs, time_s)
        else:
            self.map.set_target(estimate, origin.reshape(1, 3), direction, time_s)
        self._target_marked_rays = len(origins)

    def reset(self) -> None:
        """Forget keyframes, map, rays and estimate."""
        self.keyframes.clear()
        self.map.clear()
        self.localizer.clear()
        self.target_estimate = None
        self.n_target_rays = 0
        self._frame_index = 0
        self._target_marked_rays = 0
        self._target_track = None
        self.last_target_roi = None
        self._seed_points_W = np.zeros((0, 3))
        self._pending = None
        self._bootstrap_failed = False
        self._long_pair_due = False


def _pose_sigma(value) -> tuple[float, float]:
    """``pose_sigma`` as ``(position std m, attitude std rad)``; ValueError naming it."""
    sigma = np.asarray(value, dtype=float).reshape(-1)
    if sigma.shape != (2,) or not np.all(np.isfinite(sigma)) or np.any(sigma < 0):
        raise ValueError(
            "pose_sigma must be (position std m, attitude std rad), two finite numbers >= 0; "
            f"got {value!r}"
        )
    return float(sigma[0]), float(sigma[1])


def _optional_sizes(value, name: str, n: int) -> np.ndarray | None:
    """``value`` as ``n`` sizes > 0 m, or None for None; ValueError naming ``name``."""
    if value is None:
        return None
    sizes = as_vector(value, name, n)
    if np.any(sizes <= 0):
        raise ValueError(f"{name} must be {n} sizes > 0 m; got {sizes.tolist()}")
    return sizes


def inside_room(points_W, room_size_m, margin_m: float) -> np.ndarray:
    """Boolean mask (N,) of the points (N, 3) m farther than ``margin_m`` inside the walls and
    below the ceiling of the room of inner size ``room_size_m`` [x, y, z] (centred in x and y,
    floor at z = 0; the floor has its own filter, ``triangulation.z_floor_min_m``)."""
    points = np.asarray(points_W, float).reshape(-1, 3)
    size = np.asarray(room_size_m, float)
    if math.isinf(margin_m):
        return np.ones(len(points), bool)
    half = 0.5 * size[:2] - margin_m
    with np.errstate(invalid="ignore"):
        inside = np.all(np.abs(points[:, :2]) < half, axis=1)
        return inside & (points[:, 2] < size[2] - margin_m)
