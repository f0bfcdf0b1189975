"""Real-time factor of the teleoperation loop (no plant, no camera) and each block's share.

The loop is ``tests/systems/test_teleop_loop.py``'s: operator (the schedule, read at the
master's events) -> master (hand, haptic device and master law at 2.5 kHz, in 500 Hz events of
5 substeps) -> channel (1 kHz) -> virtual_slave + passivity_supervisor (1 kHz) -> channel ->
master, with a stand-in vehicle (500 Hz) yielding F_c, and a
``vision_force`` block (100 Hz) over a ground-truth-like map of ~2400 OBSTACLE cubes (two walls
and a cylinder) plus a TARGET cube. Default rates, the operator holding a 4 cm offset.

Usage: ``python benchmarks/bench_teleop.py [--duration 5] [--runs 5] [--write-docs]``
(``--write-docs``: the tables into this benchmark's section of docs/benchmarks.md).

The real-time factor is simulated time / wall time, median of ``--runs`` runs without
instrumentation. The cost shares come from one extra run in which every block's update callback
(and the supervisor's ``scaling`` output) is wrapped in ``time.perf_counter`` accumulators; the
rest ("framework") is Drake's event dispatch, port evaluation and caching.
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import sys
import time
from pathlib import Path

import _report
import numpy as np
from pydrake.systems.analysis import Simulator

from hapticnav.perception.occupancy import CubeState, OccupancyMap
from hapticnav.systems.channel import Channel
from hapticnav.systems.master import Master
from hapticnav.systems.operator import Operator
from hapticnav.systems.passivity import PassivitySupervisor
from hapticnav.systems.virtual_slave import VirtualSlave
from hapticnav.systems.vision_force import VisionForce

_ROOT = Path(__file__).resolve().parent.parent


def _loop_module():
    path = _ROOT / "tests" / "systems" / "test_teleop_loop.py"
    spec = importlib.util.spec_from_file_location("teleop_loop", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["teleop_loop"] = module  # dataclasses look the module up
    spec.loader.exec_module(module)
    return module


def _room_map() -> OccupancyMap:
    m = OccupancyMap()
    g = np.arange(-2.0, 2.0, 0.1) + 0.05
    z = np.arange(0.0, 2.5, 0.1) + 0.05
    wall = np.array([[3.05, y, h] for y in g for h in z])
    side = np.array([[x, -1.55, h] for x in g for h in z])
    theta = np.linspace(0.0, 2 * np.pi, 16, endpoint=False)
    cylinder = np.array(
        [[1.5 + 0.2 * np.cos(t), 0.6 + 0.2 * np.sin(t), h] for t in theta for h in z]
    )
    m.set_state(np.concatenate([wall, side, cylinder]), CubeState.OBSTACLE)
    m.set_state(np.array([[2.95, 0.05, 1.05]]), CubeState.TARGET)
    return m


def _wall_s(loop, occupancy_map, duration: float) -> float:
    """Wall time of ``duration`` simulated seconds of the loop, the operator holding 4 cm."""
    params = loop.LoopParams(operator=loop.hold([0.04, 0.0, 0.0]))
    diagram, _, _ = loop.build_teleop_loop(params, log_period=0.0, occupancy_map=occupancy_map)
    simulator = Simulator(diagram)
    simulator.Initialize()
    start = time.perf_counter()
    simulator.AdvanceTo(duration)
    return time.perf_counter() - start


def _run(loop, occupancy_map, duration: float) -> float:
    return duration / _wall_s(loop, occupancy_map, duration)


_TIMED = {
    "operator": (Operator, "_calc_p_des"),
    "master": (Master, "_update"),
    "channel": (Channel, "_update"),
    "virtual_slave": (VirtualSlave, "_update"),
    "passivity_supervisor": (PassivitySupervisor, "_update"),
    "passivity_supervisor.scaling": (PassivitySupervisor, "_calc_scaling"),
    "vision_force": (VisionForce, "_update"),
}


def _instrumented(loop, occupancy_map, duration: float):
    totals = {name: 0.0 for name in list(_TIMED) + ["vehicle (stand-in)"]}
    counts = dict.fromkeys(totals, 0)
    originals = []
    targets = dict(_TIMED)
    targets["vehicle (stand-in)"] = (loop.StandInVehicle, "_update")
    for name, (cls, attr) in targets.items():
        original = getattr(cls, attr)
        originals.append((cls, attr, original))

        def timed(self, *args, _original=original, _name=name):
            t0 = time.perf_counter()
            result = _original(self, *args)
            totals[_name] += time.perf_counter() - t0
            counts[_name] += 1
            return result

        setattr(cls, attr, timed)
    try:
        wall = _wall_s(loop, occupancy_map, duration)
    finally:
        for cls, attr, original in originals:
            setattr(cls, attr, original)
    return wall, totals, counts


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=5.0, help="simulated seconds per run")
    parser.add_argument("--runs", type=int, default=5, help="runs for the median")
    args, report = _report.parse(parser, __file__, argv)
    loop = _loop_module()
    occupancy_map = _room_map()
    n_obstacles = len(occupancy_map.centers(CubeState.OBSTACLE))
    rtfs = [_run(loop, occupancy_map, args.duration) for _ in range(args.runs)]
    report.note(
        f"teleop loop, {args.duration:g} s simulated, {n_obstacles} obstacle cubes; "
        f"real-time factor: median {statistics.median(rtfs):.2f} "
        f"(runs: {', '.join(f'{r:.2f}' for r in rtfs)})"
    )
    wall, totals, counts = _instrumented(loop, occupancy_map, args.duration)
    table = report.table(
        [("block callback", 35), ("calls", 8), ("us/call", 9), ("total s", 9), ("share", 7)],
        title=f"instrumented run: wall {wall:.3f} s (RTF {args.duration / wall:.2f})",
    )
    accounted = 0.0
    for name, total in totals.items():
        n = counts[name]
        if name != "passivity_supervisor.scaling":  # nested in virtual_slave's update
            accounted += total
        per = 1e6 * total / n if n else 0.0
        table.add(name, n, f"{per:.1f}", f"{total:.3f}", f"{100 * total / wall:.1f}%")
    rest = wall - accounted
    table.add("framework (dispatch, ports, caches)", "", "", f"{rest:.3f}",
              f"{100 * rest / wall:.1f}%")  # fmt: skip
    report.note(
        "\n(passivity_supervisor.scaling runs inside virtual_slave's update, which evaluates its "
        "input, so its time is also inside that block's total.)"
    )
    report.finish()


if __name__ == "__main__":
    main()
