"""The simulation thread's Python blocks, side by side on two checkouts: cost and logs.

The real-time limit of a run is the simulation's one thread: the Python blocks' callbacks at
the paper's rates. This compares this checkout with another (``--baseline``: the Python of
another checkout's environment, e.g. ``/work/main/.venv/bin/python``) on the default scenario
without the camera (``map_source: ground_truth``) and prints:

1. per configuration (this checkout, the baseline, and each one's ``floor``: the same diagram
   with the body of every periodic update of the Python blocks skipped), the CPU seconds of
   the simulation (``Simulator.Initialize`` and ``AdvanceTo``, not the diagram's build nor
   the run folder's writing) per simulated second, and the ratio to the floor; then each
   checkout's cost over its floor (the update bodies' share) and this one's over the
   baseline's;
2. per block, calls per simulated second, CPU microseconds per call and CPU seconds per
   simulated second, exclusive (a block's callbacks without the other blocks' callbacks they
   evaluate through their input ports) of one instrumented run of each checkout;
3. with ``--compare-logs``: every logged signal of a default run (``--compare-duration``
   simulated s, ground-truth map; ``--camera`` adds one with the camera's map) of each
   checkout, compared column by column: identical bit for bit, or the largest difference
   relative to the column's scale, with the columns named; the columns that are the machine's
   wall or CPU time (the perception's ``ms_*``, ``cpu_ms_*``) are named apart.

Each measurement runs in its own child process (the instrumentation and the floor patch the
classes), the configurations interleaved over ``--rounds``; the medians are printed. The
machine is shared: compare the columns of one run, not runs with each other. CPU time
(``time.process_time``, ``time.thread_time`` per callback) is what is reported, so other
processes' load inflates it less than wall time.

Run: ``python benchmarks/bench_sim_thread.py --baseline /work/main/.venv/bin/python
[--duration 3] [--rounds 3] [--compare-logs [--camera]]``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

_BASE = ["logging.plots=false", "viewer.record=false"]
_NO_CAMERA = ["map_source=ground_truth"]


# ----------------------------------------------------------------------------- child side
def _patch_simulator(seconds: list[float]) -> None:
    """Times ``Initialize`` and ``AdvanceTo`` of the run's simulator (CPU s into ``seconds``)."""
    import hapticnav.simulation.run as run_module

    base = run_module.Simulator

    class TimedSimulator(base):
        def Initialize(self, *args, **kwargs):
            start = time.process_time()
            try:
                return super().Initialize(*args, **kwargs)
            finally:
                seconds[0] += time.process_time() - start

        def AdvanceTo(self, *args, **kwargs):
            start = time.process_time()
            try:
                return super().AdvanceTo(*args, **kwargs)
            finally:
                seconds[0] += time.process_time() - start

    run_module.Simulator = TimedSimulator


def _leaf_classes():
    import importlib
    import inspect
    import pkgutil

    from pydrake.systems.framework import LeafSystem

    import hapticnav.systems

    for info in pkgutil.iter_modules(hapticnav.systems.__path__):
        module = importlib.import_module(f"hapticnav.systems.{info.name}")
        for _, cls in inspect.getmembers(module, inspect.isclass):
            if cls.__module__ == module.__name__ and issubclass(cls, LeafSystem):
                yield info.name, cls


def _instrument(seconds: dict, calls: dict) -> None:
    """Wraps every method of every LeafSystem class of ``hapticnav.systems``: the CPU time of
    each outermost call of a block's method, less that of the other blocks' methods it calls
    (an input port's evaluation), goes to that block, named by the class of the system called
    (a method a class inherits, such as the ``SlaveSupervisor``'s of the
    ``PassivitySupervisor``, counts as the subclass's: one block, one row)."""
    import functools
    import inspect

    stack = []  # [block, CPU time of nested calls into other blocks]

    def block_name(system) -> str:
        cls = type(system)
        return f"{cls.__module__.rsplit('.', 1)[-1]}.{cls.__name__}"

    def wrap(fn):
        @functools.wraps(fn)
        def wrapper(*args, **kwargs):
            name = block_name(args[0])
            if stack and stack[-1][0] == name:  # a block calling itself: its own time
                return fn(*args, **kwargs)
            frame = [name, 0.0]
            stack.append(frame)
            start = time.thread_time()
            try:
                return fn(*args, **kwargs)
            finally:
                elapsed = time.thread_time() - start
                stack.pop()
                seconds[name] += elapsed - frame[1]
                calls[name] += 1
                if stack:
                    stack[-1][1] += elapsed

        return wrapper

    for _, cls in _leaf_classes():
        for attr, value in list(vars(cls).items()):
            if inspect.isfunction(value) and not attr.startswith("__"):
                setattr(cls, attr, wrap(value))


def _floor() -> None:
    for _, cls in _leaf_classes():
        if "_update" in vars(cls):
            cls._update = lambda self, *args: None


def _child(mode: str, duration: float, out_dir: str | None, extra: list[str]) -> dict:
    from hapticnav.config.scenario import load_scenario
    from hapticnav.simulation.run import run

    sim_cpu = [0.0]
    _patch_simulator(sim_cpu)
    seconds, calls = defaultdict(float), defaultdict(int)
    if mode == "profile":
        _instrument(seconds, calls)
    elif mode == "floor":
        _floor()
    scenario = load_scenario(overrides=[f"duration_s={duration}", *_BASE, *extra])
    with tempfile.TemporaryDirectory() as tmp:
        metrics = run(scenario, out_dir=out_dir or tmp, progress=False).metrics
    import hapticnav

    return {
        "hapticnav": str(Path(hapticnav.__file__).parents[1]),
        "sim_cpu_per_s": sim_cpu[0] / duration,
        "status": metrics.get("status"),
        "seconds": dict(seconds),
        "calls": dict(calls),
    }


def _spawn(python: str, mode: str, duration: float, out_dir=None, extra=()) -> dict:
    with tempfile.NamedTemporaryFile("r", suffix=".json") as result:
        command = [python, __file__, "--child", mode, "--duration", str(duration)]
        command += ["--child-result", result.name]
        if out_dir:
            command += ["--child-out", str(out_dir)]
        command += [f"--child-set={s}" for s in extra]
        env = dict(os.environ)
        if python != sys.executable:  # another checkout: none of this one's import path
            env.pop("PYTHONPATH", None)
        subprocess.run(command, check=True, cwd=tempfile.gettempdir(), env=env)
        return json.loads(Path(result.name).read_text())


# ----------------------------------------------------------------------------- logs
def _is_timing(label: str) -> bool:
    """A column whose values are the machine's wall or CPU time (``ms_total``, ``cpu_ms_*``,
    the visual odometry's ``ms``), not a simulated quantity: it differs between any two runs."""
    return label == "ms" or label.startswith(("ms_", "cpu_ms"))


def compare_logs(a: Path, b: Path) -> list[tuple[str, str]]:
    """Every signal of two run folders' ``logs.npz``, column by column: ``(name, verdict)``
    with verdict "identical", "identical apart from timing columns ...", "max rel diff X in
    [columns]" (the largest difference over the column's largest magnitude), or why they
    cannot be compared."""
    import numpy as np

    labels = json.loads((b / "signals.json").read_text())
    rows = []
    with np.load(a / "logs.npz") as la, np.load(b / "logs.npz") as lb:
        for name in sorted(set(la.files) | set(lb.files)):
            if name not in la.files or name not in lb.files:
                rows.append((name, "only in " + ("baseline" if name in la.files else "this")))
                continue
            x, y = la[name], lb[name]
            if x.shape != y.shape:
                rows.append((name, f"shapes {x.shape} vs {y.shape}"))
                continue
            if np.array_equal(x, y, equal_nan=True):
                rows.append((name, "identical"))
                continue
            x, y = x.reshape(len(x), -1), y.reshape(len(y), -1)
            names = labels.get(name, {}).get("labels") or [str(j) for j in range(x.shape[1])]
            if len(names) != x.shape[1]:
                names = [str(j) for j in range(x.shape[1])]
            differ = [j for j in range(x.shape[1]) if not np.array_equal(x[:, j], y[:, j], True)]
            timing = [names[j] for j in differ if _is_timing(names[j])]
            others = [j for j in differ if not _is_timing(names[j])]
            if not others:
                rows.append((name, f"identical apart from timing columns {timing}"))
                continue
            worst = 0.0
            for j in others:
                scale = max(float(np.nanmax(np.abs(x[:, j]))), 1e-300)
                worst = max(worst, float(np.nanmax(np.abs(x[:, j] - y[:, j]))) / scale)
            rows.append((name, f"max rel diff {worst:.2e} in {[names[j] for j in others]}"))
    return rows


# ----------------------------------------------------------------------------- parent side
def _child_main(argv) -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--child", choices=("timed", "profile", "floor"), required=True)
    parser.add_argument("--duration", type=float, required=True)
    parser.add_argument("--child-result", required=True)
    parser.add_argument("--child-out")
    parser.add_argument("--child-set", action="append", default=[])
    args = parser.parse_args(argv)
    result = _child(args.child, args.duration, args.child_out, args.child_set)
    Path(args.child_result).write_text(json.dumps(result))


def main(argv=None) -> None:
    argv = sys.argv[1:] if argv is None else list(argv)
    if "--child" in argv:
        _child_main(argv)
        return
    import _report

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=3.0, help="simulated s per run")
    parser.add_argument("--rounds", type=int, default=1, help="timed runs of each configuration")
    parser.add_argument(
        "--baseline", help="the Python of another checkout's environment, compared with this one"
    )
    parser.add_argument("--compare-logs", action="store_true", help="compare the logs (3.)")
    parser.add_argument("--compare-duration", type=float, default=3.0, help="simulated s")
    parser.add_argument("--camera", action="store_true", help="also compare a camera-map run")
    parser.add_argument("--no-timing", action="store_true", help="only compare the logs")
    args, report = _report.parse(parser, __file__, argv)
    if args.rounds < 1:
        parser.error(f"--rounds: got {args.rounds}; allowed: an integer >= 1")
    pythons = {"this": sys.executable}
    if args.baseline:
        pythons = {"baseline": args.baseline, **pythons}
    d = args.duration
    report.note(f"no camera, first {d:g} s; {os.cpu_count()} cores; load {os.getloadavg()[0]:.2f}")
    if not args.no_timing:
        _timing(report, pythons, d, args.rounds)
    if args.compare_logs:
        _logs(report, pythons, args.compare_duration, args.camera)
    report.note(f"load at the end {os.getloadavg()[0]:.2f}")
    report.finish()


def _checkout(root: str) -> str:
    """A checkout named by its folder and git revision (with ``+ local changes`` if any)."""
    import _report  # beside this file (the children run without it)

    state = _report.code_state(root=Path(root))
    if state["commit"] is None:
        return f"{root} (not a git checkout)"
    changed = " + local changes" if state["changed"] else ""
    return f"{root} (git revision {state['commit']}{changed})"


def _timing(report, pythons: dict, d: float, rounds: int) -> None:
    runs = defaultdict(list)
    profiles = {}
    for k in range(rounds):
        for label, python in pythons.items():
            runs[label].append(_spawn(python, "timed", d, extra=_NO_CAMERA)["sim_cpu_per_s"])
            runs[f"{label} floor"].append(
                _spawn(python, "floor", d, extra=_NO_CAMERA)["sim_cpu_per_s"]
            )
            if k == 0:
                profiles[label] = _spawn(python, "profile", d, extra=_NO_CAMERA)
    report.note("code: " + ", ".join(f"{x} {_checkout(profiles[x]['hapticnav'])}" for x in pythons))
    table = report.table(
        [("configuration", 16), "cpu s/s", ("range", 12), "vs floor"],
        title=f"simulation CPU s per simulated s ({rounds} round(s), medians)",
    )
    above = {}
    for label in pythons:
        floor = statistics.median(runs[f"{label} floor"])
        above[label] = (
            statistics.median(runs[label]) - floor,
            statistics.median(runs[label]) / floor,
        )
        for row in (label, f"{label} floor"):
            values = runs[row]
            median = statistics.median(values)
            spread = f"{min(values):.2f}-{max(values):.2f}"
            table.add(row, f"{median:.3f}", spread, f"{median / floor:.2f}x")
    report.note(
        "over the floor (what the Python blocks' update bodies cost), CPU s per simulated s: "
        + ", ".join(f"{x} {a:.3f} ({r:.2f}x the floor)" for x, (a, r) in above.items())
        + (
            f"; this / baseline {above['this'][0] / above['baseline'][0]:.2f}"
            if "baseline" in above and above["baseline"][0] > 0
            else ""
        )
    )
    labels = list(pythons)
    columns = [("block", 40)]
    for label in labels:
        columns += [f"{label} calls/s", "us/call", "s/s"]
    table = report.table(
        columns,
        title="per block, one instrumented run each: calls per simulated s, CPU us per call, "
        "CPU s per simulated s (exclusive)",
    )
    names = sorted(
        {n for p in profiles.values() for n in p["seconds"]},
        key=lambda n: -max(p["seconds"].get(n, 0.0) for p in profiles.values()),
    )
    totals = dict.fromkeys(labels, 0.0)
    for name in names:
        cells = []
        for label in labels:
            s = profiles[label]["seconds"].get(name, 0.0)
            n = profiles[label]["calls"].get(name, 0)
            totals[label] += s / d
            cells += [f"{n / d:.0f}", f"{1e6 * s / n:.1f}" if n else "-", f"{s / d:.3f}"]
        table.add(name, *cells)
    table.add("all blocks", *[c for x in labels for c in ("", "", f"{totals[x]:.3f}")])
    table.add(
        "instrumented simulation",
        *[c for x in labels for c in ("", "", f"{profiles[x]['sim_cpu_per_s']:.3f}")],
    )


def _logs(report, pythons: dict, d: float, camera: bool) -> None:
    if len(pythons) < 2:
        report.note("--compare-logs needs --baseline")
        return
    cases = [("ground truth map", _NO_CAMERA)]
    if camera:
        cases.append(("camera map", []))
    with tempfile.TemporaryDirectory() as tmp:
        for case, extra in cases:
            folders = {}
            for label, python in pythons.items():
                folders[label] = Path(tmp) / f"{label}-{case.replace(' ', '_')}"
                _spawn(python, "timed", d, out_dir=folders[label], extra=extra)
            rows = compare_logs(folders["baseline"], folders["this"])
            same = sum(verdict.startswith("identical") for _, verdict in rows)
            table = report.table(
                [("signal", 36), ("verdict", 40)],
                title=f"logs of a {d:g} s run, {case}: {same} of {len(rows)} signals identical "
                "(the others listed)",
            )
            for name, verdict in rows:
                if verdict != "identical":
                    table.add(name, verdict)
            if not any(v != "identical" for _, v in rows):
                table.add("(every signal)", "identical")


if __name__ == "__main__":
    main()
