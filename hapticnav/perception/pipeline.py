"""The per-frame perception flow on posed grayscale images (paper, Fig. 9 "Perception").

For every image with its camera pose ``X_WC`` (from the odometry, synchronised):

1. Shi-Tomasi corners; the frame becomes the newest keyframe of the buffer.
2. Pair selection (newest + latest keyframe beyond the baseline threshold, then a finite number
   of older ones); for each candidate pair until one matches: LK + forward-backward + USAC +
   known-pose gate, triangulation, filtering (behind, parallax, > 5 m, floor), insertion into
   the occupancy map with the newest camera position. If every pair fails to match, or the
   matched pair's points all fail the filters (``KeyframeParams.retry_after_filter_failure``),
   the map is not updated this step.
3. Target: detection in the image; the observation ray of the detection is buffered; once the
   rays' spread suffices, the least-squares target estimate with outlier rejection; the map's
   target cube becomes TARGET and the cubes along the rays IGNORED.
4. Spatial/temporal vanishing around the camera position.

Depth prior for LK (our addition; the paper is silent on it). With the paper's 15-20 cm
baselines, an obstacle at 1 m moves ~80-100 px between the two keyframes, beyond what pyramidal
LK reliably recovers from a zero-motion start on repetitive texture. Each corner's LK search
therefore starts where the known relative pose puts it at a prior depth: the mean inverse depth,
in its 32-px image cell, of the last frame's triangulated points and of the map's OBSTACLE cubes
(else the median of them). When no such point is in view, a *bootstrap* pair with a short
baseline (~5 cm, small disparity) is matched first; its points only seed the prior and are not
inserted into the map. Corners without any prior (nothing triangulated in view yet) are searched
along their epipolar segments for the triangulation filter's depth interval
``[min_depth_m, max_range_m]`` (see :mod:`hapticnav.perception.epipolar_search`).

This is the public API for real images with real poses; the Drake ``perception`` LeafSystem
wraps it.
"""

from __future__ import annotations

import math
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, fields

import cv2
import numpy as np

# ``np.median`` imports ``numpy.ma`` on its first call (~0.1 s): here, at import, rather than in
# the first keyframe pair's depth prior, where it would stall a live flight's first map update.
import numpy.ma  # noqa: F401

from hapticnav.common.errors import (
    check,
    check_bool,
    check_choice,
    check_fields,
    check_int,
    check_interval,
    check_positive,
    check_range,
    dotted,
)
from hapticnav.perception._validation import (
    as_gray_image,
    as_pose,
    as_vector,
    finite,
)
from hapticnav.perception.camera_model import CameraIntrinsics, pixel_rays_W
from hapticnav.perception.epipolar_search import patches_ncc, sample_patches
from hapticnav.perception.keyframes import Keyframe, KeyframeBuffer, detect_corners
from hapticnav.perception.matching import (
    MIN_SEARCH_DEPTH_M,
    MatchParams,
    MatchResult,
    match_keyframes,
    predict_pixels,
    triangulate_match,
)
from hapticnav.perception.occupancy import CubeState, OccupancyMap, OccupancyParams
from hapticnav.perception.target import (
    MIN_ROI_PX,
    LocalizerParams,
    TargetDetection,
    TargetDetector,
    TargetLocalizer,
    TargetParams,
    plate_range_m,
)
from hapticnav.perception.triangulation import (
    TriangulationFilter,
    filter_points,
)

#: LK refinement window of :func:`match_and_triangulate`, px (see
#: ``MatchParams.lk_refine_window_px``; off in the pipeline).
TWO_VIEW_REFINE_WINDOW_PX = 7

#: Smallest padding of the target search window around the predicted outline, px (one ORB
#: border: keypoints closer than 31 px to a window edge are not extracted).
TARGET_ROI_MIN_PAD_PX = 32
#: A search window covering more than this share of the image is replaced by the full frame.
TARGET_ROI_MAX_SHARE = 0.7


@dataclass
class CornerParams:
    """Shi-Tomasi corner extraction of every frame (see :func:`detect_corners`)."""

    # Corners per frame (strongest first); ~300 keeps LK + the check under budget.
    max_corners: int = 300
    # Minimum corner response relative to the strongest one (OpenCV qualityLevel).
    quality: float = 0.01
    # Minimum distance between corners, px.
    min_distance_px: float = 7.0
    # Detect on the image shrunk by this integer factor (2: ~4x cheaper; LK tracks the
    # corners at full resolution, so their sub-pixel location does not matter).
    downscale: int = 2

    def __post_init__(self):
        self.validate(type(self).__name__)

    def detect(self, gray: np.ndarray) -> np.ndarray:
        """Shi-Tomasi corners (N, 2) px of the grayscale ``gray`` (:func:`detect_corners`)."""
        return detect_corners(
            gray,
            max_corners=self.max_corners,
            quality=self.quality,
            min_distance_px=self.min_distance_px,
            downscale=self.downscale,
        )

    def validate(self, prefix: str = "corners") -> None:
        """Check every value; raises ConfigError naming ``prefix.field``, value and range."""
        check_fields(check_int, prefix, self, ("max_corners", "downscale"), 1)
        check_interval(dotted(prefix, "quality"), self.quality, above=0, at_most=1)
        check_positive(dotted(prefix, "min_distance_px"), self.min_distance_px)


@dataclass
class KeyframeParams:
    """Keyframe buffer and pair selection (see :class:`KeyframeBuffer`)."""

    # Keyframes kept (30 Hz x 2 s).
    capacity: int = 60
    # Minimum pair baseline, m (paper, Obstacle Localization: 15-20 cm).
    baseline_min_m: float = 0.15
    # Maximum pair baseline, m (our addition: LK and odometry drift degrade beyond it).
    baseline_max_m: float = 0.6
    # Pairs tried per step (the first + the paper's "finite number of next images").
    max_candidates: int = 3
    # Also try the next candidate when a pair matched but none of its triangulated points
    # passed the filters (a scene beyond the 5 m range, or too little parallax for it). The
    # paper moves on to the next images "if no matches are found"; these are the next older
    # keyframes, a frame or two farther (~1 cm at 0.3 m/s), so they almost always fail the
    # same way, at the cost of LK + RANSAC each. Off by default: on the replayed default
    # flight (ground-truth poses) it gives the same map at the end of the inspection, for
    # more time per frame (the frames looking at the far end of the room cost 3 pairs, not 1).
    retry_after_filter_failure: bool = False
    # Baseline of the bootstrap pair that seeds the LK depth prior when no triangulated point
    # is in view, m (small, so that the disparity stays within the LK pyramid's range).
    bootstrap_baseline_m: float = 0.05

    def __post_init__(self):
        self.validate(type(self).__name__)

    def validate(self, prefix: str = "keyframes") -> None:
        """Check every value; raises ConfigError naming ``prefix.field``, value and range."""
        check_int(dotted(prefix, "capacity"), self.capacity, 2)
        check_positive(dotted(prefix, "baseline_min_m"), self.baseline_min_m)
        check_interval(
            dotted(prefix, "baseline_max_m"),
            self.baseline_max_m,
            above=("baseline_min_m", self.baseline_min_m),
            inf=True,
        )
        check_int(dotted(prefix, "max_candidates"), self.max_candidates, 1)
        check_bool(dotted(prefix, "retry_after_filter_failure"), self.retry_after_filter_failure)
        check_interval(
            dotted(prefix, "bootstrap_baseline_m"),
            self.bootstrap_baseline_m,
            above=0,
            below=("baseline_min_m", self.baseline_min_m),
        )


@dataclass
class PerceptionParams:
    """All parameters of :class:`PerceptionPipeline` (every sub-block with paper defaults)."""

    # Shi-Tomasi corners per frame.
    corners: CornerParams = field(default_factory=CornerParams)
    # Keyframe buffer and pair selection.
    keyframes: KeyframeParams = field(default_factory=KeyframeParams)
    # LK, RANSAC and known-pose gate.
    matching: MatchParams = field(default_factory=MatchParams)
    # Rejection of triangulated points (behind, parallax, 5 m range, floor).
    triangulation: TriangulationFilter = field(default_factory=TriangulationFilter)
    # The occupancy map (10 cm cubes, threshold, same-viewpoint guard, vanishing).
    occupancy: OccupancyParams = field(default_factory=OccupancyParams)
    # Target detector (ORB + homography, identification threshold).
    target: TargetParams = field(default_factory=TargetParams)
    # Target localiser (ray buffer, spread, outlier rejection).
    localizer: LocalizerParams = field(default_factory=LocalizerParams)
    # Run the target detector on every n-th frame (1 = every frame; the paper gives no rate).
    # 6 (5 Hz at 30 Hz): a search (ORB and its matching, on the frame or on a window drawn at
    # twice its size) costs about as much as the whole map update, so the rate sets most of
    # the perception's mean cost above the map's; rays 0.2 s apart still come from viewpoints
    # centimetres apart (``localizer.min_ray_spacing_m``), and the default experiment meets
    # its target and map bounds (tests/test_paper_experiment.py) at 6 as at 3.
    target_every_n_frames: int = 6
    # A search frame without the target tracked (no detection at the previous search frame)
    # runs the full-frame search only on every n-th search frame (1 = on each; a tracked
    # target whose window is too large for a windowed search is searched in the full frame
    # at each search frame). A full-frame search costs several times a windowed one (ORB
    # over the whole image: ~30 ms at 752 x 480 against ~5 ms) and, before the target is
    # found, would set most of the mean cost; 2 (2.5 Hz with the default rate) delays a
    # first identification by 0.2 s at most.
    target_full_frame_every_n_searches: int = 2
    # Update the map on every n-th frame (1 = every frame; the paper gives no rate). Every
    # frame still enters the keyframe buffer (a pair's older keyframe and the intermediate
    # views need not be mapped frames); only a mapped frame has its corners detected and is
    # matched. 2 (15 Hz at 30 Hz): the map counts a cube at most once per
    # ``occupancy.same_viewpoint_m`` (5 cm) of camera motion, i.e. every 5th frame at
    # 0.3 m/s, so the pairs of the frames between add almost no count at the cost of a whole
    # map update each (benchmarks/bench_perception.py sets 2 beside 1). With a rate above 1,
    # the target searches fall on the frames between the map updates
    # (``map_every_n_frames // 2`` frames after one), so no frame pays for both.
    map_every_n_frames: int = 2
    # At most this many corners a frame are searched along their epipolar segments (the
    # corners without a depth prior: the first keyframe pair's, or when nothing triangulated
    # is in view), spread over the image; the others are left untracked this frame and get a
    # prior from the points the searched ones triangulate (0 = every corner). The search's
    # cost grows with the corners: in the default experiment the first pair's frame, every
    # corner searched, cost 69 ms CPU (a mapped frame 12 ms); 60 corners, 24 ms.
    search_max_corners: int = 60
    # Once the target is localised, the detector runs only when the estimate projects into
    # the image enlarged by this fraction of its size on each side (and lies in front of the
    # camera, within the triangulation range + 1 m); inf = always run it.
    target_view_margin: float = 0.25
    # Once the previous target search identified the target, the next one runs the detector
    # only in a window: the last detection's outline moved into the current view by the known
    # relative pose (at the target estimate's depth, else ``matching.depth_prior_m``),
    # enlarged on each side by this fraction of the outline's larger side (at least
    # ``TARGET_ROI_MIN_PAD_PX``), with the ORB budget scaled to the window's area (the
    # full-frame keypoint density). ORB's cost is roughly proportional to the area
    # (benchmark's textured wall at 752 x 480: ~4.5 ms instead of ~19 ms per search). A miss
    # returns to the full frame at the next search. 0.5: on the replayed default flight, with a
    # search on every 3rd frame, the windowed searches (115 of 500) found the target as often
    # as the full frame did (128 vs 126 detections; estimate error 1.2 vs 1.1 cm); 1.0 gave
    # the same detections but more windows above ``TARGET_ROI_MAX_SHARE`` (89 windowed).
    # inf = always the full frame.
    target_roi_margin: float = 0.5
    # Pixel of a detection that defines its observation ray: "center" (the target image's
    # centre through the homography: the same physical point in every view) or "centroid"
    # (the paper's centre of mass of the matched keypoints; varies with which keypoints match).
    target_ray_pixel: str = "center"
    # Apply the map's spatial/temporal vanishing around the camera every frame.
    vanish: bool = True
    # Run the target detector in a worker thread, overlapping the map update (OpenCV releases
    # the GIL; results are identical to the sequential order). Off by default: OpenCV already
    # parallelises LK and ORB over the cores, and on a loaded machine the thread is slower
    # (benchmarks/bench_perception.py compares both).
    parallel_target: bool = False
    # Side of the image cells over which the LK depth prior is averaged, px.
    depth_prior_cell_px: int = 32
    # Intermediate-view check of the triangulated points (multi-baseline stereo): each point is
    # projected into the buffered keyframes nearest to these fractions of the way from the
    # pair's newest keyframe to its older one (each within 0.15 of the baseline of its
    # fraction), and kept only if its patches there look, on average, like the one at its
    # corner in the newest image (zero-mean NCC of ``third_view_patch_px`` patches, mean over
    # the views found, at least ``third_view_min_ncc``; 0 = off). A repeated texture (bricks,
    # tiles, coins) lets a corner match a repetition k periods away in the other image,
    # consistently with the epipolar geometry and the forward-backward check, and the map then
    # holds a phantom surface at the wrong depth, which depth priors from it propagate. At a
    # fraction f of the baseline the wrong depth projects f * k periods off: at 1/4, 1/2 and
    # 3/4 only k a multiple of 4 lands on the texture in every view. Points whose projection
    # leaves every intermediate image are kept.
    third_view_fractions: list[float] = field(default_factory=lambda: [0.25, 0.5, 0.75])
    third_view_min_ncc: float = 0.6
    # Side of the compared patches, px (odd).
    third_view_patch_px: int = 9

    def __post_init__(self):
        self.validate(type(self).__name__)

    def validate(self, prefix: str = "perception") -> None:
        """Check every value (also after ``yaml_load_typed``, which assigns the fields after
        construction).

        Raises:
            ConfigError: naming the dotted field (``prefix`` + field path), the value and what
                is allowed, e.g. ``perception.occupancy.cube_size_m: got -0.1; allowed: a
                number > 0``.
        """
        for f in fields(self):
            section = getattr(self, f.name)
            if hasattr(section, "validate"):
                section.validate(dotted(prefix, f.name))
        names = (
            "target_every_n_frames",
            "target_full_frame_every_n_searches",
            "map_every_n_frames",
            "depth_prior_cell_px",
        )
        check_fields(check_int, prefix, self, names, 1)
        check_int(dotted(prefix, "search_max_corners"), self.search_max_corners, 0)
        for name in ("target_view_margin", "target_roi_margin"):
            check_interval(dotted(prefix, name), getattr(self, name), at_least=0, inf=True)
        check_choice(
            dotted(prefix, "target_ray_pixel"), self.target_ray_pixel, ("center", "centroid")
        )
        check_fields(check_bool, prefix, self, ("vanish", "parallel_target"))
        check_range(dotted(prefix, "third_view_min_ncc"), self.third_view_min_ncc, 0.0, 1.0)
        fractions = self.third_view_fractions
        name = dotted(prefix, "third_view_fractions")
        check(
            isinstance(fractions, (list, tuple)) and len(fractions) > 0,
            name,
            fractions,
            "a non-empty list of fractions in (0, 1)",
        )
        for i, fraction in enumerate(fractions):
            check_interval(f"{name}[{i}]", fraction, above=0, below=1)
        patch = self.third_view_patch_px
        check_int(dotted(prefix, "third_view_patch_px"), patch, 3)
        check(patch % 2 == 1, dotted(prefix, "third_view_patch_px"), patch, "an odd integer >= 3")


@dataclass
class FrameDiagnostics:
    """What :meth:`PerceptionPipeline.process` did with one frame (counts, times in ms)."""

    time_s: float = 0.0
    n_corners: int = 0  # Shi-Tomasi corners of the frame
    n_pairs_tried: int = 0  # candidate pairs matched this frame
    bootstrapped: bool = False  # a bootstrap pair seeded the LK depth prior this frame
    n_depth_prior: int = 0  # corners whose LK depth prior came from triangulated data
    map_updated: bool = False  # a pair succeeded and its points were inserted
    baseline_m: float = float("nan")  # baseline of the successful pair, m
    n_tracked: int = 0  # LK tracks of the last pair tried
    n_fb_ok: int = 0  # ... after the forward-backward check
    n_ransac_inliers: int = 0  # ... after RANSAC
    n_inliers: int = 0  # ... after the known-pose gate (final matches)
    n_points: int = 0  # triangulated points passing the filters
    n_counted: int = 0  # cubes whose inlier count was incremented
    n_vanished: int = 0  # cubes removed by vanishing
    target_searched: bool = False  # the target detector ran on this frame
    target_roi: bool = False  # ... on a window around the predicted target, not the full frame
    target_detected: bool = False  # target identified in this frame
    target_inliers: int = 0  # homography inliers of the detection
    target_valid: bool = False  # a target estimate exists (after this frame)
    n_target_rays: int = 0  # rays used by the target estimate
    failure: str = ""  # reason the map was not updated, if it was not
    ms_corners: float = 0.0
    ms_matching: float = 0.0  # matching + triangulation + insertion
    ms_target: float = 0.0
    ms_total: float = 0.0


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

    def process(self, time_s: float, gray: np.ndarray, X_WC) -> FrameDiagnostics:
        """Process one frame: uint8 grayscale image at ``time_s`` s seen from pose ``X_WC``.

        Returns the frame's :class:`FrameDiagnostics`; the map and target estimate are
        updated in place.
        """
        start = time.perf_counter()
        time_s = finite(time_s, "time_s")
        gray = as_gray_image(gray, "gray")
        X_WC = as_pose(X_WC, "X_WC")
        expected = (self.intrinsics.height, self.intrinsics.width)
        if gray.shape != expected:
            raise ValueError(
                f"gray must have the intrinsics' size {expected} (rows, cols); got {gray.shape}"
            )
        diag = FrameDiagnostics(time_s=time_s)
        cp = self.params.corners
        self.last_points_W = np.zeros((0, 3))

        map_frame = self._frame_index % self.params.map_every_n_frames == 0
        corners = cp.detect(gray) if map_frame else None
        diag.n_corners = 0 if corners is None else len(corners)
        keyframe = Keyframe(time_s=time_s, gray=gray, X_WC=X_WC, corners=corners)
        self.keyframes.add(keyframe)
        t_corners = time.perf_counter()
        diag.ms_corners = 1e3 * (t_corners - start)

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
        if map_frame:
            self._update_map(diag)
        t_map = time.perf_counter()
        diag.ms_matching = 1e3 * (t_map - t_corners)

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
        keep = np.ones(len(points_W), bool)
        baseline = np.linalg.norm(first.p_WC - second.p_WC)
        frames = [f for f in self.keyframes if f is not first and f is not second]
        if not frames or baseline <= 0:
            return keep
        distances = np.linalg.norm(np.array([f.p_WC for f in frames]) - first.p_WC, axis=1)
        chosen: list[int] = []
        for fraction in self.params.third_view_fractions:
            i = int(np.argmin(np.abs(distances - fraction * baseline)))
            if abs(distances[i] - fraction * baseline) <= 0.15 * baseline and i not in chosen:
                chosen.append(i)
        if not chosen:
            return keep
        patch = self.params.third_view_patch_px
        margin = patch // 2 + 1
        uv_first = self._project_inside(first.X_WC, points_W, margin)
        in_first = np.all(np.isfinite(uv_first), axis=1)
        if not in_first.any():
            return keep
        index = np.flatnonzero(in_first)
        first_patches = sample_patches(first.gray_float32(), uv_first[index], patch)
        ncc_sum = np.zeros(len(index))
        n_views = np.zeros(len(index), int)
        for i in chosen:
            uv = self._project_inside(frames[i].X_WC, points_W[index], margin)
            inside = np.all(np.isfinite(uv), axis=1)
            if inside.any():
                ncc_sum[inside] += patches_ncc(
                    (first_patches[0][inside], first_patches[1][inside]),
                    sample_patches(frames[i].gray_float32(), uv[inside], patch),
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

    def _bootstrap(self, diag: FrameDiagnostics) -> None:
        """Seed the depth prior from a short-baseline pair (points not inserted in the map)."""
        frames = list(self.keyframes)
        newest = frames[-1]
        older = frames[-2::-1]
        if not older:
            return
        distances = np.array([np.linalg.norm(f.X_WC[:3, 3] - newest.X_WC[:3, 3]) for f in older])
        target = self.params.keyframes.bootstrap_baseline_m
        eligible = np.flatnonzero(distances >= 0.5 * target)
        if len(eligible) == 0:
            return
        partner = older[eligible[np.argmin(np.abs(distances[eligible] - target))]]
        match = match_keyframes(
            newest,
            partner,
            self.intrinsics,
            self.params.matching,
            depth_range_m=search_depth_range_m(self.params.triangulation),
            max_searched_corners=self.params.search_max_corners or None,
        )
        if not match.ok:
            return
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

    def _update_map(self, diag: FrameDiagnostics) -> None:
        pairs = self.keyframes.candidate_pairs()
        if not pairs:
            diag.failure = "no keyframe beyond the baseline threshold"
            return
        newest = pairs[0][0]
        depths, diag.n_depth_prior = self._depth_prior(newest)
        if diag.n_depth_prior == 0:
            self._bootstrap(diag)
            depths, diag.n_depth_prior = self._depth_prior(newest)
        for first, second in pairs:
            diag.n_pairs_tried += 1
            match = match_keyframes(
                first,
                second,
                self.intrinsics,
                self.params.matching,
                corner_depths_m=depths,
                depth_range_m=search_depth_range_m(self.params.triangulation),
                max_searched_corners=self.params.search_max_corners or None,
            )
            self.last_match = match
            d = match.diagnostics
            diag.n_tracked, diag.n_fb_ok = d.n_tracked, d.n_fb_ok
            diag.n_ransac_inliers, diag.n_inliers = d.n_ransac_inliers, d.n_gate_inliers
            if not match.ok:
                diag.failure = d.failure
                continue
            triangulation = triangulate_match(first, second, match, self.intrinsics)
            keep = filter_points(
                triangulation,
                self.params.triangulation,
                focal_px=self.intrinsics.focal_mean_px,
            )
            points = triangulation.points_W[keep]
            if self.params.third_view_min_ncc > 0 and len(points):
                points = points[self._third_view_consistent(first, second, points)]
            diag.n_points = len(points)
            if len(points) == 0:
                diag.failure = "no triangulated point passed the filters"
                if self.params.keyframes.retry_after_filter_failure:
                    continue
                return
            # Every point seeds the next depth prior; those on the room's known walls and
            # ceiling are not mapped (``occupancy.wall_margin_m``).
            self._seed_points_W = points
            if self.room_size_m is not None:
                margin = self.params.occupancy.wall_margin_m
                points = points[inside_room(points, self.room_size_m, margin)]
            diag.n_counted = self.map.insert_points(points, first.X_WC[:3, 3], first.time_s)
            self.last_points_W = points
            self.last_points_origin_W = first.X_WC[:3, 3].copy()
            diag.map_updated = True
            diag.baseline_m = float(np.linalg.norm(first.X_WC[:3, 3] - second.X_WC[:3, 3]))
            diag.failure = ""
            return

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
