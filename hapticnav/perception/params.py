"""The parameters of :class:`~hapticnav.perception.pipeline.PerceptionPipeline`: the corners,
the keyframe buffer and pair selection, and :class:`PerceptionParams`, which holds every
sub-block (matching, triangulation, occupancy, target detector and localiser) with the
scenario's ``perception`` defaults. Each checks its values in ``validate()``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from hapticnav.common.errors import (
    check,
    check_bool,
    check_choice,
    check_fields,
    check_int,
    check_interval,
    check_positive,
    check_range,
    check_vector,
    dotted,
)
from hapticnav.perception.keyframes import detect_corners
from hapticnav.perception.matching import MatchParams
from hapticnav.perception.occupancy import OccupancyParams
from hapticnav.perception.target_detector import TargetParams
from hapticnav.perception.target_localizer import LocalizerParams
from hapticnav.perception.triangulation import TriangulationFilter


@dataclass
class CornerParams:
    """Shi-Tomasi corner extraction of every frame (see :func:`detect_corners`)."""

    # Corners per frame (strongest first), at most; the grid's thresholds and
    # ``min_distance_px`` give fewer on most images (270-500 a frame in the replayed
    # inspections of docs/perception.md). An image textured at every pixel reaches it, at
    # about 1.6x the frame cost of 300 (benchmarks/bench_perception.py).
    max_corners: int = 600
    # Minimum corner response relative to the strongest one (OpenCV qualityLevel); with the
    # grid, the strongest of the corner's cell. 0.1 %: the round robin over the cells takes a
    # cell's weaker corners only after every cell's stronger ones, so a low threshold adds
    # corners where the image has few and takes none from elsewhere (replayed inspections:
    # recall +0.01-0.02 over 1 %, precision unchanged; bench_map_replay.py). Without the grid
    # (``grid_cells: []``) use OpenCV's usual 0.01.
    quality: float = 0.001
    # Minimum distance between corners, px at full resolution (with the grid, a corner is the
    # maximum of a square window of 2 floor(min_distance_px / downscale) + 1 px at the
    # detection's size). 5 (5 x 5 at downscale 2): more corners on weak texture; replayed
    # inspections, recall +0.03-0.09 over 7 (a 7 x 7 window), precision unchanged on
    # the external tracker's poses (docs/perception.md); 3 let weak corners mismatch
    # (precision 0.94).
    min_distance_px: float = 5.0
    # Detect on the image shrunk by this integer factor (2: ~4x cheaper; LK tracks the
    # corners at full resolution, so their sub-pixel location does not matter).
    downscale: int = 2
    # Spread the corners by a grid of (columns, rows) cells, each with an equal share of
    # ``max_corners`` and its own threshold (``quality`` times the cell's strongest response;
    # ``detect_corners``'s ``grid``); [] = one threshold over the whole image (OpenCV's
    # goodFeaturesToTrack).
    grid_cells: list[int] = field(default_factory=lambda: [8, 6])
    # With the grid: the least response relative to the image's strongest.
    floor_quality: float = 0.001

    def detect(self, gray: np.ndarray) -> np.ndarray:
        """Shi-Tomasi corners (N, 2) px of the grayscale ``gray`` (:func:`detect_corners`)."""
        return detect_corners(
            gray,
            max_corners=self.max_corners,
            quality=self.quality,
            min_distance_px=self.min_distance_px,
            downscale=self.downscale,
            grid=tuple(self.grid_cells) if self.grid_cells else None,
            floor_quality=self.floor_quality,
        )

    def validate(self, prefix: str = "corners") -> None:
        """Check every value; raises ConfigError naming ``prefix.field``, value and range."""
        check_fields(check_int, prefix, self, ("max_corners", "downscale"), 1)
        check_interval(dotted(prefix, "quality"), self.quality, above=0, at_most=1)
        check_interval(dotted(prefix, "floor_quality"), self.floor_quality, above=0, below=1)
        if self.grid_cells:
            check_vector(dotted(prefix, "grid_cells"), self.grid_cells, 2)
            for i, n in enumerate(self.grid_cells):
                check_int(f"{dotted(prefix, 'grid_cells')}[{i}]", n, 1, 64)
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
    # A map update takes its pair at least this far apart, m (0 = never), when the last
    # update's pair was a short one that refused, for their expected error alone, at least
    # ``long_pair_refused_fraction`` of its points (those that passed every other check),
    # and the buffer holds such a keyframe within ``baseline_max_m`` (else the usual pair);
    # never two long pairs in a row. Ours, beyond the paper: a point's range error grows as
    # range^2 / baseline (``triangulation.max_range_error_m``), so the paper's 15-20 cm
    # pairs map surfaces up to ~4 m only, and an obstacle the inspection sees from 4-5 m
    # alone stayed out of the map; where the short pairs map everything they see (the
    # default room) no long pair is taken (benchmarks/bench_map_replay.py).
    long_baseline_m: float = 0.3
    long_pair_refused_fraction: float = 0.1
    # Baseline of the bootstrap pair that seeds the LK depth prior when no triangulated point
    # is in view, m (small, so that the disparity stays within the LK pyramid's range).
    bootstrap_baseline_m: float = 0.05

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
        check_interval(
            dotted(prefix, "long_pair_refused_fraction"),
            self.long_pair_refused_fraction,
            above=0,
            at_most=1,
        )
        if self.long_baseline_m != 0:
            check_interval(
                dotted(prefix, "long_baseline_m"),
                self.long_baseline_m,
                above=("baseline_min_m", self.baseline_min_m),
                below=("baseline_max_m", self.baseline_max_m),
                note="or 0 (off)",
            )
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
    # matched, over two frames: the mapped frame tracks its corners forward and triangulates
    # them, the next one completes the match and inserts the points. 2 (15 Hz at 30 Hz): the
    # map counts a cube at most once per
    # ``occupancy.same_viewpoint_m`` (5 cm) of camera motion, i.e. every 5th frame at
    # 0.3 m/s, so the pairs of the frames between add almost no count at the cost of a whole
    # map update each (benchmarks/bench_perception.py sets 2 beside 1). With a rate above 1,
    # the target searches fall on the frames between the mapped frames
    # (``map_every_n_frames // 2`` frames after one).
    map_every_n_frames: int = 2
    # At most this many corners a frame are searched along their epipolar segments (the
    # corners without a depth prior: the first keyframe pair's, or when nothing triangulated
    # is in view), spread over the image; the others are left untracked this frame and get a
    # prior from the points the searched ones triangulate (0 = every corner). The search's
    # cost grows with the corners (benchmarks/bench_perception.py sets the first pair's frames
    # with 60 corners searched beside every corner).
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
    # 0.25 (the default) draws a window of about half 0.5's area, so ORB and the descriptor
    # matching cost about half: in the default 50 s experiment every windowed search found
    # the target at 0.25 as at 0.5 (74 of 74 against 71 of 71; 77 and 78 rays, estimate error
    # 4.2 and 4.1 mm), and on bench_perception's frames (752 x 480, 150 frames, searches
    # interleaved) a windowed search cost 17.7 ms CPU against 25.8 ms, its inliers 110-129
    # against 119-142 for a threshold of 15. inf = always the full frame.
    target_roi_margin: float = 0.25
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
    # Surfaces between the points of a map update (ours; the paper maps points only): the
    # points are meshed in their newest image (2-D Delaunay, ``surface_fill.py``) and each
    # triangle whose three edges are at most this long, m, counts as surface in every cube it
    # crosses (sampled every ``fill_spacing_m``), without free-space rays to it. A triangle
    # across a depth step (a near and a far obstacle's points) has a long edge and is left
    # out. 0 = points only.
    fill_max_edge_m: float = 0.4
    # Largest distance between a triangle's samples, m (under half a cube: a cube the
    # triangle crosses by more than a sliver holds a sample).
    fill_spacing_m: float = 0.04
    # A triangle seen at more than this from square-on (its normal against the ray to it),
    # deg, is left out: a point at a wrong depth among its neighbours spans triangles along
    # the line of sight.
    fill_max_incidence_deg: float = 90.0

    def validate(self, prefix: str = "perception") -> None:
        """Check every value (with its sub-sections').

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
        check_interval(dotted(prefix, "fill_max_edge_m"), self.fill_max_edge_m, at_least=0)
        check_interval(dotted(prefix, "fill_spacing_m"), self.fill_spacing_m, above=0)
        check_interval(
            dotted(prefix, "fill_max_incidence_deg"),
            self.fill_max_incidence_deg,
            above=0,
            at_most=90,
        )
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
