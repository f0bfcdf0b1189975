"""The fault matrix: each injected fault at a hard moment of the paper's experiment, on both maps.

Each run is the default scenario with one fault over ``[T0, T0 + W)`` (default 10.0-11.5 s:
the vehicle flies +x towards the box, inside the field's repulsion) and simulated until
``T0 + W + 2.5`` s, on the oracle map (``map_source: ground_truth``) and on the camera's map.
For each it prints the outcome (completed, or the monitor's named cause), collisions, the
minimum clearance, the tank's minimum against its floor, the largest tracking error, whether
every signal was logged up to the stop, and the channel's energy-ledger residual, then the
Markdown table; ``--write-readme`` puts it between the ``faults-table`` markers of README.md::

    python benchmarks/bench_faults.py [--maps ground_truth perception] [--t0 12] [--width 1]
        [--jobs 2] [--write-readme]

What each fault does and what the vehicle and the operator do about it: ``docs/faults.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from hapticnav.analysis.faults import fault_outcome
from hapticnav.config.scenario import load_scenario
from hapticnav.simulation.run import RunFailed, run

README = Path(__file__).resolve().parents[1] / "README.md"
START, END = "<!-- faults-table:start -->", "<!-- faults-table:end -->"

#: The faults of the matrix, with the fields each needs.
FAULTS = {
    "camera_blackout": "",
    "camera_freeze": "",
    "pose_dropout": "",
    "imu_bias_step": ", accel_bias_m_per_s2: [0.5, 0.0, 0.0], gyro_bias_rad_per_s: [0, 0, 0.02]",
    "channel_blackout": "",
    "delay_spike": ", extra_delay_s: 0.3",
    "operator_release": "",
}


def run_case(kind: str, map_source: str, t0: float, width: float) -> dict:
    t1 = t0 + width
    fault = f"[{{kind: {kind}, t_start_s: {t0}, t_end_s: {t1}{FAULTS[kind]}}}]"
    scenario = load_scenario(
        overrides=[
            f"map_source={map_source}",
            f"duration_s={t1 + 2.5}",
            f"faults={fault}",
            "logging.plots=false",
            "viewer.record=false",
        ]
    )
    with tempfile.TemporaryDirectory() as out:
        try:
            result = run(scenario, out_dir=out, progress=False)
            metrics, logs = result.metrics, result.logs
        except RunFailed:
            metrics = json.loads((Path(out) / "metrics.json").read_text())
            with np.load(Path(out) / "logs.npz") as f:
                logs = {k: f[k] for k in f.files}
    row = fault_outcome(metrics, logs)
    row.update(kind=kind, map_source=map_source, window=f"{t0:g}-{t1:g} s")
    return row


def _fmt(v, spec):
    return "-" if v is None else format(v, spec)


def table(rows: list[dict]) -> str:
    lines = [
        "| fault (window) | map | outcome | collisions | min clearance m | tank min J (floor) "
        "| max tracking error m | logs complete | channel ledger residual J |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        outcome = r["status"]
        if r["status"] != "completed":
            outcome = f"{r['status']} at {r['stopped_at_s']:.2f} s: {r['cause']}"
        tank = "-"
        if r["tank_min_J"] is not None:
            tank = f"{r['tank_min_J']:.3f} ({r['tank_floor_J']:g})"
        lines.append(
            f"| `{r['kind']}` ({r['window']}) | {r['map_source']} | {outcome} | "
            f"{r['collisions']} | {_fmt(r['min_clearance_m'], '.3f')} | {tank} | "
            f"{_fmt(r['tracking_max_m'], '.3f')} | {'yes' if r['logs_complete'] else 'NO'} | "
            f"{_fmt(r['channel_ledger_residual_J'], '.1e')} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maps", nargs="+", default=["ground_truth", "perception"])
    parser.add_argument("--faults", nargs="+", default=list(FAULTS))
    parser.add_argument("--t0", type=float, default=12.0)
    parser.add_argument("--width", type=float, default=1.0)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--write-readme", action="store_true", help="write the README's table")
    parser.add_argument(
        "--camera-faults-only-on-camera-map",
        action="store_true",
        help="on the camera's map run only the camera faults (the others: oracle map only)",
    )
    parser.add_argument("--rows", type=Path, help="also write each row as JSON to this folder")
    args = parser.parse_args()
    # No camera on the oracle map (the pose is the mocap's): the camera faults run on the
    # camera's map only (a scenario refuses a fault on a block it does not have).
    cases = [
        (k, m)
        for m in args.maps
        for k in args.faults
        if not (m == "ground_truth" and k.startswith("camera_"))
        and not (
            args.camera_faults_only_on_camera_map
            and m == "perception"
            and not k.startswith("camera_")
        )
    ]
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        futures = [pool.submit(run_case, k, m, args.t0, args.width) for k, m in cases]
        rows = []
        for f in futures:
            rows.append(f.result())
            r = rows[-1]
            if args.rows:
                args.rows.mkdir(parents=True, exist_ok=True)
                name = f"{r['map_source']}-{r['kind']}.json"
                (args.rows / name).write_text(json.dumps(r, indent=1, default=str))
            print(
                f"{r['kind']:>17} {r['map_source']:>12}: {r['status']} "
                f"{r['cause']} collisions={r['collisions']} tank_min={r['tank_min_J']}",
                flush=True,
            )
    text = table(rows) + f"\n\n(load average at the end: {os.getloadavg()[0]:.1f})"
    print(text)
    if args.write_readme:
        readme = README.read_text()
        head, rest = readme.split(START, 1)
        _, tail = rest.split(END, 1)
        README.write_text(f"{head}{START}\n{text}\n{END}{tail}")


if __name__ == "__main__":
    main()
