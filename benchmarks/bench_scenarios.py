"""Every shipped scenario, run in full: the headline numbers of each.

One command regenerates the table from a fresh clone::

    python benchmarks/bench_scenarios.py [--jobs 3] [--write-docs]

Each ``scenarios/*.yaml`` runs as shipped (its own duration, camera and seed; no plots, no
recording) with every health monitor on. A run that a monitor stops is a row with its status
and named cause, not an error of this script. The table is printed; ``--write-docs`` puts it in
this benchmark's section of docs/benchmarks.md (its markers checked before the runs start).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import _report

from hapticnav.config.resources import SCENARIOS_DIR
from hapticnav.config.scenario import load_scenario
from hapticnav.simulation.run import RunFailed, run

COLUMNS = [
    ("status", "outcome", "{}"),
    ("duration_s", "simulated s", "{:.1f}"),
    ("collisions", "collisions", "{:d}"),
    ("min_clearance_m", "min clearance m", "{:.3f}"),
    ("final_target_distance_m", "final distance to target m", "{:.3f}"),
    ("target_reached", "target reached", "{}"),
    ("map_precision", "map precision", "{:.3f}"),
    ("map_recall", "map recall", "{:.3f}"),
    ("target_error_m", "target error m", "{:.3f}"),
    ("odometry_final_error_m", "odometry final error m", "{:.4f}"),
    ("tank_min_J", "tank min J", "{:.3f}"),
    ("real_time_factor", "RTF", "{:.2f}"),
]


def run_scenario(name: str) -> dict:
    scenario = load_scenario(
        SCENARIOS_DIR / f"{name}.yaml", overrides=["logging.plots=false", "viewer.record=false"]
    )
    with tempfile.TemporaryDirectory() as out:
        try:
            metrics = run(scenario, out_dir=out, progress=False).metrics
        except RunFailed:
            metrics = json.loads((Path(out) / "metrics.json").read_text())
    metrics["scenario"] = name
    return metrics


def _cell(metrics: dict, key: str, fmt: str) -> str:
    value = metrics.get(key)
    if value is None:
        return "-"
    if key == "status" and value != "completed":
        return f"{value} at {metrics['stopped_at_s']:.2f} s: {metrics.get('error', '')}"
    if isinstance(value, bool):  # a completed run may have missed its target
        return "yes" if value else "**no**"
    return fmt.format(value)


def table(rows: list[dict]) -> str:
    head = "| scenario | " + " | ".join(label for _, label, _ in COLUMNS) + " |"
    lines = [head, "|" + "---|" * (len(COLUMNS) + 1)]
    for m in rows:
        cells = [_cell(m, key, fmt) for key, _, fmt in COLUMNS]
        lines.append(f"| `{m['scenario']}.yaml` | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=min(3, os.cpu_count() or 1))
    args, report = _report.parse(parser, __file__, argv)
    names = sorted(p.stem for p in SCENARIOS_DIR.glob("*.yaml"))
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        rows = list(pool.map(run_scenario, names))
    text = table(rows)
    load = os.getloadavg()
    text += f"\n\n(load average at the end: {load[0]:.1f}; the RTF is of that machine state)"
    report.note(text)
    report.finish()


if __name__ == "__main__":
    main()
