"""The visual odometry with and without its local bundle adjustment, on the same images.

Each seed's vision-only experiment (``scenarios/vision_only.yaml``) is flown once with
``logging.camera_images`` (or an earlier such run is read from ``--runs DIR/seed_N``); then
its recorded images are replayed through two VOs, frame by frame interleaved in one process,
each given the run's logged EKF estimate as its prior: one with the local bundle adjustment
(``hapticnav.odometry.vo.BUNDLE_ADJUSTMENT``, the default), one with the alternating
refinement in its place. Nothing else differs (no scale correction in either: the replay has
no EKF of its own), so the difference between the columns is the bundle adjustment's.

Prints, per seed and VO: the frames posed, the camera position's RMS error against the truth
over the flight and over its last approach (40 s to the end), its largest error, the losses and
the CPU time of the replay (``time.process_time``).

Run: python benchmarks/bench_vo_replay.py [--seeds 0 1 2 3 4] [--runs DIR] [--write-docs]
(about 3 minutes of flight per seed, then a minute or two of replay; ``--runs`` keeps the
recorded runs, and reuses those already there).
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import _report
import cv2
import numpy as np

import hapticnav.odometry.vo as vo_module
from hapticnav.analysis.perception import camera_poses
from hapticnav.common.run_schema import ESTIMATE_LOG, TRUTH_LOG
from hapticnav.common.yaml12 import yaml_load
from hapticnav.config.scenario import load_scenario
from hapticnav.export.images import read_image_times
from hapticnav.export.run_folder import _camera_pose

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "vision_only.yaml"
#: The longest a seed's recording may take, s (a 50 s flight takes 2-6 minutes).
RECORD_TIMEOUT_S = 1800.0
#: The last approach starts here, s (the hands-off period of the paper's experiment).
APPROACH_S = 40.0


def record(run_dir: Path, seed: int) -> None:
    """Flies the vision-only experiment of ``seed`` into ``run_dir`` with its camera images,
    unless a finished run with images is there already."""
    if (run_dir / "metrics.json").is_file() and read_image_times(run_dir):
        print(f"seed {seed}: reusing {run_dir}", flush=True)
        return
    cmd = [
        sys.executable, "-c", "import sys; from hapticnav.cli import main; sys.exit(main())",
        "simulate", str(SCENARIO), "--out", str(run_dir),
        "--no-record", "--quiet", "--set", f"random_seed={seed}",
        "--set", "logging.camera_images=true",
    ]  # fmt: skip
    print(f"seed {seed}: recording into {run_dir}", flush=True)
    done = subprocess.run(cmd, timeout=RECORD_TIMEOUT_S, capture_output=True, text=True)
    if not read_image_times(run_dir):
        raise SystemExit(
            f"seed {seed}: the recording left no images in {run_dir} (exit {done.returncode}): "
            f"{done.stderr.strip()[-500:]}"
        )


def _at(times, values, t):
    """The last sample at or before ``t``."""
    i = max(0, int(np.searchsorted(times, t + 1e-9)) - 1)
    return values[i]


def replay(run_dir: Path) -> dict:
    """Both VOs on the run's images: per mode, the errors (s, m) and CPU s."""
    scenario = load_scenario(run_dir / "scenario.yaml")
    X_BC = _camera_pose(yaml_load((run_dir / "scenario.yaml").read_text()), run_dir, [])
    intrinsics = scenario.camera.intrinsics()
    with np.load(run_dir / "logs.npz") as logs:
        t_est, est = logs[ESTIMATE_LOG + ".time"], logs[ESTIMATE_LOG]
        t_true, truth = logs[TRUTH_LOG + ".time"], logs[TRUTH_LOG]
    modes = {True: "bundle adjustment", False: "alternating refinement"}
    vos = {m: vo_module.MonocularVO(intrinsics, scenario.odometry.visual_odometry) for m in modes}
    out = {m: {"t": [], "err": [], "cpu": 0.0} for m in modes}
    try:
        for t, path in read_image_times(run_dir):
            gray = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
            x = _at(t_est, est, t)
            X_prior = camera_poses(x[None], X_BC)[0]
            X_true = camera_poses(_at(t_true, truth, t)[None], X_BC)[0]
            for mode, vo in vos.items():
                vo_module.BUNDLE_ADJUSTMENT = mode
                start = time.process_time()
                r = vo.process(t, gray, X_prior, x[10:13])
                out[mode]["cpu"] += time.process_time() - start
                err = math.nan if r.X_WC is None else np.linalg.norm(r.X_WC[:3, 3] - X_true[:3, 3])
                out[mode]["t"].append(t)
                out[mode]["err"].append(err)
    finally:
        vo_module.BUNDLE_ADJUSTMENT = True
    for mode, vo in vos.items():
        out[mode]["lost"] = vo.n_lost
        out[mode]["name"] = modes[mode]
    return out


def _rms_cm(err, mask) -> str:
    e = err[mask & np.isfinite(err)]
    return f"{100 * math.sqrt(np.mean(e**2)):.2f}" if len(e) else "-"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument(
        "--runs", type=Path, default=None,
        help="folder of the recorded runs (seed_N each; reused when there); default: a "
        "temporary folder, removed at the end",
    )  # fmt: skip
    args, report = _report.parse(parser, __file__, argv)
    temporary = None
    if args.runs is None:
        temporary = tempfile.TemporaryDirectory(prefix="bench_vo_replay_")
        args.runs = Path(temporary.name)
    table = report.table(
        [("seed", 4), ("VO", 22), ("posed", 10), ("RMS cm", 7), ("last approach cm", 16),
         ("max cm", 7), ("lost", 4), ("cpu s", 6)],
        title="scenarios/vision_only.yaml's recorded images, the logged EKF estimate as prior",
    )  # fmt: skip
    try:
        for seed in args.seeds:
            run_dir = args.runs / f"seed_{seed}"
            record(run_dir, seed)
            for s in replay(run_dir).values():
                t, err = np.asarray(s["t"]), np.asarray(s["err"], float)
                posed = np.isfinite(err)
                table.add(
                    seed,
                    s["name"],
                    f"{int(posed.sum())}/{len(err)}",
                    _rms_cm(err, np.ones(len(err), bool)),
                    _rms_cm(err, t >= APPROACH_S),
                    f"{100 * np.nanmax(err):.1f}" if posed.any() else "-",
                    s["lost"],
                    f"{s['cpu']:.0f}",
                )
    finally:
        if temporary is not None:
            temporary.cleanup()
    report.finish()
    return 0


if __name__ == "__main__":
    sys.exit(main())
