"""The paper's experiment (default scenario) over several seeds: outcomes and cost.

Runs the default scenario (camera map, EKF, 50 s) for each seed and prints one row per seed
with the issue's targets side by side (collisions, clearance, final distance to the target,
map precision / recall at the end of the inspection, target error, tank minimum) and the real-
time factor with the perception's share of the wall time::

    python benchmarks/bench_paper_experiment.py [--seeds 0 1 2 3 4] [--duration 50] [--write-docs]
    python benchmarks/bench_paper_experiment.py --set odometry.pose_source=visual_odometry

The seed (``random_seed``) drives the IMU and mocap noise. ``--write-docs`` puts the table in
this benchmark's section of docs/benchmarks.md. ``--set FIELD=VALUE`` (repeatable) overrides any
scenario field, as ``hapticnav simulate --set`` does; each row names how the run ended and
whether it met the targets (``hapticnav.analysis.outcome.missed_targets``: a run that completed
far from the target, or with the ATE over 5 cm on the vehicle's own odometry, does not).
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import _report

from hapticnav.analysis.outcome import missed_targets
from hapticnav.config.scenario import load_scenario
from hapticnav.simulation.run import RunFailed, run

COLUMNS = [
    ("status", "{}"),
    ("stopped_at_s", "{:.1f}"),
    ("collisions", "{:d}"),
    ("min_clearance_m", "{:.3f}"),
    ("final_target_distance_m", "{:.3f}"),
    ("map_precision", "{:.3f}"),
    ("map_recall", "{:.3f}"),
    ("target_error_m", "{:.3f}"),
    ("tank_min_J", "{:.3f}"),
    ("odometry_ate_m", "{:.4f}"),
    ("vo_map_scale", "{:.3f}"),
    ("vo_takeoff_scale", "{:.3f}"),
    ("real_time_factor", "{:.2f}"),
    ("perception_ms_per_frame", "{:.1f}"),
]


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--duration", type=float, default=50.0)
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override a scenario field (repeatable)",
    )
    args, report = _report.parse(parser, __file__, argv)
    report.note(
        "targets: collisions 0, clearance >= 0.10, final 0.50 +- 0.05, precision >= 0.9, "
        "recall >= 0.5, target error <= 0.10, tank >= 0.01, RTF >= 1"
    )
    table = report.table(
        [("seed", 4), ("meets targets", 24)] + [(name, 24) for name, _ in COLUMNS],
        title=f"default scenario, {'; '.join(args.overrides) or 'as shipped'}, "
        f"{args.duration:g} s per seed",
    )
    for seed in args.seeds:
        scenario = load_scenario(
            overrides=[
                f"random_seed={seed}",
                f"duration_s={args.duration}",
                "logging.plots=false",
                "viewer.record=false",
                *args.overrides,
            ]
        )
        with tempfile.TemporaryDirectory() as out:
            try:
                m = run(scenario, out_dir=out, progress=False).metrics
            except RunFailed:
                # A run that stopped early is a row too (its figures up to the stop).
                m = json.loads((Path(out) / "metrics.json").read_text())
                report.note(
                    f"seed {seed}: {m['status']} at {m['stopped_at_s']:.2f} s: {m['error']}"
                )
        cells = []
        for name, fmt in COLUMNS:
            value = m.get(name)
            cells.append("-" if value is None else fmt.format(value))
        # A completed run may have failed its task (e.g. stopped metres from the target).
        missed = missed_targets(
            m,
            safety_distance_m=scenario.vision_force.safety_distance_m,
            judge_ate=scenario.odometry.pose_source == "visual_odometry",
        )
        table.add(seed, "yes" if not missed else "no: " + ", ".join(missed), *cells)
    report.finish()


if __name__ == "__main__":
    main()
