"""A run: build the diagram of a scenario, simulate it, and write the run folder.

The run folder holds:

- ``scenario.yaml``: the resolved scenario (``yaml_dump_typed``), written before simulating;
- ``logs.npz``: every logged signal, readable with plain numpy: for a signal ``name``
  (``subsystem.port``), ``name`` is a ``(N, size)`` array and ``name.time`` its ``(N,)`` sample
  times in s;
- ``signals.json``: for each signal its column labels and unit;
- ``metrics.json``: the run's figures (see :func:`compute_metrics`), with ``status``:
  "completed"; "failed" (an exception, or a health monitor: camera, visual odometry, EKF);
  "diverged" (the divergence monitor: a non-finite value, the vehicle or its reference outside
  the room, a tracking error beyond its bound); "interrupted" (SIGINT, SIGTERM or SIGHUP).
  Unless completed, ``stopped_at_s``, ``error`` (the cause in one line) and, after a monitor,
  ``monitor`` (its name). ``faults``: the injected faults with their times, each with ``acted``
  (whether it started before the run ended) and ``acted_s`` (how long it acted); ``monitors``:
  the health monitors that watched the run;
- ``*.png``: plots (``forcefield.png``: the paper's Fig. 8; ``map.png``: Fig. 6, the
  perception's map);
- ``map.npz`` (``map_source: perception``): the final map and the map at the end of the
  inspection period (:class:`hapticnav.simulation.snapshot.MapSnapshot`);
- ``meshcat.html``: the Meshcat recording as one standalone page (``viewer.record``);
- ``camera/`` (``logging.camera_images``): every camera image, JPEG, named by its capture time
  in ns (:mod:`hapticnav.export.images`; ``camera_images`` in ``metrics.json``: how many).
- ``.hapticnav-run.json``: the marker of a run folder (:mod:`hapticnav.simulation.folder`).

A run that stops early (an exception, a health monitor, a signal) writes the same files with
what it logged so far, then raises :class:`RunFailed` (failed or diverged) or
:class:`RunInterrupted`, naming the time it stopped at. The run folder must be empty or absent,
or (``overwrite=True``) hold only an earlier run's files, which are removed first: a run never
mixes its files with another's, and never removes a file no run wrote
(:func:`~hapticnav.simulation.folder.prepare_run_folder`).
"""

from __future__ import annotations

import json
import math
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorStatus
from pydrake.systems.framework import EventStatus

from hapticnav.analysis.logs import LabelledLogs, signal_labels
from hapticnav.analysis.odometry import odometry_metrics, write_tum_trajectories
from hapticnav.analysis.outcome import target_reached
from hapticnav.common.errors import one_line
from hapticnav.common.labels import STATE_LABELS, XYZ, column_index
from hapticnav.common.worker import wait_policy
from hapticnav.config.scenario import Scenario, dump_scenario
from hapticnav.diagram.builder import BuiltDiagram, build_diagram
from hapticnav.plots.forcefield import map_of_run, write_forcefield_plot
from hapticnav.plots.odometry import write_odometry_plot
from hapticnav.plots.run import write_plots, write_teleoperation_plots
from hapticnav.simulation.folder import prepare_run_folder
from hapticnav.simulation.snapshot import MapSnapshot
from hapticnav.viz.recording import RunViewer


class RunFailed(RuntimeError):
    """A simulation stopped before its end (failed or diverged); what it had logged is
    written. ``status``: "failed" or "diverged"."""

    def __init__(self, message: str, status: str = "failed"):
        super().__init__(message)
        self.status = status


class RunInterrupted(RuntimeError):
    """A signal of :data:`STOP_SIGNALS` stopped the run; what it had logged is written.
    ``signum``: the signal (the CLI exits with ``128 + signum``: 130 SIGINT, 143 SIGTERM,
    129 SIGHUP)."""

    def __init__(self, message: str, signum: int):
        super().__init__(message)
        self.signum = signum


#: The signals that stop a run, which then writes what it logged: Ctrl-C (SIGINT), SIGTERM
#: and SIGHUP (the terminal was closed).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class _Signals:
    """While a run simulates: the :data:`STOP_SIGNALS` set a flag (the loop stops at the next
    step of the simulation; nothing is raised inside the simulator), the handlers before it
    are restored after."""

    def __init__(self):
        self.signum: int | None = None
        self._old = {}

    def __enter__(self):
        if threading_is_main():
            for sig in STOP_SIGNALS:
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame):
        self.signum = signum

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)
        return False


def threading_is_main() -> bool:
    """Signal handlers can only be set from the main thread (not on a Dask worker thread)."""
    return threading.current_thread() is threading.main_thread()


@dataclass
class RunOutcome:
    """How a simulation ended (``metrics.json``'s ``status``, ``error`` and ``monitor``)."""

    # "completed", "failed", "diverged" or "interrupted".
    status: str = "completed"
    # Why it stopped early, in one line.
    error: str | None = None
    # The health monitor that stopped it.
    monitor: str | None = None

    @classmethod
    def stopped_by(cls, built: BuiltDiagram, result) -> RunOutcome:
        """A termination ``result`` (a ``SimulatorStatus``): the kind of the health monitor
        that asked for it (``built.health``), else "failed"."""
        name = result.system().get_name() if result.system() is not None else ""
        error = result.message() or f"{name} ended the run"
        return cls(built.health.get(name, "failed"), error, name)

    @classmethod
    def raised(cls, error: Exception) -> RunOutcome:
        """An exception that stopped the simulation: "failed", with its message in one line
        and its cause (a worker's failure: the exception raised in the worker)."""
        return cls("failed", one_line(error))


@dataclass
class RunResult:
    """What :func:`run` returns."""

    out_dir: Path
    metrics: dict
    logs: dict[str, np.ndarray]
    # Column labels of each logged signal (as in the run's signals.json).
    labels: dict[str, list[str]] = field(default_factory=dict)

    def columns(self, signal_name: str, *names: str) -> np.ndarray:
        """The columns ``names`` of the logged ``signal_name`` (by label, not by number)."""
        return LabelledLogs(self.logs, self.labels).columns(signal_name, *names)


def collect_logs(built: BuiltDiagram, root_context) -> dict[str, np.ndarray]:
    """All logged signals as ``{name: (N, size) array, name + '.time': (N,) array}``."""
    logs = {}
    for s in built.signals:
        log = s.logger.FindLog(root_context)
        logs[s.name] = np.asarray(log.data()).T.copy()
        logs[s.name + ".time"] = np.asarray(log.sample_times()).copy()
    return logs


def simulate_logs(scenario: Scenario) -> tuple[BuiltDiagram, dict[str, np.ndarray]]:
    """Builds ``scenario``'s diagram, simulates its ``duration_s`` and returns ``(built,
    logs)`` (:func:`collect_logs`): the bare simulation, with no run folder, metrics or stop
    handling (:func:`run` does those)."""
    built = build_diagram(scenario)
    simulator = Simulator(built.diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    simulator.Initialize()
    simulator.AdvanceTo(scenario.duration_s)
    return built, collect_logs(built, simulator.get_context())


def compute_metrics(
    logs: dict[str, np.ndarray],
    *,
    duration_s: float,
    wall_time_s: float,
    scenario: Scenario | None = None,
) -> dict:
    """Figures of a run from its logs.

    - ``duration_s``: simulated time reached, s; ``wall_time_s``; ``real_time_factor``
      (simulated s per wall s).
    - ``min_clearance_m``: minimum signed distance between the vehicle's collision box and any
      obstacle or wall (SceneGraph; the floor is excluded — the vehicle takes off from and lands
      on it); ``collisions``: number of clearance updates (100 Hz by default) with penetration.
    - ``tracking_rms_m`` / ``tracking_max_m``: RMS and maximum of ``|p_WB - x_desired|`` over
      the logged samples (x_desired: the scripted reference or the virtual slave's x_v).
    - teleoperation runs: ``final_target_distance_m`` (vehicle centre to the target plate's
      centre at the end), ``target_reached`` (that distance within
      :data:`~hapticnav.analysis.outcome.STOP_TOLERANCE_M` of the vision force's safety
      distance: the task done, which a ``completed`` status does not say), ``tank_min_J`` /
      ``tank_floor_J`` (the supervisor's tank energy minimum and its floor epsilon),
      ``max_repulsive_force_N``, ``max_feedback_force_N``; the
      supervisor's ``min_tank_energy_J``, ``energy_balance_error_J`` and
      ``supervisor_active_fraction`` (:func:`hapticnav.energy.metrics.supervisor_metrics`).
    """
    metrics = {
        "duration_s": float(duration_s),
        "wall_time_s": float(wall_time_s),
        "real_time_factor": float(duration_s / wall_time_s) if wall_time_s > 0 else math.inf,
    }
    clearance = logs.get("clearance_monitor.clearance")
    if clearance is not None and len(clearance):
        metrics["min_clearance_m"] = float(clearance[:, 1].min())
        metrics["collisions"] = int(clearance[-1, 2])
    state = logs.get("plant.vehicle_state")
    ref = logs.get("reference.x_desired", logs.get("virtual_slave.x_v"))
    if state is not None and ref is not None and len(state) and len(ref):
        n = min(len(state), len(ref))
        err = np.linalg.norm(state[:n, column_index(STATE_LABELS, *XYZ)] - ref[:n], axis=1)
        metrics["tracking_rms_m"] = float(np.sqrt(np.mean(err**2)))
        metrics["tracking_max_m"] = float(err.max())
    if scenario is not None and state is not None and len(state) and scenario.target.enabled:
        if "virtual_slave.x_v" in logs:
            target = np.asarray(scenario.target.position_m)
            p_end = state[-1, column_index(STATE_LABELS, *XYZ)]
            metrics["final_target_distance_m"] = float(np.linalg.norm(p_end - target))
            metrics["target_reached"] = target_reached(
                metrics["final_target_distance_m"], scenario.vision_force.safety_distance_m
            )
    tank = logs.get("passivity_supervisor.tank_energy")
    if tank is not None and len(tank):
        metrics["tank_min_J"] = float(tank.min())
        if scenario is not None:
            metrics["tank_floor_J"] = float(scenario.passivity.min_energy_J)
    # min_tank_energy_J, energy_balance_error_J, supervisor_active_fraction (+ master tank).
    from hapticnav.energy.metrics import supervisor_metrics

    metrics.update(supervisor_metrics(logs, scenario.passivity if scenario is not None else None))
    for key, name in (
        ("vision_force.F_repulsive", "max_repulsive_force_N"),
        ("master_controller.f_f", "max_feedback_force_N"),
    ):
        if key in logs and len(logs[key]):
            metrics[name] = float(np.linalg.norm(logs[key], axis=1).max())
    return metrics


def write_logs(out_dir: Path, built: BuiltDiagram, logs: dict[str, np.ndarray]) -> None:
    """Writes ``logs.npz`` and ``signals.json``."""
    np.savez_compressed(out_dir / "logs.npz", **logs)
    meta = {s.name: {"labels": s.labels, "unit": s.unit} for s in built.signals}
    (out_dir / "signals.json").write_text(json.dumps(meta, indent=2) + "\n")


class _Progress:
    """The run's progress on ``stream`` (default stderr; no dependency).

    On a terminal: a one-line bar redrawn in place (carriage return) at most every
    ``period_s`` of simulated time. Elsewhere (a pipe, a file, a notebook): no carriage
    returns, a plain line each time another tenth of the duration is reached, and one at the
    end, so a log holds at most 11 progress lines per run.
    """

    def __init__(
        self, total_s: float, enabled: bool, period_s: float = 1.0, stream: TextIO | None = None
    ):
        self.total = total_s
        self.enabled = enabled
        self.period = period_s
        self.stream = stream if stream is not None else sys.stderr
        isatty = getattr(self.stream, "isatty", None)
        self.terminal = bool(isatty and isatty())
        self.start = time.perf_counter()
        self._next_draw = 0.0  # terminal: simulated time of the next redraw
        self._tenths = -1  # elsewhere: tenths of the duration already reported
        self._last_t: float | None = None  # elsewhere: time of the last line written

    def _fraction(self, t: float) -> float:
        return min(t / self.total, 1.0) if self.total > 0 else 1.0

    def _rtf(self, t: float) -> float:
        wall = time.perf_counter() - self.start
        return t / wall if wall > 0 else 0.0

    def update(self, t: float) -> None:
        if not self.enabled:
            return
        frac = self._fraction(t)
        if self.terminal:
            if t < self._next_draw and frac < 1.0:
                return
            self._next_draw = t + self.period
            bar = "#" * int(30 * frac)
            self._write(
                f"\r[{bar:<30}] {t:7.2f}/{self.total:.2f} s  x{self._rtf(t):5.2f} real time"
            )
            return
        tenths = math.floor(frac * 10 + 1e-9)
        if tenths > self._tenths:
            self._tenths = tenths
            self._line(t)

    def _line(self, t: float) -> None:
        self._last_t = t
        self._write(
            f"progress: {100 * self._fraction(t):3.0f} % t = {t:.2f}/{self.total:.2f} s "
            f"x{self._rtf(t):.2f} real time\n"
        )

    def close(self, t: float | None = None) -> None:
        """Ends the bar (terminal) or writes the line of ``t`` if not written yet."""
        if not self.enabled:
            return
        if self.terminal:
            self._write("\n")
        elif t is not None and self._last_t != t:
            self._line(t)

    def _write(self, text: str) -> None:
        # A closed terminal (SIGHUP) fails every write: the run goes on without its progress.
        try:
            self.stream.write(text)
            self.stream.flush()
        except OSError:
            self.enabled = False


def nan_monitor(built: BuiltDiagram):
    """A ``Simulator`` monitor that fails the run when the vehicle's state is not finite."""
    plant = built.quadrotor.plant
    diagram = built.diagram

    cache = [None, None]  # the simulator's root context and the plant's (called every step)

    def monitor(root_context):
        if cache[0] is not root_context:
            cache[:] = [root_context, plant.GetMyContextFromRoot(root_context)]
        plant_context = cache[1]
        # The sum of the state is finite if and only if every entry is (any NaN or inf
        # propagates; finite entries this large do not occur in a vehicle's state).
        if not math.isfinite(plant.GetPositionsAndVelocities(plant_context).sum()):
            return EventStatus.Failed(diagram, "vehicle state is not finite (NaN or inf)")
        return EventStatus.DidNothing()

    return monitor


#: Longest stretch of simulated time between two looks at a pending stop signal, s.
SIGNAL_CHECK_S = 0.1


def run(
    scenario: Scenario,
    *,
    out_dir: str | Path,
    progress: bool = True,
    chunk_s: float = 1.0,
    meshcat=None,
    realtime_rate: float | None = None,
    overwrite: bool = False,
) -> RunResult:
    """Builds and simulates ``scenario`` for ``scenario.duration_s``, writing ``out_dir``.

    ``meshcat``: a ``pydrake.geometry.Meshcat`` to draw in live (else one is created when
    ``scenario.viewer.record``: the run is recorded into ``meshcat.html``). ``realtime_rate``:
    the simulator's target real-time rate (0: as fast as possible; 1: real time; default:
    ``scenario.simulator.target_realtime_rate``). The simulator is configured by
    ``scenario.simulator`` (Drake's ``SimulatorConfig``, ``ApplySimulatorConfig``).
    ``out_dir`` must be absent or empty, or hold only an earlier run's files (removed first
    with ``overwrite``; :func:`~hapticnav.simulation.folder.prepare_run_folder`).

    The :data:`STOP_SIGNALS` (from the main thread) stop the simulation within
    :data:`SIGNAL_CHECK_S` of simulated time, or, while it waits on a worker process, within
    :data:`hapticnav.common.worker.POLL_S` of wall time; the run then writes what it logged
    and raises :class:`RunInterrupted`. A worker that does not answer within
    ``scenario.health.worker_deadline_s`` fails the run, naming it.

    Raises:
        ConfigError: ``out_dir`` is unusable or used (see :func:`prepare_run_folder`).
        RunFailed: the simulation stopped early (an exception: "failed"; a health monitor:
            its kind); ``out_dir`` holds what was logged until then.
        RunInterrupted: a signal stopped it; ``out_dir`` holds what was logged until then.
    """
    out = prepare_run_folder(out_dir, overwrite=overwrite)
    (out / "scenario.yaml").write_text(dump_scenario(scenario))
    with _Signals() as signals, worker_waits(scenario, signals):
        return _run(scenario, out, progress, chunk_s, meshcat, realtime_rate, signals)


def worker_waits(scenario: Scenario, signals: _Signals):
    """The :func:`hapticnav.common.worker.wait_policy` of a run: every wait on a worker
    process lasts at most ``scenario.health.worker_deadline_s`` and a pending SIGINT / SIGTERM
    stops it (within :data:`hapticnav.common.worker.POLL_S`)."""
    return wait_policy(scenario.health.worker_deadline_s, lambda: signals.signum is not None)


def _run(scenario, out, progress, chunk_s, meshcat, realtime_rate, signals) -> RunResult:
    viewer = RunViewer(scenario.viewer, meshcat=meshcat)
    built = build_diagram(scenario, meshcat=viewer.meshcat)
    simulator = Simulator(built.diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    if realtime_rate is not None:
        simulator.set_target_realtime_rate(realtime_rate)
    viewer.start()
    context = simulator.get_context()
    bar = _Progress(scenario.duration_s, progress, period_s=chunk_s)
    start = time.perf_counter()
    outcome = RunOutcome()
    snapshot = None
    try:
        simulator.Initialize()
        wait_for_workers(built.diagram, context)
        snapshot = MapSnapshot(built)  # map_source perception: the map at the end of inspection
        t = 0.0
        step = min(chunk_s, SIGNAL_CHECK_S)
        while t < scenario.duration_s - 1e-12 and signals.signum is None:
            # The next whole multiple of the step (no drift of summed steps), or the end.
            k = math.floor(t / step + 1e-9) + 1
            t = snapshot.clip(t, min(k * step, scenario.duration_s))
            result = simulator.AdvanceTo(t)
            snapshot.take(context)
            bar.update(context.get_time())
            reason = result.reason()
            if reason == SimulatorStatus.ReturnReason.kReachedTerminationCondition:
                outcome = RunOutcome.stopped_by(built, result)
                break
            t = context.get_time()
    except Exception as e:  # noqa: BLE001 - any failure is reported with where it stopped
        # A signal that stopped a wait on a worker (WaitStopped), or killed a worker with the
        # rest of the process group, is an interruption, not a failure.
        outcome = RunOutcome.raised(e)
    finally:
        bar.close(context.get_time())
        stop_workers(built.diagram, context)
    if signals.signum is not None:
        outcome = RunOutcome("interrupted", f"interrupted by {signal.Signals(signals.signum).name}")
    if snapshot is None:
        snapshot = MapSnapshot(built)
    wall = time.perf_counter() - start
    reached = context.get_time()
    result = write_run_folder(
        out, built, context, wall_time_s=wall, outcome=outcome, viewer=viewer, snapshot=snapshot
    )
    where = f"simulation stopped at t = {reached:.3f} s"
    if outcome.status == "interrupted":
        raise RunInterrupted(f"{where}: {outcome.error}; logs in {out}", signals.signum)
    if outcome.status != "completed":
        raise RunFailed(
            f"{where}: {outcome.status}: {outcome.error}; logs in {out}", outcome.status
        )
    return result


def wait_for_workers(diagram, context) -> None:
    """Waits until the worker processes of ``diagram``'s blocks are ready (each top-level
    system with a ``wait_for_workers(context)`` method); call it after ``Simulator.Initialize``,
    which starts them."""
    for system in diagram.GetSystems():
        wait = getattr(system, "wait_for_workers", None)
        if wait is not None:
            wait(system.GetMyContextFromRoot(context))


def stop_workers(diagram, context) -> None:
    """Ends the worker processes of ``diagram``'s blocks (the background camera's render, the
    background perception): each top-level system with a ``stop_workers(context)`` method."""
    for system in diagram.GetSystems():
        stop = getattr(system, "stop_workers", None)
        if stop is not None:
            stop(system.GetMyContextFromRoot(context))


def write_run_folder(
    out: Path,
    built: BuiltDiagram,
    context,
    *,
    wall_time_s: float,
    outcome: RunOutcome | None = None,
    viewer: RunViewer | None = None,
    snapshot: MapSnapshot | None = None,
    extra: dict | None = None,
) -> RunResult:
    """Writes the run folder of a simulation that reached ``context`` (logs, metrics, TUM
    trajectories, maps, recording, plots; ``scenario.yaml`` is written before simulating).

    ``outcome``: how it ended (default: completed); ``extra``: more figures for
    ``metrics.json`` (e.g. a live session's real-time lag). Every run writes the same files,
    whatever its status; the logs and ``metrics.json`` first, so the verdict is on disk even if
    the recording or a plot fails, or a second signal stops their writing.
    """
    outcome = outcome or RunOutcome()
    status = outcome.status
    scenario = built.scenario
    snapshot = snapshot if snapshot is not None else MapSnapshot(built)
    reached = context.get_time()
    logs = collect_logs(built, context)
    write_logs(out, built, logs)
    metrics = compute_metrics(logs, duration_s=reached, wall_time_s=wall_time_s, scenario=scenario)
    # Odometry: TUM trajectories (truth, estimate), ATE and final error, VO (re)initialisations.
    write_tum_trajectories(out, logs)
    metrics.update(odometry_metrics(logs))
    metrics.update(snapshot.metrics(logs, context))
    snapshot.write_maps(out, context)  # map.npz: the final and the inspection-end maps
    if built.diagram.HasSubsystemNamed("camera_recorder"):  # logging.camera_images: camera/
        recorder = built.diagram.GetSubsystemByName("camera_recorder")
        recorder.write(out)
        metrics["camera_images"] = len(recorder.frames)
    metrics.update(extra or {})
    # Each fault with whether it acted before the run ended (a fault after the end is listed,
    # marked acted: false, never as if it had acted).
    metrics["faults"] = [f.record(reached) for f in scenario.faults]
    metrics["monitors"] = sorted(built.health)  # the health monitors that watched the run
    metrics["status"] = status
    if status != "completed":
        metrics["stopped_at_s"] = reached
        metrics["error"] = outcome.error
        if outcome.monitor:
            metrics["monitor"] = outcome.monitor
    _write_metrics(out, metrics)
    if viewer is not None and viewer.save(out) is not None:
        metrics["meshcat_html_write_s"] = viewer.seconds
        _write_metrics(out, metrics)
    if scenario.logging.plots:
        write_plots(out, logs, scenario)
        write_teleoperation_plots(out, logs)
        write_odometry_plot(out, logs)  # Fig. 2 style: path, x/y/z vs time, error
        snapshot.write_plot(out, context)
        write_forcefield_plot(out, logs, scenario, map_of_run(built, context))  # Fig. 8
    return RunResult(out_dir=out, metrics=metrics, logs=logs, labels=signal_labels(built.signals))


def faults_not_acted(metrics: dict) -> list[str]:
    """One line per fault of ``metrics["faults"]`` that never acted (it starts at or after the
    run's end), for the run's report."""
    end = metrics.get("stopped_at_s", metrics.get("duration_s"))
    lines = []
    for i, f in enumerate(metrics.get("faults", [])):
        if not f.get("acted", True):
            lines.append(
                f"faults[{i}] {f['kind']} ({f['t_start_s']:g}-{f['t_end_s']:g} s): never acted "
                f"(the run ended at {end:g} s)"
            )
    return lines


def _write_metrics(out: Path, metrics: dict) -> None:
    text = json.dumps(metrics, indent=2, sort_keys=True, default=float) + "\n"
    tmp = out / "metrics.json.tmp"
    tmp.write_text(text)
    tmp.replace(out / "metrics.json")
