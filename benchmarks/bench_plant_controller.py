"""Real-time factor of the plant + low-level controller alone at default rates.

Runs the default scenario's scripted flight (1 kHz discrete MultibodyPlant with Propellers,
500 Hz controller, 500 Hz reference, 100 Hz clearance monitor, 100 Hz logging) for a few
simulated seconds, several times, and prints simulated seconds per wall second (median, min,
max), plus the same with the clearance monitor's rate lowered, side by side.

    python benchmarks/bench_plant_controller.py [--seconds 10] [--repeats 5]
"""

import argparse
import statistics
import time

from pydrake.systems.analysis import Simulator

from hapticnav.config.scenario import load_scenario
from hapticnav.diagram.builder import build_diagram


def measure(overrides, seconds, repeats):
    rtfs = []
    for _ in range(repeats):
        built = build_diagram(load_scenario(overrides=overrides))
        sim = Simulator(built.diagram)
        sim.Initialize()
        start = time.perf_counter()
        sim.AdvanceTo(seconds)
        rtfs.append(seconds / (time.perf_counter() - start))
    return rtfs


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    cases = [
        ("default rates", []),
        ("clearance monitor 10 Hz", ["logging.clearance_rate_hz=10"]),
        ("controller 250 Hz", ["low_level_controller.rate_hz=250"]),
    ]
    print(f"{'case':<28} {'median RTF':>11} {'min':>7} {'max':>7}  ({args.repeats} runs)")
    baseline = None
    for name, overrides in cases:
        rtfs = measure(overrides, args.seconds, args.repeats)
        med = statistics.median(rtfs)
        baseline = baseline or med
        print(
            f"{name:<28} {med:11.2f} {min(rtfs):7.2f} {max(rtfs):7.2f}  "
            f"x{med / baseline:.2f} of default"
        )


if __name__ == "__main__":
    main()
