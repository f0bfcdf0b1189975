"""The fault matrix: each injected fault at the hard moments of the experiment, on both maps.

For each map (``map_source: ground_truth``, the oracle map, and ``perception``, the camera's)
the default scenario first runs without a fault, 3 s past its end (the span the latest window
is compared over). Its clearance log within the scenario's duration gives that map's hard moments
(:func:`hapticnav.analysis.faults.hard_moments`, a rule, not a tuned time):

- ``closest``: a window of ``--width`` s centred on the first instant the vehicle comes within
  1 cm of its smallest clearance to any obstacle or wall;
- ``piloted``: the ``--width`` s ending at the instant of the shortest time to contact
  (clearance / closing speed) while the operator's hand is on: the operator driving the
  vehicle towards an obstacle.

Then each fault runs alone in each window, to the scenario's end (or 2.5 s past the window if
that is later). A fault the map's diagram has no block for (a camera fault on the oracle map,
where the pose is the mocap's and nothing renders) is refused by the scenario's validation; its
row says so with the validation's message. For each run it prints the outcome (completed, or
the monitor's named cause), collisions, the minimum clearance over the run and over the window
plus 2.5 s (beside the fault-free run's over the same span), the final distance to the target,
the tank's minimum against its floor, the largest tracking error, whether every signal was
logged up to the stop, the channel's energy-ledger residual and, on the camera's map, the final
map's precision with its OBSTACLE cubes off every surface (the fault-free run's at its own end,
``benchmarks/bench_pose_uncertainty.py`` sets the IMU bias step's map beside the fault-free one
at the same instants), then the Markdown table with
the machine's load and the commit; ``--write-docs`` puts it in this benchmark's section of
docs/benchmarks.md (its markers checked before the runs start)::

    python benchmarks/bench_faults.py [--maps ground_truth perception] [--moments closest piloted]
        [--width 1] [--jobs 2] [--baseline MAP=RUN_DIR ...] [--rows DIR] [--write-docs]

``--baseline`` reuses a fault-free run folder of the default scenario (``hapticnav simulate
--out DIR --set duration_s=53 [--set map_source=MAP]``) instead of running it again; with
``--rows DIR`` a fault run whose row is already in DIR (same fault, map and window) is not run
again, so an interrupted matrix resumes.

What each fault does and what the vehicle and the operator do about it: ``docs/faults.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import _report
import numpy as np

from hapticnav.analysis.faults import fault_outcome, hard_moments
from hapticnav.common.errors import ConfigError
from hapticnav.config.scenario import load_scenario
from hapticnav.perception.groundtruth import near_surface
from hapticnav.perception.occupancy import CubeState, read_saved_map
from hapticnav.simulation.run import RunFailed, run
from hapticnav.world.geometry import true_surface_keys

ROOT = Path(__file__).resolve().parents[1]
#: Simulated time after a fault's window at least, s.
AFTER_S = 2.5
QUIET = ["logging.plots=false", "viewer.record=false"]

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


def _load_run(out: Path) -> tuple[dict, dict]:
    metrics = json.loads((out / "metrics.json").read_text())
    with np.load(out / "logs.npz") as f:
        logs = {k: f[k] for k in f.files}
    return metrics, logs


def _clearance(logs: dict) -> tuple[np.ndarray, np.ndarray]:
    return (
        np.asarray(logs["clearance_monitor.clearance.time"]),
        np.asarray(logs["clearance_monitor.clearance"][:, 0]),
    )


def _span_min(clearance: tuple[np.ndarray, np.ndarray], a: float, b: float) -> float | None:
    t, c = clearance
    inside = (t >= a) & (t <= b)
    return float(c[inside].min()) if inside.any() else None


def _map_precision(out: Path, scenario) -> tuple[float, int] | None:
    """The precision of the run's final map (its ``map.npz``; OBSTACLE cubes within one cube
    of a true surface) and its OBSTACLE cubes not on any surface; None without a camera map."""
    saved = read_saved_map(out / "map.npz")
    if saved is None:
        return None
    keys, states, cube = saved
    obstacle = keys[states == CubeState.OBSTACLE]
    if not len(obstacle):
        return None
    near = near_surface(obstacle, true_surface_keys(scenario, cube, both_sides=True))
    return float(near.mean()), int((~near).sum())


def _row(metrics: dict, logs: dict, out: Path | None = None, scenario=None, **extra) -> dict:
    row = fault_outcome(metrics, logs)
    row["final_distance_m"] = metrics.get("final_target_distance_m")
    precision = None if out is None else _map_precision(out, scenario)
    row["map_precision"], row["map_off_surface"] = precision or (None, None)
    row.update(extra)
    return row


def fault_free(map_source: str, width: float, baseline: Path | None) -> dict:
    """The map's fault-free run (or a given run folder), its row and its hard moments.

    The run goes on :data:`AFTER_S` + ``width`` / 2 past the scenario's end, so that it covers
    the span every fault run is compared over; the moments are taken within the scenario's
    duration."""
    duration = load_scenario().duration_s
    end = duration + width / 2 + AFTER_S
    scenario = load_scenario(overrides=QUIET + [f"map_source={map_source}", f"duration_s={end:g}"])
    if baseline is not None:
        metrics, logs = _load_run(baseline)
        if metrics.get("map_source", map_source) != map_source:
            raise SystemExit(f"--baseline {baseline}: a run on {metrics['map_source']!r}")
        if metrics.get("duration_s", 0.0) < end - 1e-6 or metrics.get("faults"):
            raise SystemExit(
                f"--baseline {baseline}: got a run of {metrics.get('duration_s')} s with faults "
                f"{metrics.get('faults')}; allowed: a fault-free run of at least {end:g} s "
                f"(--set duration_s={end:g})"
            )
        precision = _map_precision(baseline, scenario)
    else:
        with tempfile.TemporaryDirectory() as out:
            result = run(scenario, out_dir=out, progress=False)
            metrics, logs = result.metrics, result.logs
            precision = _map_precision(Path(out), scenario)
    hand_on = [(s.t_start_s, s.t_end_s) for s in scenario.operator.segments if s.hand_on]
    t = logs["clearance_monitor.clearance.time"]
    within = {
        k: logs[k][t <= duration + 1e-9]
        for k in ("clearance_monitor.clearance", "clearance_monitor.clearance.time")
    }
    moments = hard_moments(within, hand_on, width)
    row = _row(metrics, logs, kind="none", map_source=map_source, moment="-", window="-")
    row["map_precision"], row["map_off_surface"] = precision or (None, None)
    row["run_end_s"] = float(metrics["duration_s"])
    target = np.asarray(scenario.target.position_m)
    state_t, state = logs["plant.vehicle_state.time"], logs["plant.vehicle_state"]
    return {
        "row": row,
        "moments": moments,
        "clearance": _clearance(logs),
        "distance": (state_t, np.linalg.norm(state[:, 4:7] - target, axis=1)),
    }


def run_end(t1: float) -> float:
    """A fault run's end: the scenario's, or :data:`AFTER_S` past the window if later."""
    return max(load_scenario().duration_s, t1 + AFTER_S)


def fault_scenario(kind: str, map_source: str, t0: float, t1: float):
    """The default scenario with one fault over ``[t0, t1)`` (ConfigError if it does not apply)."""
    duration = run_end(t1)
    fault = f"[{{kind: {kind}, t_start_s: {t0}, t_end_s: {t1}{FAULTS[kind]}}}]"
    return load_scenario(
        overrides=QUIET
        + [f"map_source={map_source}", f"duration_s={duration:g}", f"faults={fault}"]
    )


def run_case(kind: str, map_source: str, moment: str, t0: float, t1: float) -> dict:
    scenario = fault_scenario(kind, map_source, t0, t1)
    with tempfile.TemporaryDirectory() as out:
        try:
            result = run(scenario, out_dir=out, progress=False)
            metrics, logs = result.metrics, result.logs
        except RunFailed:
            metrics, logs = _load_run(Path(out))
        return _row(
            metrics,
            logs,
            Path(out),
            scenario,
            kind=kind,
            map_source=map_source,
            moment=moment,
            window=f"{t0:g}-{t1:g} s",
            window_clearance_m=_span_min(_clearance(logs), t0, t1 + AFTER_S),
            run_end_s=float(metrics["duration_s"]),
        )


def _saved_row(folder: Path | None, map_source: str, moment: str, kind: str) -> dict | None:
    """A row an earlier call wrote to ``--rows`` (None if there is none or it is not a run)."""
    path = None if folder is None else folder / f"{map_source}-{moment}-{kind}.json"
    if path is None or not path.is_file():
        return None
    row = json.loads(path.read_text())
    return row if row.get("status") not in (None, "n/a") else None


def _fmt(v, spec):
    return "-" if v is None else format(v, spec)


def _precision(r: dict) -> str:
    """The camera map's precision at the run's end, with its cubes off every surface."""
    if r.get("map_precision") is None:
        return "-"
    return f"{r['map_precision']:.3f} ({r['map_off_surface']})"


def table(rows: list[dict]) -> str:
    lines = [
        "| fault | moment (window) | map | outcome | collisions | min clearance m "
        "| clearance in window + 2.5 s m (no fault) | final distance m (no fault) "
        "| tank min J (floor) "
        "| max tracking error m | logs complete | channel ledger residual J "
        "| map precision at the end (cubes off every surface) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if r["status"] == "n/a":
            lines.append(
                f"| `{r['kind']}` | {r['moment']} ({r['window']}) | {r['map_source']} | n/a, "
                f"the scenario refuses it: {r['cause'].split('allowed: ', 1)[-1]} "
                "| - | - | - | - | - | - | - | - | - |"
            )
            continue
        if r["moment"] == "-":
            moment = f"- (run to {r['run_end_s']:g} s)"
        else:
            moment = f"{r['moment']} ({r['window']}; run to {r['run_end_s']:g} s)"
        outcome = r["status"]
        if r["status"] != "completed":
            outcome = f"{r['status']} at {r['stopped_at_s']:.2f} s: {r['cause']}"
        tank = "-"
        if r["tank_min_J"] is not None:
            tank = f"{r['tank_min_J']:.3f} ({r['tank_floor_J']:g})"
        window = "-"
        if r.get("window_clearance_m") is not None:
            window = (
                f"{r['window_clearance_m']:.3f} ({_fmt(r.get('window_clearance_ref_m'), '.3f')})"
            )
        final = _fmt(r["final_distance_m"], ".3f")
        if r.get("final_distance_ref_m") is not None:
            final += f" ({r['final_distance_ref_m']:.3f})"
        kind = "none" if r["kind"] == "none" else f"`{r['kind']}`"
        lines.append(
            f"| {kind} | {moment} | {r['map_source']} | {outcome} | {r['collisions']} | "
            f"{_fmt(r['min_clearance_m'], '.3f')} | {window} | "
            f"{final} | {tank} | "
            f"{_fmt(r['tracking_max_m'], '.3f')} | {'yes' if r['logs_complete'] else 'NO'} | "
            f"{_fmt(r['channel_ledger_residual_J'], '.1e')} | {_precision(r)} |"
        )
    return "\n".join(lines)


def _commit() -> str:
    root = ROOT
    try:
        head = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "--short", "HEAD"],
            capture_output=True, text=True, check=True,
        ).stdout.strip()  # fmt: skip
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--", "hapticnav"],
            capture_output=True, text=True, check=True,
        ).stdout.strip()  # fmt: skip
    except (OSError, subprocess.CalledProcessError):
        return "unknown git revision"
    return f"git revision {head}" + (" with uncommitted changes to hapticnav/" if dirty else "")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maps", nargs="+", default=["ground_truth", "perception"])
    parser.add_argument("--faults", nargs="+", default=list(FAULTS), choices=list(FAULTS))
    parser.add_argument("--moments", nargs="+", default=["closest", "piloted"],
                        choices=["closest", "piloted"])  # fmt: skip
    parser.add_argument("--width", type=float, default=1.0, help="fault window, s")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--baseline", nargs="*", default=[], metavar="MAP=RUN_DIR",
                        help="reuse a fault-free run folder of the default scenario")  # fmt: skip
    parser.add_argument("--rows", type=Path,
                        help="write each row as JSON to this folder; a row already there for "
                             "the same fault, map and window is reused (resume)")  # fmt: skip
    args, report = _report.parse(parser, __file__, argv)
    if not args.width > 0:
        parser.error(f"--width: got {args.width}; allowed: > 0")
    baselines = {}
    for item in args.baseline:
        key, sep, folder = item.partition("=")
        if not sep or key not in args.maps or not (Path(folder) / "logs.npz").is_file():
            parser.error(f"--baseline: got {item!r}; allowed: MAP=RUN_DIR, MAP one of "
                         f"{args.maps}, RUN_DIR a run folder with logs.npz")  # fmt: skip
        baselines[key] = Path(folder)
    load_start = os.getloadavg()[0]

    def emit(r: dict) -> None:
        if args.rows:
            args.rows.mkdir(parents=True, exist_ok=True)
            name = f"{r['map_source']}-{r['moment']}-{r['kind']}.json".replace("-.", ".")
            (args.rows / name).write_text(json.dumps(r, indent=1, default=str))
        print(
            f"{r['kind']:>17} {r['map_source']:>12} {r['moment']:>8} {r['window']:>14}: "
            f"{r['status']} {r['cause']} collisions={r['collisions']} "
            f"clearance={r['min_clearance_m']} window={r.get('window_clearance_m')}",
            flush=True,
        )

    commit = _commit()
    resumed = 0
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        free = {m: pool.submit(fault_free, m, args.width, baselines.get(m)) for m in args.maps}
        free = {m: f.result() for m, f in free.items()}
        rows, futures = [], []
        for m in args.maps:
            rows.append(dict(free[m]["row"], commit=commit))
            emit(rows[-1])
            for moment in args.moments:
                t0, t1 = free[m]["moments"][moment]
                window = f"{t0:g}-{t1:g} s"
                for kind in args.faults:
                    try:
                        fault_scenario(kind, m, t0, t1)
                    except ConfigError as e:
                        rows.append(
                            dict(kind=kind, map_source=m, moment=moment, window=window,
                                 status="n/a", cause=str(e), collisions=None,
                                 min_clearance_m=None, commit=commit)
                        )  # fmt: skip
                        emit(rows[-1])
                        continue
                    saved = _saved_row(args.rows, m, moment, kind)
                    if saved is not None and saved.get("window") == window:
                        rows.append(saved)  # finished by an earlier call (resumed)
                        resumed += 1
                        continue
                    rows.append(None)
                    futures.append((len(rows) - 1, pool.submit(run_case, kind, m, moment, t0, t1)))
        for i, f in futures:
            rows[i] = dict(f.result(), commit=commit)
            emit(rows[i])
    for r in rows:
        if r["status"] == "n/a" or r["kind"] == "none":
            continue
        t0, t1 = (float(x) for x in r["window"].removesuffix(" s").split("-"))
        r.setdefault("run_end_s", run_end(t1))
        ref = free[r["map_source"]]
        r["window_clearance_ref_m"] = _span_min(ref["clearance"], t0, t1 + AFTER_S)
        t, distance = ref["distance"]
        r["final_distance_ref_m"] = float(distance[min(np.searchsorted(t, r["run_end_s"] - 1e-9),
                                                       len(t) - 1)])  # fmt: skip
    reused = ", ".join(f"{m}: {p}" for m, p in baselines.items())
    commits = sorted({r.get("commit", "unrecorded") for r in rows})
    text = table(rows) + (
        f"\n\n(`python benchmarks/bench_faults.py`, {'; '.join(commits)}; load average "
        f"{load_start:.1f} at the start and {os.getloadavg()[0]:.1f} at the end on the shared "
        f"2-core machine, {args.jobs} runs at a time"
        + (f"; {resumed} rows resumed from {args.rows}" if resumed else "")
        + (f"; fault-free runs from the folders {reused}" if reused else "")
        + ")"
    )
    report.note(text)
    report.finish()


if __name__ == "__main__":
    main()
