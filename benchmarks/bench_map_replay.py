"""Map replay benchmark: the camera's map rebuilt from a run's recorded images, per variant.

A run with ``logging.camera_images`` keeps every camera image (``camera/``) and the logs keep
the poses the perception was given (the odometry's estimate and its ``pose_sigma``). This
benchmark feeds those images and poses to :class:`~hapticnav.perception.PerceptionPipeline`
again, once per variant of the perception's parameters (``--variant NAME:FIELD=VALUE;...``,
fields below ``perception.``; ``run`` is the run's own parameters, as its ``scenario.yaml``
saved them, ``code`` this checkout's defaults), and scores each map against the truth
(``map_precision``, ``map_recall``: docs/design.md, "Metrics"), with the per-frame CPU time and
the map's phantoms: OBSTACLE cubes in free space, more than a cube from any obstacle surface
(those the precision counts as wrong), at the scoring time and at their most over the replay
(counted every ``PHANTOM_STEP_S``). The map is scored at the end of the inspection period, or at
the times ``--at`` gives (s, repeatable; ``end``: the last image), e.g. on the approach after it.
Every variant sees the same images along the same path, so the table compares the perception
alone (no closed-loop effect of the map on the flight); the target is not searched (it changes
no obstacle cube). One replay costs the perception's CPU alone (tens of seconds for a 30 s
inspection), a closed-loop run several minutes.

    hapticnav simulate ROOM.yaml --duration 29.5 --set logging.camera_images=true --out RUN
    python benchmarks/bench_map_replay.py RUN [RUN ...] \\
        --variant "no-grid:corners.grid_cells=[];corners.quality=0.01" --at 29.5 --at end

``--poses`` replays the same images on poses with part of the estimate's error taken out
(``truth``: the true pose, as a run with ``odometry.feedback: truth`` gives the perception, no
pose sigma; ``true-position``: the estimate's attitude on the true position; ``true-attitude``:
the estimate's position with the true attitude; those two keep the logged pose sigma): which
part of the odometry's error makes a map's phantoms. Each is a row per variant.

``--write-docs`` puts the table in this benchmark's section of docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import _report
import cv2
import numpy as np

from hapticnav.analysis.map import evaluate_map
from hapticnav.analysis.perception import camera_poses, inspection_end_s
from hapticnav.common.run_schema import TRUTH_LOG
from hapticnav.common.yaml12 import yaml_load
from hapticnav.config.scenario import load_scenario
from hapticnav.export.images import read_image_times
from hapticnav.export.run_folder import _camera_pose
from hapticnav.perception import PerceptionParams, PerceptionPipeline
from hapticnav.perception.groundtruth import near_surface
from hapticnav.perception.occupancy import CubeState
from hapticnav.world.geometry import true_surface_keys

ESTIMATE_LOG = "odometry.vehicle_state_estimate"
#: The poses ``--poses`` names: what of the logged estimate the replay gives the perception.
POSES = ("estimate", "truth", "true-position", "true-attitude")
SIGMA_LOG = "odometry.pose_sigma"
#: Interval of the replay's phantom counts (the most over the run), s of recorded time.
PHANTOM_STEP_S = 0.5


def phantom_cubes(occupancy_map, surface_keys) -> int:
    """OBSTACLE cubes of ``occupancy_map`` more than a cube (Chebyshev) from every true surface
    cube ``surface_keys`` (K, 3): the cubes :func:`map_precision_recall` counts as wrong."""
    keys, states = occupancy_map.keys_and_states()
    obstacle = keys[states == CubeState.OBSTACLE]
    return int(np.count_nonzero(~near_surface(obstacle, surface_keys)))


def _at(times, values, t):
    """The last sample at or before ``t`` (the value a zero-order hold gives)."""
    i = max(0, int(np.searchsorted(times, t + 1e-9)) - 1)
    return values[i]


def replay_poses(estimate: np.ndarray, truth: np.ndarray, sigma, poses: str):
    """The state (13,) and pose sigma the replay gives the perception for ``poses`` (one of
    :data:`POSES`), from the logged ``estimate`` and ``truth`` states at one time (quaternion
    w, x, y, z then position, as the plant's state) and the logged ``sigma``."""
    if poses == "estimate":
        return estimate, sigma
    if poses == "truth":
        return truth, (0.0, 0.0)
    state = np.array(estimate, dtype=float)
    if poses == "true-position":
        state[4:7] = truth[4:7]
    elif poses == "true-attitude":
        state[0:4] = truth[0:4]
    else:
        raise ValueError(f"poses must be one of {', '.join(POSES)}; got {poses!r}")
    return state, sigma


def replay(
    run_dir: Path,
    overrides: list[str],
    code_defaults: bool = False,
    at=("inspection",),
    poses: str = "estimate",
) -> list[dict]:
    """The map of ``run_dir``'s images with the run's scenario and ``overrides`` (on this
    checkout's perception defaults with ``code_defaults``), scored at each time of ``at`` (s,
    ``inspection``: the end of the inspection period, ``end``: the last image), in order, on
    the poses ``poses`` names (:func:`replay_poses`)."""
    if poses not in POSES:
        raise ValueError(f"poses must be one of {', '.join(POSES)}; got {poses!r}")
    scenario = load_scenario(run_dir / "scenario.yaml")
    if code_defaults:
        scenario.perception = PerceptionParams()
    for text in overrides:  # perception.a.b=value
        path, _, value = text.partition("=")
        *parents, leaf = path.split(".")[1:]
        target = scenario.perception
        for name in parents:
            target = getattr(target, name)
        if not hasattr(target, leaf):
            raise SystemExit(f"--variant: no field {path!r}")
        setattr(target, leaf, yaml_load(value))
    scenario.perception.validate("perception")
    X_BC = _camera_pose(yaml_load((run_dir / "scenario.yaml").read_text()), run_dir, [])
    intrinsics = scenario.camera.intrinsics()
    named = {"inspection": inspection_end_s(scenario)}
    pipeline = PerceptionPipeline(intrinsics, scenario.perception, room_size_m=scenario.room.size_m)
    with np.load(run_dir / "logs.npz") as logs:
        t_est, est = logs[ESTIMATE_LOG + ".time"], logs[ESTIMATE_LOG]
        t_sig, sig = logs[SIGMA_LOG + ".time"], logs[SIGMA_LOG]
        t_true, truth = logs[TRUTH_LOG + ".time"], logs[TRUTH_LOG]
    images = read_image_times(run_dir)
    if not images:
        raise SystemExit(f"{run_dir}: no camera/ images (run with logging.camera_images=true)")
    named["end"] = images[-1][0]
    times = sorted(named[a] if a in named else float(a) for a in at)
    images = [(t, p) for t, p in images if t <= times[-1] + 1e-9]
    surface = true_surface_keys(scenario, pipeline.map.cube_size, both_sides=True)
    cpu = []
    corners = []
    results = []
    phantoms_max = 0
    next_count = 0.0
    pending = list(times)
    for t, path in images + [(math.inf, None)]:
        while pending and pending[0] < t - 1e-9:  # score the map as it was at pending[0]
            at_s = pending.pop(0)
            true_poses = camera_poses(truth[t_true <= at_s + 1e-9], X_BC)
            scores = evaluate_map(pipeline.map, scenario, true_poses, intrinsics)
            phantoms = phantom_cubes(pipeline.map, surface)
            phantoms_max = max(phantoms_max, phantoms)
            cpu_ms = np.asarray(cpu)
            results.append(
                {
                    "at_s": at_s,
                    "precision": scores["map_precision"],
                    "recall": scores["map_recall"],
                    "obstacle": scores["n_obstacle_cubes"],
                    "phantoms": phantoms,
                    "phantoms_max": phantoms_max,
                    "seen": scores["n_seen_surface_cubes"],
                    "cpu_mean_ms": float(cpu_ms.mean()),
                    "cpu_mapped_ms": float(np.median(cpu_ms[::2])),
                    "corners": float(np.mean(corners)) if corners else 0.0,
                    "frames": len(cpu),
                }
            )
        if path is None:
            break
        if t >= next_count:
            phantoms_max = max(phantoms_max, phantom_cubes(pipeline.map, surface))
            next_count = t + PHANTOM_STEP_S
        gray = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        state, sigma = replay_poses(
            _at(t_est, est, t), _at(t_true, truth, t), _at(t_sig, sig, t), poses
        )
        X_WC = camera_poses(state[None], X_BC)[0]
        start = time.process_time()
        diag = pipeline.process(t, gray, X_WC, sigma)
        cpu.append(1e3 * (time.process_time() - start))
        if diag.n_corners:
            corners.append(diag.n_corners)
    pipeline.close()
    return results


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", help="run folders recorded with logging.camera_images")
    p.add_argument(
        "--variant",
        action="append",
        default=[],
        metavar="NAME:FIELD=VALUE,...",
        help="a perception variant on this checkout's defaults (fields below perception.); "
        "repeatable",
    )
    p.add_argument(
        "--at",
        action="append",
        default=[],
        metavar="T",
        help="score the map at this time, s (repeatable; 'end': the last image; default: the "
        "end of the inspection period)",
    )
    p.add_argument(
        "--poses",
        action="append",
        default=[],
        choices=POSES,
        help="the poses the perception is given: the logged estimate (default), the truth, or "
        "one of the two with the other's error taken out (repeatable: a row each)",
    )
    p.add_argument(
        "--no-run-variant",
        action="store_true",
        help="leave out the 'run' variant (the run's own saved parameters)",
    )
    args, report = _report.parse(p, __file__, argv)
    at = args.at or ["inspection"]
    for text in at:
        if text not in ("inspection", "end"):
            try:
                ok = math.isfinite(float(text)) and float(text) >= 0
            except ValueError:
                ok = False
            if not ok:
                p.error(f"--at: {text!r} is not a time >= 0 s, 'inspection' or 'end'")
    variants = [] if args.no_run_variant else [("run", [], False)]
    variants.append(("code", [], True))
    for text in args.variant:
        name, _, fields = text.partition(":")
        sets = [f"perception.{f.strip()}" for f in fields.split(";") if f.strip()]
        variants.append((name, sets, True))
    lines = [
        "| run | variant | poses | at s | precision | recall | OBSTACLE | phantoms (max) "
        "| seen | corners | cpu mean ms | cpu mapped ms |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for run in args.runs:
        run_dir = Path(run)
        for name, sets, code_defaults in variants:
            for poses in args.poses or ["estimate"]:
                for r in replay(run_dir, sets, code_defaults, at, poses):
                    line = (
                        f"| {run_dir.name} | {name} | {poses} | {r['at_s']:.1f} | "
                        f"{r['precision']:.3f} | {r['recall']:.3f} | {r['obstacle']} | "
                        f"{r['phantoms']} ({r['phantoms_max']}) | {r['seen']} | "
                        f"{r['corners']:.0f} | {r['cpu_mean_ms']:.1f} | "
                        f"{r['cpu_mapped_ms']:.1f} |"
                    )
                    print(line, flush=True)
                    lines.append(line)
    report.note("\n".join(lines) + "\n")
    report.finish()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
