"""Benchmark of the perception algorithms (hapticnav.perception) on synthetic frames.

Prints medians and 95th percentiles (ms) of:
  * the per-frame pipeline cost at 752 x 480 and 376 x 240 (a textured wall with a target
    logo, camera sweeping at ~0.4 m/s, 30 Hz): map only, the target searched on every frame,
    and every 6th frame (the default) on the full frame (the ablation, "before") or
    in a window around the target once found (the default); one line per image size gives the
    default's median and p95 with the before/after ratios. The variants run interleaved frame
    by frame, so a load change on the machine hits them alike. With the search on every 6th
    frame the median is the ~60th percentile of the frames without a search (the sixth of the
    frames with one all lie above it): it follows the map update's cost, the search cost
    shows in the p95 and the mean; a line per image size sets the default intermediate-view
    check (keyframes at 1/4, 1/2 and 3/4 of the baseline) beside the halfway view alone, one
    the default search rate beside every 3rd frame, and one the default rates (the map on
    every 2nd frame, a full-frame search on every 2nd search frame, the epipolar search
    bounded) beside the map on every frame with a full-frame search at each search frame
    (``cpu mapped``: the median over the frames with a map update's first half, ``cpu 2nd``
    over those with its second half, the next frame, and no target search),
  * the map update with its fast paths beside the straightforward code they replace (the same
    map to the bit), with the frame completing the first keyframe pair,
  * the first keyframe pair's two frames (its bootstrap pair's corners searched along their
    epipolar segments) and the first map update's against the frames of the updates after
    them, with the search bounded (the default) and over every corner,
  * map insertion cost against the number of points (100, 1k, 10k) into a populated map, with
    the free-space evidence and without it, side by side,
  * centers() on an unchanged map (the 100 Hz force-field query),
  * target detection cost per frame (full frame, in a window around the target, no target).

Columns: wall-clock median and p95 per frame, ``cpu`` the median process CPU time per frame
(OpenCV on one thread, as in the perception worker; unlike the wall time it hardly moves when
other processes load the machine), its
mean and p95, ``cpu mapped`` its median over the frames with a map update's first half and
``cpu 2nd`` over those with its second half, then the medians of the stages over the first
halves (corners, matching + triangulation) and over the searches (target). A map update is
spread over two frames (the mapped frame and the next), so with the map on every 2nd frame
every frame carries one half, and a search frame a half and the search.

Run: python benchmarks/bench_perception.py [--frames N] [--write-docs]. Timings on a shared
2-core machine vary by +-30 %; compare the columns of one run, not runs with each other.
``--write-docs`` puts the tables in this benchmark's section of docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import _report
import cv2
import numpy as np

from hapticnav.perception import (
    CameraIntrinsics,
    CubeState,
    KeyframeParams,
    MatchParams,
    OccupancyMap,
    OccupancyParams,
    PerceptionParams,
    PerceptionPipeline,
    TargetDetector,
    look_at,
)
from hapticnav.perception.synthetic import TexturedPlane, random_logo, render_planes, wall_plane

#: The straightforward implementations the fast paths replace live beside the test that checks
#: them against each other to the bit (tests/perception/test_fast_paths.py).
TESTS_DIR = Path(__file__).resolve().parents[1] / "tests" / "perception"

#: Targets at 752 x 480, CPU ms a frame: the median and the mean (what a 30 Hz budget pays).
TARGET_CPU_MEDIAN_MS, TARGET_CPU_MEAN_MS = 5.0, 8.0


def _stats(samples_ms) -> tuple[float, float]:
    a = np.asarray(samples_ms, dtype=float)
    return float(np.median(a)), float(np.percentile(a, 95))


def _median_or_nan(samples) -> float:
    return float(np.median(samples)) if len(samples) else float("nan")


def _scene(logo):
    pixel = 0.002
    h, w = logo.shape
    centre = np.array([2.499, 0.3, 1.3])
    origin = centre + [0.0, pixel * (w - 1) / 2, pixel * (h - 1) / 2]
    return [
        wall_plane(x_m=2.5, y_range_m=(-2.5, 2.5), z_range_m=(0.0, 2.5), seed=3),
        TexturedPlane(logo, origin, [0.0, -1.0, 0.0], [0.0, 0.0, -1.0], pixel),
    ]


def _frames(intrinsics, planes, n):
    frames = []
    for i in range(n):
        s = i / max(n - 1, 1)
        p_WC = np.array([0.3 * s, -0.6 + 1.2 * s, 1.2 + 0.1 * np.sin(3 * s)])
        X_WC = look_at(p_WC, [2.5, 0.5 * p_WC[1] + 0.1, 1.2])
        frames.append((i / 30.0, render_planes(planes, intrinsics, X_WC)[0], X_WC))
    return frames


#: The default search rate, as a label ("every 6th").
EVERY = f"every {PerceptionParams().target_every_n_frames}th"
#: Variants of the per-frame benchmark: label, with target?, parameters. "before" is the
#: ablation without the windowed target search (every search on the full frame) and without
#: the end of the step after a pair whose points all fail the filters (no such pair on this
#: wall, 2.5 m away: the rows differ by the target search).
VARIANTS = (
    ("map only", False, PerceptionParams()),
    (
        "target every frame, full frame",
        True,
        PerceptionParams(target_every_n_frames=1, target_roi_margin=math.inf),
    ),
    (
        f"{EVERY}, full frame (before)",
        True,
        PerceptionParams(
            target_roi_margin=math.inf,
            keyframes=KeyframeParams(retry_after_filter_failure=True),
        ),
    ),
    (f"{EVERY}, window (default)", True, PerceptionParams()),
    (f"{EVERY}, window, thread", True, PerceptionParams(parallel_target=True)),
    (
        f"{EVERY}, window, one-depth LK",
        True,
        PerceptionParams(matching=MatchParams(lk_initial_guess="depth_prior")),
    ),
    (f"{EVERY}, window, halfway view only", True, PerceptionParams(third_view_fractions=[0.5])),
    ("every 3rd, window", True, PerceptionParams(target_every_n_frames=3)),
    (
        "map every frame, full frame each search",
        True,
        PerceptionParams(
            map_every_n_frames=1, target_full_frame_every_n_searches=1, search_max_corners=0
        ),
    ),
    (f"{EVERY}, window, points only (no mesh)", True, PerceptionParams(fill_max_edge_m=0.0)),
)
BEFORE, DEFAULT = 2, 3  # indices into VARIANTS
#: The matcher before the epipolar search: corners without a depth prior started at
#: ``depth_prior_m`` (2 m).
PREVIOUS_MATCHER = 5
#: The intermediate-view check with the halfway keyframe alone (the check's first version).
HALFWAY_VIEW = 6
#: The search on every 3rd frame (10 Hz at 30 Hz).
EVERY_THIRD = 7
#: The rates before the map's and the full-frame search's: the map updated on every frame, a
#: full-frame search on every search frame, every corner searched along its segment.
EVERY_FRAME = 8
#: The map of the points alone, without the mesh between them (``fill_max_edge_m: 0``).
POINTS_ONLY = 9


def bench_pipeline(frames_n: int) -> list[dict]:
    """Every variant on the same frames, interleaved frame by frame (a load change on the
    shared machine then hits every variant alike), OpenCV on one thread as in the perception
    worker (``PipelineWorker(opencv_threads=1)``: what a run pays; the thread variant's
    detector thread still overlaps the map update)."""
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        return _bench_pipeline(frames_n)
    finally:
        cv2.setNumThreads(threads)


def _bench_pipeline(frames_n: int) -> list[dict]:
    logo = random_logo(240, 320, seed=11)
    planes = _scene(logo)
    rows = []
    for scale in (1.0, 0.5):
        intrinsics = CameraIntrinsics.from_fov().scaled(scale)
        frames = _frames(intrinsics, planes, frames_n)
        pipelines = [
            PerceptionPipeline(intrinsics, params, target_image=logo if target else None)
            for _, target, params in VARIANTS
        ]
        diagnostics = [[] for _ in VARIANTS]
        cpu_ms = [[] for _ in VARIANTS]
        for t, g, X in frames:
            for k, pipeline in enumerate(pipelines):
                start_cpu = time.process_time()
                diagnostics[k].append(pipeline.process(t, g, X))
                cpu_ms[k].append(1e3 * (time.process_time() - start_cpu))
        for (label, target, _), pipeline, diags, cpu in zip(
            VARIANTS, pipelines, diagnostics, cpu_ms, strict=True
        ):
            pipeline.close()
            steady = diags[15:]  # after the buffer reaches the baseline
            total = [d.ms_total for d in steady]
            searched = [d for d in steady if d.target_searched]
            mapped = [d for d in steady if d.n_corners]  # the frames with a map update
            error = (
                np.linalg.norm(pipeline.target_estimate - [2.499, 0.3, 1.3])
                if pipeline.target_estimate is not None
                else float("nan")
            )
            rows.append(
                {
                    "image": f"{intrinsics.width}x{intrinsics.height}",
                    "label": label,
                    "median": float(np.median(total)),
                    "p95": float(np.percentile(total, 95)),
                    "mean": float(np.mean(total)),
                    "cpu": float(np.median(cpu[15:])),
                    "cpu_mean": float(np.mean(cpu[15:])),
                    "cpu_p95": float(np.percentile(cpu[15:], 95)),
                    # Frames with a map update's first half (their corners detected) ...
                    "cpu_mapped": float(
                        np.median([c for c, d in zip(cpu[15:], steady, strict=True) if d.n_corners])
                    ),
                    # ... and with its second half (at the next frame), without a target search.
                    "cpu_completed": _median_or_nan(
                        [
                            c
                            for c, d in zip(cpu[15:], steady, strict=True)
                            if d.n_pairs_tried and not d.n_corners and not d.target_searched
                        ]
                    ),
                    "corners": float(np.median([d.ms_corners for d in mapped])),
                    "match": float(np.median([d.ms_matching for d in mapped])),
                    "target": float(np.median([d.ms_target for d in searched])) if target else 0,
                    "searches": f"{len(searched)}/{sum(d.target_roi for d in searched)}",
                    "found": sum(d.target_detected for d in searched),
                    # ... reported by the frames completing the updates.
                    "inliers": _median_or_nan([d.n_inliers for d in steady if d.n_pairs_tried]),
                    "obstacle": pipeline.map.counts()[CubeState.OBSTACLE],
                    "error_cm": error * 100,
                }
            )
    return rows


def bench_opencv_threads(frames_n: int) -> list[dict]:
    """The default pipeline at 752 x 480 with OpenCV on one thread (the perception worker's
    default, ``PipelineWorker(opencv_threads=1)``) and on OpenCV's default count, interleaved
    frame by frame (``cv2.setNumThreads`` before each frame; it is process-wide)."""
    logo = random_logo(240, 320, seed=11)
    intrinsics = CameraIntrinsics.from_fov()
    frames = _frames(intrinsics, _scene(logo), frames_n)
    default_threads = cv2.getNumThreads()
    counts = (1, default_threads)
    pipelines = [PerceptionPipeline(intrinsics, target_image=logo) for _ in counts]
    wall = [[] for _ in counts]
    cpu = [[] for _ in counts]
    for t, g, X in frames:
        for k, (threads, pipeline) in enumerate(zip(counts, pipelines, strict=True)):
            cv2.setNumThreads(threads)
            start, start_cpu = time.perf_counter(), time.process_time()
            pipeline.process(t, g, X)
            wall[k].append(1e3 * (time.perf_counter() - start))
            cpu[k].append(1e3 * (time.process_time() - start_cpu))
    cv2.setNumThreads(default_threads)
    for pipeline in pipelines:
        pipeline.close()
    same = np.array_equal(*(p.map.centers(CubeState.OBSTACLE) for p in pipelines))
    return [
        {
            "threads": threads,
            "median": float(np.median(w[15:])),
            "mean": float(np.mean(w[15:])),
            "cpu_mean": float(np.mean(c[15:])),
            "same_map": same,
        }
        for threads, w, c in zip(counts, wall, cpu, strict=True)
    ]


def _reference_paths():
    """``[(module, name, straightforward function)]`` of the fast paths (see TESTS_DIR)."""
    import hapticnav.perception.epipolar_search as epipolar_search
    import hapticnav.perception.matching as matching
    from hapticnav.perception.keyframes import Keyframe

    sys.path.insert(0, str(TESTS_DIR))
    try:
        import test_fast_paths as reference
    finally:
        sys.path.remove(str(TESTS_DIR))
    return [
        (epipolar_search, "_normalised_patches", reference.reference_normalised_patches),
        (matching, "search_segments", reference.reference_search_segments),
        (Keyframe, "gray_float32", reference.reference_gray_float32),
    ]


def bench_fast_paths(frames_n: int) -> dict:
    """The default map update (no target) at 752 x 480 with its fast paths and with the
    straightforward code they replace, interleaved frame by frame, OpenCV on one thread (the
    perception worker's setting): CPU ms a frame (median and mean once the keyframe buffer is
    full, from frame ``capacity`` on: the steady state of a flight), the first keyframe pair's
    frame (its bootstrap pair searches every corner's epipolar
    segment) and whether the maps are the same to the bit; then the epipolar search of every
    corner of that pair alone, both ways."""
    from hapticnav.perception.epipolar_search import (
        epipolar_segments,
        pyramid_level,
        search_segments,
    )
    from hapticnav.perception.keyframes import detect_corners
    from hapticnav.perception.two_view import search_depth_range_m

    logo = random_logo(240, 320, seed=11)
    intrinsics = CameraIntrinsics.from_fov()
    full = KeyframeParams().capacity
    frames = _frames(intrinsics, _scene(logo), max(frames_n, full + 30))
    paths = _reference_paths()
    fast_functions = [getattr(module, name) for module, name, _ in paths]
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    pipelines = [PerceptionPipeline(intrinsics) for _ in range(2)]
    cpu = [[], []]
    first_pair = [None, None]
    try:
        for t, g, X in frames:
            for k, pipeline in enumerate(pipelines):
                for (module, name, reference), fast in zip(paths, fast_functions, strict=True):
                    setattr(module, name, fast if k == 0 else reference)
                start = time.thread_time()
                diag = pipeline.process(t, g, X)
                cpu[k].append(1e3 * (time.thread_time() - start))
                if diag.bootstrapped and first_pair[k] is None:
                    first_pair[k] = cpu[k][-1]
        for (module, name, _), fast in zip(paths, fast_functions, strict=True):
            setattr(module, name, fast)
        # The first pair's bootstrap search alone: every corner, both images' pyramids.
        frame_a, frame_b = frames[12], frames[10]
        level = MatchParams().search_level
        level_a, level_b = pyramid_level(frame_a[1], level), pyramid_level(frame_b[1], level)
        pixels = detect_corners(frame_a[1], downscale=2).astype(np.float64)
        segments = epipolar_segments(
            intrinsics,
            frame_a[2],
            frame_b[2],
            pixels,
            search_depth_range_m(PerceptionParams().triangulation),
        )
        options = dict(patch_px=7, step_px=1.0, min_ncc=0.5, min_margin=0.1)
        search_ms = [[], []]
        for _ in range(15):
            for k, function in enumerate((search_segments, paths[1][2])):
                start = time.thread_time()
                function(level_a, level_b, level, pixels, segments, **options)
                search_ms[k].append(1e3 * (time.thread_time() - start))
    finally:
        for (module, name, _), fast in zip(paths, fast_functions, strict=True):
            setattr(module, name, fast)
        cv2.setNumThreads(threads)
    maps = [(p.map._codes, p.map._count, p.map._state) for p in pipelines]
    same = all(np.array_equal(a, b) for a, b in zip(*maps, strict=True))
    return {
        "rows": [
            {
                "label": label,
                "median": float(np.median(c[full:])),
                "mean": float(np.mean(c[full:])),
                "first_pair": first,
                "search": float(np.median(s)),
            }
            for label, c, first, s in zip(
                ("fast paths (default)", "straightforward code"),
                cpu,
                first_pair,
                search_ms,
                strict=True,
            )
        ],
        "same": same,
        "corners": len(pixels),
    }


def bench_first_pair(frames_n: int) -> list[dict]:
    """The first keyframe pair (no depth prior yet: a bootstrap pair, its corners searched along
    their epipolar segments, whose points seed the prior of the next update) against the map
    updates after it, the default map update at 752 x 480 (no target, OpenCV on one thread),
    with the search bounded (``search_max_corners``, the default) and with every corner
    searched: CPU ms of the bootstrap update's two frames (its start, its completion), of the
    first map update's (the next one, every corner with a prior), and the median frame of the
    updates after it (either half), with the ratio of the dearest of the first pair's frames to
    that median; the variants interleaved frame by frame."""
    logo = random_logo(240, 320, seed=11)
    intrinsics = CameraIntrinsics.from_fov()
    frames = _frames(intrinsics, _scene(logo), frames_n)
    variants = (
        ("bounded (default)", PerceptionParams()),
        ("every corner", PerceptionParams(search_max_corners=0)),
    )
    pipelines = [PerceptionPipeline(intrinsics, params) for _, params in variants]
    cpu = [[] for _ in variants]
    diagnostics = [[] for _ in variants]
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        for t, g, X in frames:
            for k, pipeline in enumerate(pipelines):
                start = time.thread_time()
                diagnostics[k].append(pipeline.process(t, g, X))
                cpu[k].append(1e3 * (time.thread_time() - start))
    finally:
        cv2.setNumThreads(threads)
    rows = []
    for (label, params), c, diags in zip(variants, cpu, diagnostics, strict=True):
        done = next(i for i, d in enumerate(diags) if d.bootstrapped)  # its completion
        begun = done - 1  # its start (the update's second half runs at the next frame)
        first_map = next(i for i in range(done + 1, len(diags)) if diags[i].n_corners)
        later = [
            x
            for x, d in zip(c[first_map + 2 :], diags[first_map + 2 :], strict=True)
            if d.n_corners or d.n_pairs_tried
        ]
        rows.append(
            {
                "label": label,
                "searched": params.search_max_corners or "all",
                "first": (c[begun], c[done]),
                "first_map": (c[first_map], c[first_map + 1]),
                "mapped": float(np.median(later)),
                "tracked": diags[done].n_tracked,
            }
        )
    return rows


def bench_insertion() -> list[tuple]:
    """Insertion of n points into a map of ~15k cubes, with the free-space evidence (the
    default) and without it (``free_space_excess: 0``, the paper's map), interleaved on the same
    maps and points: (n, median, p95, median without, its p95, cubes)."""
    rng = np.random.default_rng(0)
    rows = []
    for n in (100, 1_000, 10_000):
        samples = {True: [], False: []}
        for repeat in range(30):
            base = OccupancyMap(OccupancyParams(free_space_excess=0))
            base.insert_points(rng.uniform(0, 4, (20_000, 3)), np.zeros(3), 0.0)  # ~15k cubes
            points = rng.uniform(0, 4, (n, 3))
            for carving in (True, False):
                m = base.copy()
                m.params.free_space_excess = OccupancyParams().free_space_excess if carving else 0
                start = time.perf_counter()
                m.insert_points(points, np.array([0.1 * (repeat + 1), 0.0, 0.0]), 1.0)
                samples[carving].append(1e3 * (time.perf_counter() - start))
        rows.append((n, *_stats(samples[True]), *_stats(samples[False]), len(m)))
    return rows


def bench_centers() -> tuple[float, float, float]:
    rng = np.random.default_rng(1)
    m = OccupancyMap()
    for k in range(4):
        m.insert_points(rng.uniform(0, 4, (20_000, 3)), np.array([0.1 * k, 0, 0]), 0.0)
    start = time.perf_counter()
    m.centers(CubeState.OBSTACLE)
    first_ms = 1e3 * (time.perf_counter() - start)
    samples = []
    for _ in range(1000):
        start = time.perf_counter()
        m.centers(CubeState.OBSTACLE)
        samples.append(1e6 * (time.perf_counter() - start))
    return first_ms, *_stats(samples)


def bench_target(n: int = 40) -> list[tuple]:
    logo = random_logo(240, 320, seed=11)
    detector = TargetDetector(logo)
    intrinsics = CameraIntrinsics.from_fov()
    frames = _frames(intrinsics, _scene(logo), n)
    empty = _frames(intrinsics, [wall_plane(x_m=2.5, seed=3)], 10)
    rows = []
    for label, images, windowed in (
        ("with target", frames, False),
        ("with target, window", frames, True),
        ("without target", empty, False),
    ):
        samples, hits = [], 0
        for _, gray, X_WC in images:
            roi = _target_window(intrinsics, X_WC) if windowed else None
            start = time.perf_counter()
            hits += detector.detect(gray, roi) is not None
            samples.append(1e3 * (time.perf_counter() - start))
        rows.append((label, *_stats(samples), hits, len(images)))
    return rows


def _target_window(intrinsics, X_WC) -> tuple[int, int, int, int]:
    """The target's true outline in the image, enlarged on each side by half its larger side
    (the default ``target_roi_margin``), clipped to the image."""
    half_w, half_h = 0.002 * 320 / 2, 0.002 * 240 / 2
    corners_W = np.array(
        [[2.499, 0.3 + dy, 1.3 + dz] for dy in (-half_w, half_w) for dz in (-half_h, half_h)]
    )
    uv = intrinsics.project((corners_W - X_WC[:3, 3]) @ X_WC[:3, :3])
    low, high = uv.min(axis=0), uv.max(axis=0)
    pad = max(0.5 * float(np.max(high - low)), 32)
    return (
        max(0, math.floor(low[0] - pad)),
        max(0, math.floor(low[1] - pad)),
        min(intrinsics.width, math.ceil(high[0] + pad)),
        min(intrinsics.height, math.ceil(high[1] + pad)),
    )


def _beside_default(rows, variant: int):
    """``(row of variant, row of the default)`` for each image of :func:`bench_pipeline`'s
    rows (one block of ``len(VARIANTS)`` rows per image)."""
    for block in range(0, len(rows), len(VARIANTS)):
        yield rows[block + variant], rows[block + DEFAULT]


def main(argv=None) -> None:
    """Run every benchmark and print the tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=90, help="frames per pipeline run")
    args, report = _report.parse(parser, __file__, argv)

    table = report.table(
        ["image", ("variant", 37), "median", "p95", "mean", "cpu", "cpu mean", "cpu p95",
         "cpu mapped", "cpu 2nd", "corners", "match", "target", "srch/win", "found", "inliers",
         "OBSTACLE", "tgt err cm"],
        title=(
            f"Per-frame pipeline cost (ms; targets at 752x480: cpu median <= "
            f"{TARGET_CPU_MEDIAN_MS} ms, cpu mean <= {TARGET_CPU_MEAN_MS} ms)"
        ),
    )  # fmt: skip
    rows = bench_pipeline(args.frames)
    for r in rows:
        table.add(
            r["image"], r["label"], f"{r['median']:.2f}", f"{r['p95']:.2f}", f"{r['mean']:.2f}",
            f"{r['cpu']:.1f}", f"{r['cpu_mean']:.1f}", f"{r['cpu_p95']:.1f}",
            f"{r['cpu_mapped']:.1f}", f"{r['cpu_completed']:.1f}", f"{r['corners']:.2f}",
            f"{r['match']:.2f}",
            f"{r['target']:.2f}", r["searches"], r["found"],
            f"{r['inliers']:.0f}", r["obstacle"], f"{r['error_cm']:.2f}",
        )  # fmt: skip
    report.note(
        "(cpu mapped: median over the frames with a map update's first half (corners, forward "
        "tracks, their triangulation); cpu 2nd: over the frames with its second half (the next "
        "frame: backward tracks, RANSAC, intermediate views, insertion) and no target search; "
        "with the map on every frame each frame has both; target: median ms of the searches; "
        "srch/win: searches / of them in a window; found: searches that identified the target)"
    )
    for before, after in _beside_default(rows, BEFORE):
        report.note(
            f"{after['image']} default: median {after['median']:.2f} ms, p95 {after['p95']:.2f} "
            f"ms (before: {before['median']:.2f}, {before['p95']:.2f}); before/after: median "
            f"{before['median'] / after['median']:.2f}x, p95 {before['p95'] / after['p95']:.2f}x, "
            f"mean {before['mean'] / after['mean']:.2f}x, cpu mean "
            f"{before['cpu_mean'] / after['cpu_mean']:.2f}x"
        )
    for before, after in _beside_default(rows, PREVIOUS_MATCHER):
        report.note(
            f"{after['image']} matcher: default (epipolar search where no prior) "
            f"median {after['median']:.2f} ms, cpu mean {after['cpu_mean']:.1f} ms, "
            f"{after['obstacle']} OBSTACLE cubes; one-depth LK (before) median "
            f"{before['median']:.2f} ms, cpu mean {before['cpu_mean']:.1f} ms, "
            f"{before['obstacle']} OBSTACLE cubes"
        )
    for third, after in _beside_default(rows, EVERY_THIRD):
        report.note(
            f"{after['image']} search rate: default ({EVERY} frame) median {after['median']:.2f} "
            f"ms, cpu {after['cpu']:.1f} ms, cpu mean {after['cpu_mean']:.1f} ms, target error "
            f"{after['error_cm']:.2f} cm; every 3rd median {third['median']:.2f} ms, cpu "
            f"{third['cpu']:.1f} ms, cpu mean {third['cpu_mean']:.1f} ms, target error "
            f"{third['error_cm']:.2f} cm"
        )
    for before, after in _beside_default(rows, EVERY_FRAME):
        report.note(
            f"{after['image']} rates: default (map every {PerceptionParams().map_every_n_frames}"
            f"nd frame, a full-frame search on every "
            f"{PerceptionParams().target_full_frame_every_n_searches}nd search frame) cpu median "
            f"{after['cpu']:.1f} ms, mean {after['cpu_mean']:.1f} ms, p95 {after['cpu_p95']:.1f} "
            f"ms, a mapped frame {after['cpu_mapped']:.1f} ms, {after['obstacle']} OBSTACLE "
            f"cubes, target error {after['error_cm']:.2f} cm; every frame, full frame at each "
            f"search (before) cpu median {before['cpu']:.1f} ms, mean {before['cpu_mean']:.1f} "
            f"ms, p95 {before['cpu_p95']:.1f} ms, {before['obstacle']} OBSTACLE cubes, target "
            f"error {before['error_cm']:.2f} cm; cpu mean before/after "
            f"{before['cpu_mean'] / after['cpu_mean']:.2f}x"
        )
    for before, after in _beside_default(rows, HALFWAY_VIEW):
        report.note(
            f"{after['image']} intermediate views: default (1/4, 1/2, 3/4) median "
            f"{after['median']:.2f} ms, match {after['match']:.2f} ms, cpu mean "
            f"{after['cpu_mean']:.1f} ms; halfway only median {before['median']:.2f} ms, match "
            f"{before['match']:.2f} ms, cpu mean {before['cpu_mean']:.1f} ms"
        )
    for before, after in _beside_default(rows, POINTS_ONLY):
        report.note(
            f"{after['image']} mesh: default (fill_max_edge_m "
            f"{PerceptionParams().fill_max_edge_m} m) cpu median {after['cpu']:.1f} ms, mean "
            f"{after['cpu_mean']:.1f} ms, cpu 2nd {after['cpu_completed']:.1f} ms, "
            f"{after['obstacle']} OBSTACLE cubes; points only cpu median {before['cpu']:.1f} ms, "
            f"mean {before['cpu_mean']:.1f} ms, cpu 2nd {before['cpu_completed']:.1f} ms, "
            f"{before['obstacle']} OBSTACLE cubes; cpu mean default/points only "
            f"{after['cpu_mean'] / before['cpu_mean']:.2f}x"
        )
    one, default = bench_opencv_threads(args.frames)
    report.note(
        f"\nOpenCV threads, default pipeline at 752x480 (ms): one thread (the worker's default) "
        f"median {one['median']:.2f}, mean {one['mean']:.2f}, cpu mean {one['cpu_mean']:.2f}; "
        f"{default['threads']} threads (OpenCV's default) median {default['median']:.2f}, mean "
        f"{default['mean']:.2f}, cpu mean {default['cpu_mean']:.2f}; cpu {default['threads']} "
        f"threads / one: {default['cpu_mean'] / one['cpu_mean']:.2f}x; same map: "
        f"{one['same_map']}"
    )
    fast = bench_fast_paths(args.frames)
    table = report.table(
        [("code", 22), "median", "mean", "first pair", "search"],
        title="Fast paths against the straightforward code they replace, default map update "
        "(no target) at 752x480, OpenCV on one thread (CPU ms)",
    )
    for r in fast["rows"]:
        table.add(
            r["label"], f"{r['median']:.2f}", f"{r['mean']:.2f}", f"{r['first_pair']:.1f}",
            f"{r['search']:.2f}",
        )  # fmt: skip
    report.note(
        f"(first pair: the frame completing the first keyframe pair, its bootstrap pair's "
        f"corners searched along their epipolar segments; search: every corner's search "
        f"alone, {fast['corners']} corners, one direction; same map to the bit: {fast['same']})"
    )
    table = report.table(
        [("epipolar search", 18), "corners searched", "first pair 1st", "first pair 2nd",
         "first update 1st", "first update 2nd", "mapped frame", "ratio"],
        title="The first keyframe pair's frames against the map updates' frames, default map "
        "update (no target) at 752x480, OpenCV on one thread (CPU ms)",
    )  # fmt: skip
    for r in bench_first_pair(args.frames):
        table.add(
            r["label"], r["searched"], f"{r['first'][0]:.1f}", f"{r['first'][1]:.1f}",
            f"{r['first_map'][0]:.1f}", f"{r['first_map'][1]:.1f}", f"{r['mapped']:.1f}",
            f"{max(r['first']) / r['mapped']:.1f}x",
        )  # fmt: skip
    report.note(
        "(first pair 1st/2nd: the bootstrap update's frames, its start and its completion; "
        "first update: the next update's, the first to insert points; mapped frame: the median "
        "frame of the updates after it, either half; ratio: the dearer first-pair frame / "
        "mapped frame)"
    )
    table = report.table(
        [("points", 8), ("median", 8), ("p95", 8), ("no free", 8), ("p95", 8), ("cubes", 8)],
        title="Map insertion into a map of ~15k cubes (ms)",
    )
    for n, median, p95, median_off, p95_off, cubes in bench_insertion():
        table.add(n, f"{median:.3f}", f"{p95:.3f}", f"{median_off:.3f}", f"{p95_off:.3f}", cubes)
    report.note(
        "(points uniform in a 4 m cube, so every ray crosses stored cubes: the free-space "
        "evidence's worst case; no free: free_space_excess 0, the paper's map)"
    )
    first_ms, median_us, p95_us = bench_centers()
    report.note(
        f"\ncenters(OBSTACLE) on ~30k cubes: first call {first_ms:.2f} ms, "
        f"cached median {median_us:.2f} us, p95 {p95_us:.2f} us"
    )
    table = report.table(
        [("images", 19), ("median", 8), ("p95", 8), ("detected", 9)],
        title="Target detection at 752x480 (ms)",
    )
    for label, median, p95, hits, n in bench_target():
        table.add(label, f"{median:.2f}", f"{p95:.2f}", f"{hits}/{n}")
    report.finish()


if __name__ == "__main__":
    main()
