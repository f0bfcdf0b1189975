"""Benchmark of the perception algorithms (hapticnav.perception) on synthetic frames.

Prints medians and 95th percentiles (ms) of:
  * the per-frame pipeline cost at 752 x 480 and 376 x 240 (with and without the target
    detector; a textured wall with a target logo, camera sweeping at ~0.4 m/s, 30 Hz),
  * map insertion cost against the number of points (100, 1k, 10k) into a populated map,
  * centers() on an unchanged map (the 100 Hz force-field query),
  * target detection cost per frame.

Columns: wall-clock median and p95 per frame, ``cpu`` the median process CPU time per frame
(all threads: OpenCV uses both cores, so on an idle machine the wall time lies between cpu/2
and cpu; unlike the wall time it hardly moves when other processes load the machine), then
the medians of the stages (corners, matching + triangulation + insertion, target).

Run: python benchmarks/bench_perception.py [--frames N]. Timings on a shared 2-core machine
vary by +-30 %; compare the columns of one run, not runs with each other.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from hapticnav.perception import (
    CameraIntrinsics,
    CubeState,
    OccupancyMap,
    PerceptionParams,
    PerceptionPipeline,
    TargetDetector,
    look_at,
)
from hapticnav.perception.synthetic import TexturedPlane, random_logo, render_planes, wall_plane

TARGET_MS = 10.0  # issue 4: perception under 10 ms per frame at 752 x 480 (median)


def _stats(samples_ms) -> tuple[float, float]:
    a = np.asarray(samples_ms, dtype=float)
    return float(np.median(a)), float(np.percentile(a, 95))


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


def bench_pipeline(frames_n: int) -> list[tuple]:
    logo = random_logo(240, 320, seed=11)
    planes = _scene(logo)
    rows = []
    for scale in (1.0, 0.5):
        intrinsics = CameraIntrinsics.from_fov().scaled(scale)
        frames = _frames(intrinsics, planes, frames_n)
        for label, target, params in (
            ("map only", None, PerceptionParams()),
            ("map + target every frame", logo, PerceptionParams(target_every_n_frames=1)),
            (
                "map + target every frame, thread",
                logo,
                PerceptionParams(target_every_n_frames=1, parallel_target=True),
            ),
            ("map + target every 3rd (default)", logo, PerceptionParams()),
        ):
            pipeline = PerceptionPipeline(intrinsics, params, target_image=target)
            diagnostics, cpu_ms = [], []
            for t, g, X in frames:
                start_cpu = time.process_time()
                diagnostics.append(pipeline.process(t, g, X))
                cpu_ms.append(1e3 * (time.process_time() - start_cpu))
            pipeline.close()
            steady = [d for d in diagnostics[15:]]  # after the buffer reaches the baseline
            cpu = _stats(cpu_ms[15:])
            total = _stats([d.ms_total for d in steady])
            corners = _stats([d.ms_corners for d in steady])
            matching = _stats([d.ms_matching for d in steady])
            target_ms = _stats([d.ms_target for d in steady]) if target is not None else (0, 0)
            inliers = np.median([d.n_inliers for d in steady])
            error = (
                np.linalg.norm(pipeline.target_estimate - [2.499, 0.3, 1.3])
                if pipeline.target_estimate is not None
                else float("nan")
            )
            rows.append(
                (
                    f"{intrinsics.width}x{intrinsics.height}",
                    label,
                    *total,
                    cpu[0],
                    corners[0],
                    matching[0],
                    target_ms[0],
                    inliers,
                    pipeline.map.counts()[CubeState.OBSTACLE],
                    error * 100,
                )
            )
    return rows


def bench_insertion() -> list[tuple]:
    rng = np.random.default_rng(0)
    rows = []
    for n in (100, 1_000, 10_000):
        samples = []
        for repeat in range(30):
            m = OccupancyMap()
            m.insert_points(rng.uniform(0, 4, (20_000, 3)), np.zeros(3), 0.0)  # ~15k cubes
            points = rng.uniform(0, 4, (n, 3))
            start = time.perf_counter()
            m.insert_points(points, np.array([0.1 * (repeat + 1), 0.0, 0.0]), 1.0)
            samples.append(1e3 * (time.perf_counter() - start))
        rows.append((n, *_stats(samples), len(m)))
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
    for label, images in (("with target", frames), ("without target", empty)):
        samples, hits = [], 0
        for _, gray, _ in images:
            start = time.perf_counter()
            hits += detector.detect(gray) is not None
            samples.append(1e3 * (time.perf_counter() - start))
        rows.append((label, *_stats(samples), hits, len(images)))
    return rows


def main() -> None:
    """Run every benchmark and print the tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=90, help="frames per pipeline run")
    args = parser.parse_args()

    print(f"Per-frame pipeline cost (ms; target: median < {TARGET_MS} ms at 752x480)")
    header = (
        f"{'image':>8} {'variant':<33} {'median':>7} {'p95':>7} {'cpu':>6} {'corners':>8} "
        f"{'match':>7} {'target':>7} {'inliers':>8} {'OBSTACLE':>9} {'tgt err cm':>10}"
    )
    print(header)
    for row in bench_pipeline(args.frames):
        print(
            f"{row[0]:>8} {row[1]:<33} {row[2]:7.2f} {row[3]:7.2f} {row[4]:6.1f} {row[5]:8.2f} "
            f"{row[6]:7.2f} {row[7]:7.2f} {row[8]:8.0f} {row[9]:9d} {row[10]:10.2f}"
        )
    print("\nMap insertion into a map of ~15k cubes (ms)")
    print(f"{'points':>8} {'median':>8} {'p95':>8} {'cubes':>8}")
    for n, median, p95, cubes in bench_insertion():
        print(f"{n:>8} {median:8.3f} {p95:8.3f} {cubes:>8}")
    first_ms, median_us, p95_us = bench_centers()
    print(
        f"\ncenters(OBSTACLE) on ~30k cubes: first call {first_ms:.2f} ms, "
        f"cached median {median_us:.2f} us, p95 {p95_us:.2f} us"
    )
    print("\nTarget detection at 752x480 (ms)")
    print(f"{'images':<16} {'median':>8} {'p95':>8} {'detected':>9}")
    for label, median, p95, hits, n in bench_target():
        print(f"{label:<16} {median:8.2f} {p95:8.2f} {hits:>5}/{n}")


if __name__ == "__main__":
    main()
