"""Real-time factor of the plant + low-level controller alone at default rates.

Runs the default scenario's scripted flight (1 kHz discrete MultibodyPlant with Propellers,
500 Hz controller, 500 Hz reference, 100 Hz clearance monitor, 100 Hz logging) for a few
simulated seconds, several times, and prints simulated seconds per wall second (median, min,
max) and per process CPU second, plus the same with the clearance monitor's rate lowered, the
controller at 250 Hz and the position loop without its integral term, side by side.

    python benchmarks/bench_plant_controller.py [--seconds 10] [--repeats 5] [--write-docs]

``--write-docs`` puts the table in this benchmark's section of docs/benchmarks.md.
"""

import argparse
import statistics
import time

import _report
from pydrake.systems.analysis import Simulator

from hapticnav.config.scenario import load_scenario
from hapticnav.diagram.builder import build_diagram


def measure(overrides, seconds, repeats):
    """Real-time factors of ``repeats`` runs: (wall, process CPU) simulated s per s."""
    rtfs, cpu_rtfs = [], []
    for _ in range(repeats):
        built = build_diagram(load_scenario(overrides=overrides))
        sim = Simulator(built.diagram)
        sim.Initialize()
        start, cpu = time.perf_counter(), time.process_time()
        sim.AdvanceTo(seconds)
        rtfs.append(seconds / (time.perf_counter() - start))
        cpu_rtfs.append(seconds / (time.process_time() - cpu))
    return rtfs, cpu_rtfs


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--repeats", type=int, default=5)
    args, report = _report.parse(parser, __file__, argv)
    cases = [
        ("default rates", []),
        ("clearance monitor 10 Hz", ["logging.clearance_rate_hz=10"]),
        ("controller 250 Hz", ["low_level_controller.rate_hz=250"]),
        ("PD position loop (no integral)", ["low_level_controller.position_integral_time_s=.inf"]),
    ]
    table = report.table(
        [
            ("case", 32),
            ("median RTF", 11),
            ("min", 7),
            ("max", 7),
            ("of default", 11),
            ("CPU RTF", 8),
            "of default",
        ],
        title=f"{args.seconds:g} simulated s per run, runs per case: {args.repeats}",
    )
    baseline = cpu_baseline = None
    for name, overrides in cases:
        rtfs, cpu_rtfs = measure(overrides, args.seconds, args.repeats)
        med, cpu = statistics.median(rtfs), statistics.median(cpu_rtfs)
        baseline, cpu_baseline = baseline or med, cpu_baseline or cpu
        table.add(
            name,
            f"{med:.2f}",
            f"{min(rtfs):.2f}",
            f"{max(rtfs):.2f}",
            f"x{med / baseline:.2f}",
            f"{cpu:.2f}",
            f"x{cpu / cpu_baseline:.2f}",
        )
    report.finish()


if __name__ == "__main__":
    main()
