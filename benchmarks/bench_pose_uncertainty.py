"""The fault matrix's IMU bias step on the camera's map, with the perception weighing the
keyframe poses by their uncertainty and trusting them, side by side.

The default scenario (``map_source: perception``, the mocap pose source) runs with the fault
matrix's ``imu_bias_step`` (``benchmarks/bench_faults.py``: 0.5 m/s^2 along x, 0.02 rad/s
about z, 1 s) at one of its windows, once with ``perception.triangulation.pose_uncertainty``
on (the default: a point's expected error counts the keyframe poses' standard deviations,
``docs/perception.md``) and once off (the poses trusted, the paper's method), and once
without the fault (weighing on). For each run the map is read at the fault's start, its end
and 2.5 s after, and each time the benchmark prints the map's precision (the share of its
OBSTACLE cubes within one cube of a true surface), its OBSTACLE cubes, those of them not on
any surface, and the precision of the OBSTACLE cubes that appeared after the fault started
(the cubes the fault could have put there). ``--write-docs`` puts the table in this
benchmark's section of docs/benchmarks.md::

    python benchmarks/bench_pose_uncertainty.py [--window 39.49 40.49] [--jobs 2] [--write-docs]

The default window is the fault matrix's ``piloted`` window on the camera's map (the operator
driving the vehicle towards the cylinder; mapping goes on in it).
"""

from __future__ import annotations

import argparse
import math
import os
import time
from concurrent.futures import ProcessPoolExecutor

import _report
import numpy as np
from bench_faults import AFTER_S, FAULTS, QUIET, _commit

from hapticnav.config.scenario import load_scenario
from hapticnav.perception.groundtruth import near_surface
from hapticnav.perception.occupancy import CubeState
from hapticnav.world.geometry import true_surface_keys

#: The variants: (name, overrides, with the fault).
VARIANTS = {
    "weighed": (["perception.triangulation.pose_uncertainty=true"], True),
    "trusted": (["perception.triangulation.pose_uncertainty=false"], True),
    "no fault": (["perception.triangulation.pose_uncertainty=true"], False),
}


def _scores(occupancy, scenario, before: set) -> dict:
    """The map's OBSTACLE cubes, those not on a surface, and of them those not in ``before``
    (keys as tuples)."""
    keys, states = occupancy.keys_and_states()
    obstacle = keys[states == CubeState.OBSTACLE]
    near = near_surface(obstacle, true_surface_keys(scenario, occupancy.cube_size, both_sides=True))
    new = np.array([tuple(k) not in before for k in obstacle], dtype=bool)
    n, n_new = len(obstacle), int(new.sum())
    return {
        "precision": float(near.mean()) if n else math.nan,
        "n_obstacle": n,
        "n_wrong": int((~near).sum()),
        "n_new": n_new,
        "n_new_wrong": int((new & ~near).sum()),
        "new_precision": float(near[new].mean()) if n_new else math.nan,
        "obstacle_keys": {tuple(k) for k in obstacle},
    }


def run_variant(name: str, t0: float, t1: float) -> dict:
    """One run of the variant ``name`` with the fault over ``[t0, t1)``: the map's scores at
    ``t0``, ``t1`` and ``t1 + AFTER_S``."""
    from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

    from hapticnav.diagram.builder import build_diagram
    from hapticnav.simulation.run import stop_workers, wait_for_workers

    overrides, with_fault = VARIANTS[name]
    end = t1 + AFTER_S
    extra = [f"duration_s={end:g}", "map_source=perception"]
    if with_fault:
        fault = (
            f"[{{kind: imu_bias_step, t_start_s: {t0}, t_end_s: {t1}{FAULTS['imu_bias_step']}}}]"
        )
        extra.append(f"faults={fault}")
    scenario = load_scenario(overrides=QUIET + extra + overrides)
    built = build_diagram(scenario)
    simulator = Simulator(built.diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    simulator.set_target_realtime_rate(0.0)
    context = simulator.get_context()
    perception = built.perception.perception
    start, cpu = time.perf_counter(), time.process_time()
    rows = {}
    before: set = set()
    try:
        simulator.Initialize()
        wait_for_workers(built.diagram, context)
        for label, t in (("start", t0), ("end", t1), ("after", end)):
            simulator.AdvanceTo(t)
            occupancy = perception.GetOutputPort("map").Eval(
                perception.GetMyContextFromRoot(context)
            )
            scores = _scores(occupancy, scenario, before)
            if label == "start":
                before = scores["obstacle_keys"]
            scores.pop("obstacle_keys")
            rows[label] = scores
    finally:
        stop_workers(built.diagram, context)
    return {
        "variant": name,
        "rows": rows,
        "wall_s": time.perf_counter() - start,
        "cpu_s": time.process_time() - cpu,
    }


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--window", nargs=2, type=float, default=[39.49, 40.49],
                        metavar=("T0", "T1"), help="the fault's window, s")  # fmt: skip
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--jobs", type=int, default=2)
    args, report = _report.parse(parser, __file__, argv)
    t0, t1 = args.window
    if not 0 < t0 < t1:
        parser.error(f"--window: got {t0} {t1}; allowed: 0 < T0 < T1")
    load = os.getloadavg()[0]
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        futures = [pool.submit(run_variant, v, t0, t1) for v in args.variants]
        results = [f.result() for f in futures]
    table = report.table(
        ["run", "map at", "precision", "OBSTACLE cubes", "not on a surface",
         "new since the fault's start", "of them not on a surface", "precision of the new"],
        title=f"Map precision under the IMU bias step ({t0:g}-{t1:g} s): pose uncertainty "
        "weighed vs trusted",
    )  # fmt: skip
    for r in results:
        for label, t in (("start", t0), ("end", t1), ("after", t1 + AFTER_S)):
            s = r["rows"][label]
            new = "-" if label == "start" else str(s["n_new"])
            new_wrong = "-" if label == "start" else str(s["n_new_wrong"])
            new_precision = (
                "-" if label == "start" or not s["n_new"] else f"{s['new_precision']:.3f}"
            )
            table.add(
                r["variant"], f"{label} ({t:g} s)", f"{s['precision']:.3f}", str(s["n_obstacle"]),
                str(s["n_wrong"]), new, new_wrong, new_precision,
            )  # fmt: skip
    cpu = ", ".join(f"{r['variant']} {r['cpu_s']:.0f} s" for r in results)
    report.note(
        f"(`python benchmarks/bench_pose_uncertainty.py`, {_commit()}; fault "
        f"`imu_bias_step`{FAULTS['imu_bias_step']}; CPU of each run's simulation process: "
        f"{cpu}; load average {load:.1f} at the start and {os.getloadavg()[0]:.1f} at the end "
        f"on the shared 2-core machine, {args.jobs} runs at a time)"
    )
    report.finish()


if __name__ == "__main__":
    main()
