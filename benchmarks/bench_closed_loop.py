"""Cost of the closed loop (the default scenario: camera map, EKF): where the wall time goes.

The target is a whole-run real-time factor >= 1 at the paper's rates and resolution; this
measures the cost shares of render, perception and control. This prints, for the first
``--duration``
simulated seconds of the default scenario (take-off and inspection: the camera sees both
obstacles and the target):

1. one row per configuration, uninstrumented: wall s per simulated s, CPU s per simulated s
   (every thread of the process and of its worker processes: Mesa renders on both cores),
   real-time factor, and the ratio to the first row:
   - ``sync vtk`` / ``sync gl``: ``camera.render_delay_s: 0`` and ``perception_delay_s: 0``
     (render and perception at the capture instant, in the simulation's thread) with
     ``camera.renderer`` vtk or gl;
   - ``gl, perc. bg``: ``sync gl`` with the perception in its worker process
     (``perception_delay_s: 0.018``);
   - ``gl, both bg``: the shipped default: the gl render in the camera's worker process as well
     (``render_delay_s: 0.018``, ``perception_delay_s: 0.012``), so both overlap the control
     loop;
   - ``no AA``: the default with ``camera.antialiasing: false`` (the gl engine without its
     anti-aliasing pass: a third less render time, staircase edges);
   - ``no camera``: ``map_source: ground_truth`` (the control loop and plant alone);
   - ``floor``: the same diagram with the body of every periodic update of the Python blocks
     skipped (same events, ports, plant, C++ blocks and logs; the call into Python remains):
     what the framework costs at the paper's rates, i.e. the ceiling any speed-up of the
     Python blocks' maths can reach (run in a child process: it patches the classes);
2. the cost shares of one instrumented synchronous run (the scenario's renderer): the render
   (timed around the camera's hold, which is where the image is rendered), each Python
   block's callbacks (outermost call only, so a block that evaluates another's output port
   carries that cost), and the rest (plant, Drake's framework, C++ blocks, logging);
3. the render alone: its CPU seconds per simulated second, which bound the real-time factor of
   any schedule on this machine (CPU available: ``os.cpu_count()`` core-seconds per second).

The cost table ends with the total of the Python callbacks per simulated second (every
outermost call from Drake into a ``hapticnav.systems`` block: events and output ports).
``--no-camera`` runs only the ``no camera`` and ``floor`` rows and instruments the ``no camera``
configuration (the control loop's cost without the render; a short run of the blocks at the
paper's rates).

Run: ``python benchmarks/bench_closed_loop.py [--duration 8] [--rounds 3] [--no-camera]
[--write-docs]``. The machine is shared: compare the rows of one run, not runs with each other;
single runs of one row spread by +-15 % here, so ``--rounds`` runs every row that many times,
interleaved, and prints medians. ``--write-docs`` puts the tables in this benchmark's section of
docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import functools
import gc
import importlib
import inspect
import multiprocessing
import os
import pkgutil
import resource
import statistics
import tempfile
import time
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor

import _report
from pydrake.systems.framework import LeafSystem

import hapticnav.systems
import hapticnav.systems.camera as camera_module
from hapticnav.config.scenario import load_scenario
from hapticnav.simulation.run import run

_BASE = ["logging.plots=false", "viewer.record=false"]
# Render and perception in the simulation's thread (scenarios/default.yaml puts both in
# worker processes: the "gl, both bg" row).
_SYNC = ["camera.render_delay_s=0", "camera.perception_delay_s=0"]
_NO_CAMERA = ["map_source=ground_truth"]


def _scenario(duration: float, extra: list[str]):
    return load_scenario(overrides=[f"duration_s={duration}", *_BASE, *extra])


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _timed_run(duration: float, extra: list[str]) -> dict:
    scenario = _scenario(duration, extra)
    with tempfile.TemporaryDirectory() as out:
        wall0, cpu0, children0 = time.perf_counter(), time.process_time(), _children_cpu()
        metrics = run(scenario, out_dir=out, progress=False).metrics
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
        gc.collect()  # the run's worker processes end (and are waited for): their CPU counts
        cpu += _children_cpu() - children0
    # The run's own figure excludes building the diagram; the CPU time includes it.
    return {
        "rtf": metrics["real_time_factor"],
        "wall_per_s": 1.0 / metrics["real_time_factor"],
        "cpu_per_s": cpu / duration,
        "total_wall_s": wall,
        "metrics": metrics,
    }


class _Accounts:
    def __init__(self):
        self.seconds = defaultdict(float)
        self.calls = defaultdict(int)
        self.depth = 0


ACCOUNTS = _Accounts()


def _wrap(name: str, fn):
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        if ACCOUNTS.depth:
            return fn(*args, **kwargs)
        ACCOUNTS.depth += 1
        start = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            ACCOUNTS.seconds[name] += time.perf_counter() - start
            ACCOUNTS.calls[name] += 1
            ACCOUNTS.depth -= 1

    return wrapper


def _instrument_blocks() -> None:
    """Wraps every method of every LeafSystem class in ``hapticnav.systems`` (before the
    diagram is built, so the callbacks Drake stores are the wrapped ones)."""
    for info in pkgutil.iter_modules(hapticnav.systems.__path__):
        module = importlib.import_module(f"hapticnav.systems.{info.name}")
        for _, cls in inspect.getmembers(module, inspect.isclass):
            if cls.__module__ != module.__name__ or not issubclass(cls, LeafSystem):
                continue
            for attr, value in list(vars(cls).items()):
                if inspect.isfunction(value) and not attr.startswith("__"):
                    setattr(cls, attr, _wrap(f"{info.name}.{cls.__name__}", value))


class _TimedHold(LeafSystem):
    """Stands in for the camera's ``ZeroOrderHold`` of an abstract image: latches its input
    (evaluating it renders the image) at the same period, timing the evaluation."""

    def __init__(self, period_sec, abstract_model_value):
        super().__init__()
        self._u = self.DeclareAbstractInputPort("u", abstract_model_value)
        self._x = self.DeclareAbstractState(abstract_model_value)
        self.DeclareStateOutputPort("y", self._x)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period_sec, 0.0, self._latch)

    def _latch(self, context, state):
        start = time.perf_counter()
        value = self._u.Eval(context)
        ACCOUNTS.seconds["render (camera)"] += time.perf_counter() - start
        ACCOUNTS.calls["render (camera)"] += 1
        state.get_mutable_abstract_state(self._x).set_value(value)


def _floor_run(duration: float) -> dict:
    """The ``no camera`` row with every ``_update`` of a ``hapticnav.systems`` LeafSystem
    returning at once (in a child process: the patch is global)."""
    for info in pkgutil.iter_modules(hapticnav.systems.__path__):
        module = importlib.import_module(f"hapticnav.systems.{info.name}")
        for _, cls in inspect.getmembers(module, inspect.isclass):
            if cls.__module__ == module.__name__ and issubclass(cls, LeafSystem):
                if "_update" in vars(cls):
                    cls._update = lambda self, *args: None
    result = _timed_run(duration, _NO_CAMERA)
    result.pop("metrics")
    return result


def _instrumented(duration: float, extra: list[str]) -> tuple[float, dict, dict]:
    _instrument_blocks()
    camera_module.ZeroOrderHold = _TimedHold
    result = _timed_run(duration, extra)
    wall = result["wall_per_s"] * duration
    return wall, dict(ACCOUNTS.seconds), dict(ACCOUNTS.calls)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=8.0, help="simulated s per run")
    parser.add_argument(
        "--rounds",
        type=int,
        default=1,
        help="runs of each configuration, interleaved (round 1 of every row, then round 2, ...): "
        "the medians are printed, with the real-time factors' range",
    )
    parser.add_argument(
        "--no-camera",
        action="store_true",
        help="only the no camera and floor rows, and the cost shares of the no camera run",
    )
    args, report = _report.parse(parser, __file__, argv)
    if args.rounds < 1:
        parser.error(f"--rounds: got {args.rounds}; allowed: an integer >= 1")
    if args.no_camera and args.write_docs:
        parser.error(
            "--no-camera: got it with --write-docs; allowed: one of them (the docs hold every row)"
        )
    d = args.duration
    cores = os.cpu_count() or 1
    print(f"default scenario, first {d:g} s; {cores} cores; load {os.getloadavg()[0]:.1f}")
    rows = [
        ("sync vtk", [*_SYNC, "camera.renderer=vtk"]),
        ("sync gl", [*_SYNC, "camera.renderer=gl"]),
        ("gl, perc. bg", ["camera.render_delay_s=0", "camera.perception_delay_s=0.018"]),
        ("gl, both bg", []),
        ("no AA", ["camera.antialiasing=false"]),
        ("no camera", _NO_CAMERA),
    ]
    if args.no_camera:
        rows = rows[-1:]
    runs = {label: [] for label, _ in rows}
    for _ in range(args.rounds):
        for label, extra in rows:
            runs[label].append(_timed_run(d, extra))
    ranged = [("RTF range", 12)] if args.rounds > 1 else []
    table = report.table(
        [("configuration", 14), ("wall s/s", 9), ("cpu s/s", 8), ("RTF", 6), ("vs first", 8)]
        + ranged,
        title=f"default scenario, first {d:g} s, {args.rounds} round(s) (medians)",
    )
    base = None
    for label, _ in rows:
        wall, cpu, rtf = (
            statistics.median(r[key] for r in runs[label])
            for key in ("wall_per_s", "cpu_per_s", "rtf")
        )
        base = base or wall
        spread = [r["rtf"] for r in runs[label]]
        range_cell = [f"{min(spread):.2f}-{max(spread):.2f}"] if ranged else []
        table.add(label, f"{wall:.2f}", f"{cpu:.2f}", f"{rtf:.2f}", f"{base / wall:.2f}x",
                  *range_cell)  # fmt: skip

    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        r = pool.submit(_floor_run, d).result()
    table.add("floor", f"{r['wall_per_s']:.2f}", f"{r['cpu_per_s']:.2f}", f"{r['rtf']:.2f}",
              f"{base / r['wall_per_s']:.2f}x", *[""] * len(ranged))  # fmt: skip
    report.note("(floor: no camera, Python update bodies skipped; one run)")

    wall, seconds, calls = _instrumented(d, _NO_CAMERA if args.no_camera else _SYNC)
    run_name = "no camera" if args.no_camera else "sync"
    table = report.table(
        [("block", 44), ("calls/s", 8), ("us/call", 9), ("s per s", 8), ("share", 6)],
        title=f"cost shares, instrumented {run_name} run ({wall / d:.2f} wall s per simulated s)",
    )
    for name, s in sorted(seconds.items(), key=lambda kv: -kv[1]):
        table.add(name, f"{calls[name] / d:.0f}", f"{1e6 * s / calls[name]:.1f}", f"{s / d:.3f}",
                  f"{s / wall:.1%}")  # fmt: skip
    rest = wall - sum(seconds.values())
    table.add("rest (plant, framework, C++ blocks, logs)", "", "", f"{rest / d:.3f}",
              f"{rest / wall:.1%}")  # fmt: skip
    python_calls = sum(n for name, n in calls.items() if name != "render (camera)")
    table.add("Python callbacks (all blocks)", f"{python_calls / d:.0f}", "", "", "")
    render_s = seconds.get("render (camera)", 0.0) / d
    if args.no_camera:  # no render to account for
        report.finish()
        return
    report.note(
        f"\nrender alone: {render_s:.2f} wall s per simulated s (bench_render.py gives its CPU "
        f"time: Mesa uses every core, so with {cores} cores the render's CPU s per simulated s "
        f"over {cores} bounds the real-time factor of any schedule)"
    )
    report.finish()


if __name__ == "__main__":
    main()
