"""The paper's Fig. 2 benchmark: the closed 11.3 m spiral with the monocular VO + IMU EKF.

For each seed (the IMU's noise and bias walk, the scenario's ``random_seed``) it runs
``scenarios/spiral.yaml`` (visual_odometry pose source, the controller flying on the
estimate, default IMU noise) and prints its outcome (a run a health monitor stopped is a row
with the time and, in the notes, the cause; its errors are those up to the stop), the final
residual position error against the paper's 2.8 cm (met only by a completed path), the ATE,
the VO's (re)initialisations and losses, its visual-inertial scale corrections (how many, and
the product of their factors: ``odometry.visual_odometry.scale_correction``; ``--set
odometry.visual_odometry.scale_correction=false`` runs without), and the wall time. Each run folder
(logs, ``metrics.json``, ``trajectory_*.tum``, the Fig. 2-style ``odometry.png``) is kept under
``--out``. Also runs the same path with the mocap pose source for comparison (``--mocap``).

Run: python benchmarks/bench_odometry_spiral.py [--seeds 0 1 2] [--out /tmp/bench_spiral]
[--set field=value ...] [--write-docs]. One run is ~53 simulated s with 752 x 480 images at
30 Hz: several minutes of wall time on 2 shared cores. ``--write-docs`` puts the table in this
benchmark's section of docs/benchmarks.md.
"""

import argparse
import json
import time
from pathlib import Path

import _report

from hapticnav.config.resources import SCENARIOS_DIR
from hapticnav.config.scenario import load_scenario
from hapticnav.simulation.run import RunFailed, run

PAPER_FINAL_ERROR_M = 0.028


def _meets(row: dict) -> bool:
    """The paper's figure: a completed path whose final error is within 2.8 cm."""
    final = row["final_error_m"]
    return row["status"] == "completed" and final is not None and final <= PAPER_FINAL_ERROR_M


def _cm(value) -> str:
    return "-" if value is None else f"{100 * value:.2f}"


def _corrections(row: dict) -> str:
    """The VO's scale corrections: how many, and the product of their factors."""
    return f"{row['vo_scale_corrections']} (x{row['vo_scale_correction']:.3f})"


def _outcome(row: dict) -> str:
    if row["status"] == "completed":
        return "completed"
    return f"{row['status']} at {row['stopped_at_s']:.1f} s"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--out", default="/tmp/bench_odometry_spiral")
    parser.add_argument("--mocap", action="store_true", help="also run with the mocap source")
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    args, report = _report.parse(parser, __file__, argv)
    scenario_file = SCENARIOS_DIR / "spiral.yaml"
    rows = []
    sources = ["visual_odometry"] + (["mocap"] if args.mocap else [])
    for source in sources:
        for seed in args.seeds:
            overrides = [f"random_seed={seed}", f"odometry.pose_source={source}", *args.overrides]
            scenario = load_scenario(scenario_file, overrides=overrides)
            out = Path(args.out) / f"{source}_seed{seed}"
            start = time.perf_counter()
            try:
                m = run(scenario, out_dir=out, progress=False, overwrite=True).metrics
            except RunFailed:
                # A run a health monitor stopped is a row too (its figures up to the stop).
                m = json.loads((out / "metrics.json").read_text())
                report.note(
                    f"{source} seed {seed}: {m['status']} at {m['stopped_at_s']:.2f} s: "
                    f"{m['error']}"
                )
            row = {
                "source": source,
                "seed": seed,
                "status": m.get("status", "?"),
                "stopped_at_s": m.get("stopped_at_s"),
                "final_error_m": m.get("odometry_final_error_m"),
                "ate_m": m.get("odometry_ate_m"),
                "max_error_m": m.get("odometry_max_error_m"),
                "vo_initialisations": m.get("vo_initialisations", 0),
                "vo_reinitialisations": m.get("vo_reinitialisations", 0),
                "vo_tracking_lost": m.get("vo_tracking_lost", 0),
                "vo_scale_corrections": m.get("vo_scale_corrections", 0),
                "vo_scale_correction": m.get("vo_scale_correction", 1.0),
                "wall_s": time.perf_counter() - start,
                "out": str(out),
            }
            rows.append(row)
            verdict = "meets" if _meets(row) else "MISSES"
            print(
                f"{source:16s} seed {seed}: {_outcome(row)}, final error "
                f"{_cm(row['final_error_m'])} cm "
                f"(paper 2.8 cm; {verdict}"
                f"), ATE {_cm(row['ate_m'])} cm, max {_cm(row['max_error_m'])} cm, "
                f"VO inits {row['vo_initialisations']} (re-inits {row['vo_reinitialisations']}, "
                f"lost {row['vo_tracking_lost']}), scale corrections "
                f"{_corrections(row)}, wall {row['wall_s']:.0f} s",
                flush=True,
            )
    table = report.table(
        [("source", 16), ("seed", 4), ("outcome", 22), ("final [cm]", 10), ("ATE [cm]", 8),
         ("re-inits", 8), ("scale corr.", 11), "paper 2.8 cm", "wall s"],
        title=f"scenarios/spiral.yaml, {'; '.join(args.overrides) or 'as shipped'}",
    )  # fmt: skip
    for r in rows:
        ok = "yes" if _meets(r) else "no"
        table.add(
            r["source"], r["seed"], _outcome(r), _cm(r['final_error_m']),
            _cm(r['ate_m']), r["vo_reinitialisations"], _corrections(r), ok,
            f"{r['wall_s']:.0f}",
        )  # fmt: skip
    Path(args.out).mkdir(parents=True, exist_ok=True)
    (Path(args.out) / "summary.json").write_text(json.dumps(rows, indent=2) + "\n")
    report.finish()


if __name__ == "__main__":
    main()
