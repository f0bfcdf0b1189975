"""A run: build the diagram of a scenario, simulate it, and write the run folder.

The run folder holds:

- ``scenario.yaml``: the resolved scenario (``yaml_dump_typed``), written before simulating;
- ``logs.npz``: every logged signal, readable with plain numpy: for a signal ``name``
  (``subsystem.port``), ``name`` is a ``(N, size)`` array and ``name.time`` its ``(N,)`` sample
  times in s;
- ``signals.json``: for each signal its column labels and unit;
- ``metrics.json``: the run's figures (see :func:`compute_metrics`), with ``status``
  ("completed" or "failed") and, after a failure, ``stopped_at_s`` and ``error``;
- ``*.png``: plots (``forcefield.png``: the paper's Fig. 8; ``map.png``: Fig. 6, the
  perception's map);
- ``map.npz`` (``map_source: perception``): the final map and the map at the end of the
  inspection period (:class:`hapticnav.analysis.perception.MapSnapshot`);
- ``meshcat.html``: the Meshcat recording as one standalone page (``viewer.record``).

A run that fails midway (an exception or a NaN in the vehicle state) writes what it logged so far,
marks ``metrics.json`` as failed and re-raises :class:`RunFailed` naming the time it stopped at.
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import EventStatus

from hapticnav.analysis.odometry import odometry_metrics, write_tum_trajectories
from hapticnav.analysis.perception import MapSnapshot
from hapticnav.config.scenario import Scenario, dump_scenario
from hapticnav.diagram.builder import BuiltDiagram, build_diagram
from hapticnav.plots.forcefield import map_of_run, write_forcefield_plot
from hapticnav.plots.odometry import write_odometry_plot
from hapticnav.plots.run import write_plots, write_teleoperation_plots
from hapticnav.viz.recording import RunViewer


class RunFailed(RuntimeError):
    """A simulation stopped before its end; what it had logged is written."""


@dataclass
class RunResult:
    """What :func:`run` returns."""

    out_dir: Path
    metrics: dict
    logs: dict[str, np.ndarray]


def collect_logs(built: BuiltDiagram, root_context) -> dict[str, np.ndarray]:
    """All logged signals as ``{name: (N, size) array, name + '.time': (N,) array}``."""
    logs = {}
    for s in built.signals:
        log = s.logger.FindLog(root_context)
        logs[s.name] = np.asarray(log.data()).T.copy()
        logs[s.name + ".time"] = np.asarray(log.sample_times()).copy()
    return logs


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
      centre at the end), ``tank_min_J`` / ``tank_floor_J`` (the supervisor's tank energy minimum
      and its floor epsilon), ``max_repulsive_force_N``, ``max_feedback_force_N``; the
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
        err = np.linalg.norm(state[:n, 4:7] - ref[:n], axis=1)
        metrics["tracking_rms_m"] = float(np.sqrt(np.mean(err**2)))
        metrics["tracking_max_m"] = float(err.max())
    if scenario is not None and state is not None and len(state) and scenario.target.enabled:
        if "virtual_slave.x_v" in logs:
            target = np.asarray(scenario.target.position_m)
            metrics["final_target_distance_m"] = float(np.linalg.norm(state[-1, 4:7] - target))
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
    """A one-line progress bar on stderr (no dependency)."""

    def __init__(self, total_s: float, enabled: bool):
        self.total = total_s
        self.enabled = enabled
        self.start = time.perf_counter()

    def update(self, t: float) -> None:
        if not self.enabled:
            return
        frac = min(t / self.total, 1.0) if self.total > 0 else 1.0
        wall = time.perf_counter() - self.start
        rtf = t / wall if wall > 0 else 0.0
        bar = "#" * int(30 * frac)
        sys.stderr.write(f"\r[{bar:<30}] {t:7.2f}/{self.total:.2f} s  x{rtf:5.2f} real time")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")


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


def run(
    scenario: Scenario,
    *,
    out_dir: str | Path,
    progress: bool = True,
    chunk_s: float = 1.0,
    meshcat=None,
    realtime_rate: float = 0.0,
) -> RunResult:
    """Builds and simulates ``scenario`` for ``scenario.duration_s``, writing ``out_dir``.

    ``meshcat``: a ``pydrake.geometry.Meshcat`` to draw in live (else one is created when
    ``scenario.viewer.record``: the run is recorded into ``meshcat.html``). ``realtime_rate``:
    the simulator's target real-time rate (0: as fast as possible; 1: real time).

    Raises:
        RunFailed: the simulation stopped early; ``out_dir`` holds what was logged until then.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "scenario.yaml").write_text(dump_scenario(scenario))

    viewer = RunViewer(scenario.viewer, meshcat=meshcat)
    built = build_diagram(scenario, meshcat=viewer.meshcat)
    simulator = Simulator(built.diagram)
    simulator.set_monitor(nan_monitor(built))
    simulator.set_target_realtime_rate(realtime_rate)
    viewer.start()
    simulator.Initialize()
    context = simulator.get_context()
    bar = _Progress(scenario.duration_s, progress)
    snapshot = MapSnapshot(built)  # map_source perception: the map at the end of inspection
    start = time.perf_counter()
    error = None
    t = 0.0
    try:
        while t < scenario.duration_s - 1e-12:
            t = snapshot.clip(t, min(t + chunk_s, scenario.duration_s))
            simulator.AdvanceTo(t)
            snapshot.take(context)
            bar.update(context.get_time())
    except Exception as e:  # noqa: BLE001 - any failure is reported with where it stopped
        error = f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"
    finally:
        bar.close()
    wall = time.perf_counter() - start
    reached = context.get_time()
    result = write_run_folder(
        out, built, context, wall_time_s=wall, error=error, viewer=viewer, snapshot=snapshot
    )
    if error is not None:
        raise RunFailed(f"simulation stopped at t = {reached:.3f} s: {error}; logs in {out}")
    return result


def write_run_folder(
    out: Path,
    built: BuiltDiagram,
    context,
    *,
    wall_time_s: float,
    error: str | None = None,
    viewer: RunViewer | None = None,
    snapshot: MapSnapshot | None = None,
    extra: dict | None = None,
) -> RunResult:
    """Writes the run folder of a simulation that reached ``context`` (logs, metrics, TUM
    trajectories, maps, recording, plots; ``scenario.yaml`` is written before simulating).

    ``error``: why it stopped early (``status: failed``), None when it completed; ``extra``:
    more figures for ``metrics.json`` (e.g. a live session's real-time lag).
    """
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
    if viewer is not None and viewer.save(out) is not None:
        metrics["meshcat_html_write_s"] = viewer.seconds
    metrics.update(extra or {})
    metrics["status"] = "completed" if error is None else "failed"
    if error is not None:
        metrics["stopped_at_s"] = reached
        metrics["error"] = error
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2, sort_keys=True) + "\n")
    if scenario.logging.plots:
        write_plots(out, logs, scenario)
        write_teleoperation_plots(out, logs)
        write_odometry_plot(out, logs)  # Fig. 2 style: path, x/y/z vs time, error
        snapshot.write_plot(out, context)
        write_forcefield_plot(out, logs, scenario, map_of_run(built, context))  # Fig. 8
    return RunResult(out_dir=out, metrics=metrics, logs=logs)
