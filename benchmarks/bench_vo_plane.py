"""The VO's plane tracking beside its map tracking, per frame, on a synthetic approach.

A picture of flat shapes (``random_logo``) on a wall 1.6 m ahead, rendered exactly by
homographies (``hapticnav.perception.synthetic``) at the paper's 752 x 480 (and 376 x 240);
the VO initialises on a 0.3 m climb, then the camera flies 1.1 m towards the wall (to 0.5 m
from it) and 0.15 m sideways, twice: once tracking its map (the default), once with the map's
tracking disabled so that plane tracking poses every frame (as in front of the paper's target,
where the map's few points there give no pose). Both flights run in one process, frame by
frame interleaved, so a load change on the machine hits them alike.

Prints, per image size and mode: the frames posed, the median and p95 CPU time per frame
(``time.process_time``: unlike the wall time it hardly moves when other processes load the
machine), the position error against the true pose (median and max) and the median reported
position std, and the ratio of the plane frames' median CPU to the map frames'.

Run: python benchmarks/bench_vo_plane.py [--write-docs]. Timings on a shared 2-core machine
vary by +-30 %; compare the columns of one run.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import _report
import numpy as np

from hapticnav.common.rotation import rotation_exp
from hapticnav.odometry.params import VisualOdometryParams
from hapticnav.odometry.vo import MonocularVO
from hapticnav.perception.camera_model import CameraIntrinsics, look_at
from hapticnav.perception.synthetic import picture_plane, render_planes

WALL_X_M = 1.6
P0 = np.array([0.0, 0.0, 0.4])


def _scene():
    return [picture_plane(WALL_X_M)]


def _pose(p):
    return look_at(p, np.asarray(p) + [1.0, 0.0, 0.0])


def _prior(X, rng):
    out = X.copy()
    out[:3, 3] = X[:3, 3] + rng.normal(0, 0.002, 3)
    out[:3, :3] = X[:3, :3] @ rotation_exp(rng.normal(0, math.radians(0.2), 3))
    return out


def bench(width: int, height: int, n_approach: int = 40) -> dict:
    intrinsics = CameraIntrinsics.from_fov(width, height)
    scene = _scene()
    climb = [_pose(P0)] * 6 + [_pose(P0 + [0, 0, 0.3 * k / 30]) for k in range(31)]
    top = climb[-1][:3, 3]
    approach = [
        _pose(top + [1.1 * j / n_approach, 0.15 * j / n_approach, -0.05 * j / n_approach])
        for j in range(1, n_approach + 1)
    ]
    params = VisualOdometryParams(max_corners=300, corner_min_distance_px=8)
    modes = {"map": MonocularVO(intrinsics, params), "plane": MonocularVO(intrinsics, params)}
    rngs = {mode: np.random.default_rng(3) for mode in modes}
    stats = {mode: {"cpu": [], "err": [], "sigma": [], "status": []} for mode in modes}
    for k, X in enumerate(climb + approach):
        gray, _ = render_planes(scene, intrinsics, X, background=90)
        if k == len(climb):
            # The approach: the plane mode's map gives no pose (only plane tracking can).
            modes["plane"]._locate = lambda *a, **kw: (None, 0)
        for mode, vo in modes.items():
            prior = _prior(X, rngs[mode])
            start = time.process_time()
            r = vo.process(k / 30.0, gray, prior)
            cpu = time.process_time() - start
            if k < len(climb):
                continue
            s = stats[mode]
            s["status"].append(r.status)
            if r.X_WC is not None:
                s["cpu"].append(1e3 * cpu)
                s["err"].append(np.linalg.norm(r.X_WC[:3, 3] - X[:3, 3]))
                s["sigma"].append(r.measurement_sigmas(vo.params)[0])
    return stats


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    args, report = _report.parse(parser, __file__, argv)
    del args
    table = report.table(
        [("image", 9), ("mode", 6), ("posed", 8), ("statuses", 16), ("cpu ms med / p95", 17),
         ("error cm med / max", 19), ("std cm med", 10), ("cpu ratio", 9)],
        title="The 1.1 m approach to 0.5 m from a picture: map tracking vs plane tracking",
    )  # fmt: skip
    for width, height in ((752, 480), (376, 240)):
        stats = bench(width, height)
        med = {m: float(np.median(s["cpu"])) if s["cpu"] else math.nan for m, s in stats.items()}
        for mode, s in stats.items():
            n = len(s["status"])
            kinds = ", ".join(f"{k} {s['status'].count(k)}" for k in sorted(set(s["status"])))
            cpu = np.asarray(s["cpu"])
            err = 100 * np.asarray(s["err"])
            table.add(
                f"{width}x{height}",
                mode,
                f"{len(cpu)}/{n}",
                kinds,
                f"{np.median(cpu):.1f} / {np.percentile(cpu, 95):.1f}" if len(cpu) else "-",
                f"{np.median(err):.2f} / {err.max():.2f}" if len(err) else "-",
                f"{100 * np.median(s['sigma']):.2f}" if s["sigma"] else "-",
                f"{med[mode] / med['map']:.2f}",
            )
    report.finish()
    return 0


if __name__ == "__main__":
    sys.exit(main())
