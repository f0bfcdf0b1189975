"""Map replay benchmark: the camera's map rebuilt from a run's recorded images, per variant.

A run with ``logging.camera_images`` keeps every camera image (``camera/``) and the logs keep
the poses the perception was given (the odometry's estimate and its ``pose_sigma``). This
benchmark feeds those images and poses to :class:`~hapticnav.perception.PerceptionPipeline`
again, once per variant of the perception's parameters (``--variant NAME:FIELD=VALUE;...``,
fields below ``perception.``; ``run`` is the run's own parameters, as its ``scenario.yaml``
saved them, ``code`` this checkout's defaults), and scores each map at the end of the inspection
period against the truth (``map_precision``, ``map_recall``: docs/design.md, "Metrics"), with
the per-frame CPU time. Every variant sees the same images along the same path, so the table
compares the perception alone (no closed-loop effect of the map on the flight); the target is
not searched (it changes no obstacle cube). One replay costs the perception's CPU alone (tens of
seconds for a 30 s inspection), a closed-loop run several minutes.

    hapticnav simulate ROOM.yaml --duration 29.5 --set logging.camera_images=true --out RUN
    python benchmarks/bench_map_replay.py RUN [RUN ...] \\
        --variant "no-grid:corners.grid_cells=[];corners.quality=0.01"

``--write-docs`` puts the table in this benchmark's section of docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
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

ESTIMATE_LOG = "odometry.vehicle_state_estimate"
SIGMA_LOG = "odometry.pose_sigma"


def _at(times, values, t):
    """The last sample at or before ``t`` (the value a zero-order hold gives)."""
    i = max(0, int(np.searchsorted(times, t + 1e-9)) - 1)
    return values[i]


def replay(run_dir: Path, overrides: list[str], code_defaults: bool = False) -> dict:
    """The map of ``run_dir``'s images with the run's scenario and ``overrides`` (on this
    checkout's perception defaults with ``code_defaults``), scored."""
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
    end = inspection_end_s(scenario)
    pipeline = PerceptionPipeline(intrinsics, scenario.perception, room_size_m=scenario.room.size_m)
    with np.load(run_dir / "logs.npz") as logs:
        t_est, est = logs[ESTIMATE_LOG + ".time"], logs[ESTIMATE_LOG]
        t_sig, sig = logs[SIGMA_LOG + ".time"], logs[SIGMA_LOG]
        t_true, truth = logs[TRUTH_LOG + ".time"], logs[TRUTH_LOG]
    images = [(t, p) for t, p in read_image_times(run_dir) if t <= end + 1e-9]
    if not images:
        raise SystemExit(f"{run_dir}: no camera/ images (run with logging.camera_images=true)")
    cpu = []
    corners = []
    for t, path in images:
        gray = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        X_WC = camera_poses(_at(t_est, est, t)[None], X_BC)[0]
        start = time.process_time()
        diag = pipeline.process(t, gray, X_WC, _at(t_sig, sig, t))
        cpu.append(1e3 * (time.process_time() - start))
        if diag.n_corners:
            corners.append(diag.n_corners)
    poses = camera_poses(truth[t_true <= end + 1e-9], X_BC)
    scores = evaluate_map(pipeline.map, scenario, poses, intrinsics)
    pipeline.close()
    cpu = np.asarray(cpu)
    return {
        "precision": scores["map_precision"],
        "recall": scores["map_recall"],
        "obstacle": scores["n_obstacle_cubes"],
        "seen": scores["n_seen_surface_cubes"],
        "cpu_mean_ms": float(cpu.mean()),
        "cpu_mapped_ms": float(np.median(cpu[::2])),
        "corners": float(np.mean(corners)) if corners else 0.0,
        "frames": len(images),
    }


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
    args, report = _report.parse(p, __file__, argv)
    variants = [("run", [], False), ("code", [], True)]
    for text in args.variant:
        name, _, fields = text.partition(":")
        sets = [f"perception.{f.strip()}" for f in fields.split(";") if f.strip()]
        variants.append((name, sets, True))
    lines = [
        "| run | variant | precision | recall | OBSTACLE | seen | corners | cpu mean ms "
        "| cpu mapped ms |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for run in args.runs:
        run_dir = Path(run)
        for name, sets, code_defaults in variants:
            r = replay(run_dir, sets, code_defaults)
            line = (
                f"| {run_dir.name} | {name} | {r['precision']:.3f} | {r['recall']:.3f} | "
                f"{r['obstacle']} | {r['seen']} | {r['corners']:.0f} | {r['cpu_mean_ms']:.1f} | "
                f"{r['cpu_mapped_ms']:.1f} |"
            )
            print(line, flush=True)
            lines.append(line)
    report.note("\n".join(lines) + "\n")
    report.finish()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
