"""A live session: the scenario's diagram with a person in the loop, paced to real time.

:func:`run_live` builds the scenario's diagram with the live input in place of the scripted
``operator`` (the browser) or of the ``master``'s simulated hand and device (a real device), by
the diagram builder's ``master_device_factory``, adds the
page's numbers (:class:`~hapticnav.live.meshcat_panel.LivePanel`), simulates at real time
until the duration or a stop signal (Ctrl-C, SIGTERM, SIGHUP: ``status`` "interrupted", as in
``hapticnav simulate``), and writes the same run folder as ``hapticnav simulate`` (the same
rules for a used one: :func:`~hapticnav.simulation.folder.prepare_run_folder`) plus the
session's own figures in ``metrics.json``:

- ``realtime_lag_max_s``: how far the simulation fell behind the wall clock at worst, s;
- ``realtime_warnings``, ``paced_real_time_factor`` (simulated s per wall s while paced);
- ``input``: ``keyboard``, ``gamepad``, ``udp:PORT``, ``lcm`` or ``lcm:URL``;
- with a device, ``passivity.master_side`` is turned off (said on the console, and
  ``scenario.yaml`` holds the scenario as run): the master-side tank needs the simulated
  handle's dynamics and the hand's force;
- ``watchdog_trips``: hands off because the device fell silent for 0.5 s, or because no page
  was connected any more (browser input);
- with a device: the link's counters as ``link_<counter>`` (see
  :data:`~hapticnav.live.protocol.LINK_STATUS_LABELS`); the round trip itself is measured by
  the device from the echoed sequence numbers (``docs/device-bridge.md``).
"""

from __future__ import annotations

import dataclasses
import math
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorStatus
from pydrake.systems.framework import EventStatus

from hapticnav.common.errors import ConfigError
from hapticnav.common.worker import WaitStopped, wait_policy
from hapticnav.config.scenario import Scenario, dump_scenario
from hapticnav.diagram.builder import build_diagram
from hapticnav.diagram.signals import XYZ, Signal
from hapticnav.live.device_bridge import DeviceBridge
from hapticnav.live.hand_input import HandInputParams
from hapticnav.live.meshcat_operator import MeshcatOperator
from hapticnav.live.meshcat_panel import LivePanel
from hapticnav.live.protocol import LINK_STATUS_LABELS, LinkParams
from hapticnav.live.realtime import RealtimeMonitor, StopRequest
from hapticnav.simulation.folder import prepare_run_folder
from hapticnav.simulation.run import (
    STOP_SIGNALS,
    RunFailed,
    RunInterrupted,
    RunOutcome,
    RunResult,
    faults_not_acted,
    nan_monitor,
    stop_workers,
    wait_for_workers,
    write_run_folder,
)
from hapticnav.simulation.snapshot import MapSnapshot
from hapticnav.viz.recording import RunViewer

#: ``--input`` values.
INPUT_HELP = (
    "keyboard, gamepad, udp:PORT (PORT an integer 0..65535; 0: any free port) or lcm[:URL] "
    "(an LCM URL, e.g. udpm://239.255.76.67:7667?ttl=0; default: LCM_DEFAULT_URL or that)"
)
#: The inputs that are a device on a transport (the ``device_bridge``), not the page.
DEVICE_KINDS = ("udp", "lcm")


@dataclass
class LiveInput:
    """Who holds the master: ``kind`` ``keyboard``/``gamepad`` (the Meshcat page), ``udp``
    (a device client on ``port``) or ``lcm`` (a device client on the LCM ``url``; None: the
    default URL)."""

    kind: str = "keyboard"
    port: int | None = None
    url: str | None = None

    def __str__(self) -> str:
        if self.kind == "udp":
            return f"udp:{self.port}"
        if self.kind == "lcm" and self.url:
            return f"lcm:{self.url}"
        return self.kind


def parse_input(text: str) -> LiveInput:
    """``--input`` as a :class:`LiveInput`; ``ConfigError`` (one line) when it is not one of
    ``keyboard``, ``gamepad``, ``udp:PORT``, ``lcm[:URL]`` (the URL is checked when the
    bridge opens it: :func:`hapticnav.live.lcm_bridge.open_lcm`)."""
    if text in ("keyboard", "gamepad", "lcm"):
        return LiveInput(kind=text)
    if (text or "").startswith("lcm:") and len(text) > 4:
        return LiveInput(kind="lcm", url=text[4:])
    match = re.fullmatch(r"udp:(\d{1,5})", text or "")
    if match and int(match.group(1)) <= 65535:
        return LiveInput(kind="udp", port=int(match.group(1)))
    raise ConfigError(f"--input: got {text!r}; allowed: {INPUT_HELP}")


def master_device_factory(
    live: LiveInput, *, meshcat, bind: str = "127.0.0.1", udp_socket=None, lcm=None
):
    """The builder's ``master_device_factory`` for ``live``: a ``(scenario) -> System``
    returning the ``device_bridge`` (udp: on ``udp_socket`` if given, else bound to
    ``bind:live.port``; lcm: on the ``DrakeLcm`` ``lcm`` if given, else on ``live.url``),
    ticking at the ``master``'s event rate (where the master reads it), or the
    ``browser_master`` (keyboard, gamepad: the page's hand target and dead-man)."""

    def make(scenario: Scenario):
        device = scenario.haptic_device
        params = LinkParams(
            workspace_radius_m=device.workspace_radius_m, max_force_N=device.max_force_N
        )
        params.validate()
        if live.kind == "lcm":
            from hapticnav.live.lcm_bridge import LcmDeviceBridge

            return LcmDeviceBridge(
                rate_hz=scenario.master.event_rate_hz, lcm=lcm, url=live.url, params=params
            )
        if live.kind == "udp":
            return DeviceBridge(
                rate_hz=scenario.master.event_rate_hz,
                port=live.port,
                bind=bind,
                params=params,
                udp_socket=udp_socket,
            )
        if meshcat is None:
            raise ConfigError(f"--input {live.kind}: needs the Meshcat page (no meshcat given)")
        hand = HandInputParams(input=live.kind, range_m=device.workspace_radius_m)
        hand.validate()
        return MeshcatOperator(meshcat=meshcat, params=hand)

    return make


def scenario_for_input(scenario: Scenario, live: LiveInput) -> tuple[Scenario, str | None]:
    """``scenario`` as a session with ``live`` runs it, and the note saying what changed (None
    when nothing did): with a device, ``passivity.master_side`` is turned off, since the
    master-side tank replicates the simulated handle's step with the hand's force and a real
    device gives neither."""
    if live.kind not in DEVICE_KINDS or not scenario.passivity.master_side:
        return scenario, None
    passivity = dataclasses.replace(scenario.passivity, master_side=False)
    note = (
        "teleop: passivity.master_side off with a device (the master-side tank meters the "
        "feedback's work through the simulated handle and the hand's force, which a real "
        "device does not give); the slave-side supervisor still acts"
    )
    return dataclasses.replace(scenario, passivity=passivity), note


def _port(builder, system_name: str, port_name: str):
    if not builder.HasSubsystemNamed(system_name):
        return None
    system = builder.GetSubsystemByName(system_name)
    return system.GetOutputPort(port_name) if system.HasOutputPort(port_name) else None


def _extend(meshcat, scenario: Scenario):
    """The builder's ``extend`` hook: the page's panel and the live blocks' signals."""

    def extend(builder, signals) -> None:
        if meshcat is not None:
            panel = builder.AddSystem(
                LivePanel(
                    meshcat=meshcat,
                    max_force_N=scenario.master.max_force_N,
                    max_tank_energy_J=max(
                        scenario.passivity.initial_energy_J, scenario.passivity.min_energy_J
                    )
                    * 4.0,
                )
            )
            for input_name, (system, port) in {
                "f_f": ("master", "f_f"),
                "tank_energy": ("passivity_supervisor", "tank_energy"),
                "period": ("browser_master", "period"),
                "link_status": ("device_bridge", "link_status"),
            }.items():
                source = _port(builder, system, port)
                if source is not None:
                    builder.Connect(source, panel.GetInputPort(input_name))
        for system, port, labels, unit in (
            ("device_bridge", "link_status", LINK_STATUS_LABELS, "count, 0/1, s (see labels)"),
            ("device_bridge", "v_m", XYZ, "m/s"),
            ("browser_master", "p_des", XYZ, "m"),
            ("browser_master", "period", ["period"], "1"),
        ):
            source = _port(builder, system, port)
            if source is not None:
                signals.append(Signal(f"{system}.{port}", source, list(labels), unit))

    return extend


def run_live(
    scenario: Scenario,
    *,
    out_dir: str | Path,
    live: LiveInput,
    meshcat=None,
    bind: str = "127.0.0.1",
    duration_s: float | None = None,
    chunk_s: float = 0.05,
    status_period_s: float = 2.0,
    warn_lag_s: float = 0.1,
    out=sys.stdout,
    on_ready=None,
    udp_socket=None,
    lcm=None,
    overwrite: bool = False,
) -> RunResult:
    """Runs ``scenario`` live until ``duration_s`` (None: until a stop signal) and writes
    ``out_dir`` (``overwrite``: replaces an earlier run there, as ``hapticnav simulate``).
    ``meshcat`` serves the page (required for keyboard and gamepad input).
    ``on_ready(built)`` (optional) is called once the diagram is built and initialised (e.g.
    to print the bridge's port). Console lines go to ``out``; the lag warnings to stderr.
    ``udp_socket``: the bound socket of a ``udp`` input (default: bound here); ``lcm``: the
    ``DrakeLcm`` of an ``lcm`` input (default: opened here on ``live.url``).

    Raises:
        ConfigError: a bad input, bind (e.g. the port is in use) or run folder, before
            simulating.
        RunFailed: the simulation stopped on an error; ``out_dir`` holds what was logged.
        RunInterrupted: a stop signal (Ctrl-C, SIGTERM, SIGHUP) ended the session;
            ``out_dir`` holds what was logged.
    """
    if duration_s is not None and not (math.isfinite(duration_s) and duration_s > 0):
        raise ConfigError(f"--duration: got {duration_s!r}; allowed: a number > 0")
    output = prepare_run_folder(out_dir, overwrite=overwrite)
    scenario, note = scenario_for_input(scenario, live)
    if note:
        _console(out, note)
    viewer = RunViewer(scenario.viewer, meshcat=meshcat)
    built = build_diagram(
        scenario,
        meshcat=viewer.meshcat,
        master_device_factory=master_device_factory(
            live, meshcat=meshcat, bind=bind, udp_socket=udp_socket, lcm=lcm
        ),
        extend=_extend(meshcat, scenario),
    )
    (output / "scenario.yaml").write_text(dump_scenario(scenario))
    diagram = built.diagram
    bridge = (
        diagram.GetSubsystemByName("device_bridge")
        if diagram.HasSubsystemNamed("device_bridge")
        else None
    )
    simulator = Simulator(diagram)
    context = simulator.get_context()
    hint = (
        "the camera's render and perception are the largest cost: try a lower camera.rate_hz "
        "or --set map_source=ground_truth (the oracle map)"
        if scenario.map_source == "perception"
        else "the machine is busy or slow for this scenario: close other programs"
    )
    realtime = RealtimeMonitor(warn_lag_s=warn_lag_s, hint=hint)
    check_state = nan_monitor(built)
    outcome = RunOutcome()
    stop = StopRequest(STOP_SIGNALS)

    def monitor(root_context):
        status = check_state(root_context)
        if status.severity() == EventStatus.Severity.kFailed:
            return status
        realtime.update(root_context.get_time())
        if stop.requested:
            return EventStatus.ReachedTermination(diagram, f"stopped by {stop.signal_name}")
        return EventStatus.DidNothing()

    simulator.set_monitor(monitor)
    ApplySimulatorConfig(scenario.simulator, simulator)
    simulator.set_target_realtime_rate(1.0)  # a person is in the loop
    try:
        # Every wait on a worker has the scenario's deadline and ends at a Ctrl-C.
        with stop, wait_policy(scenario.health.worker_deadline_s, lambda: stop.requested):
            viewer.start()
            simulator.Initialize()
            wait_for_workers(diagram, context)  # the render and perception workers are built
            if on_ready is not None:
                on_ready(built)
            simulator.ResetStatistics()  # the pacing starts now, not at construction
            realtime.start(context.get_time())
            start = time.perf_counter()
            next_status = start + status_period_s
            end = duration_s if duration_s is not None else math.inf
            t = context.get_time()
            snapshot = MapSnapshot(built)  # perception: the map at the end of the inspection
            try:
                while t < end - 1e-12 and not stop.requested:
                    result = simulator.AdvanceTo(snapshot.clip(t, min(t + chunk_s, end)))
                    t = context.get_time()
                    snapshot.take(context)
                    reason = result.reason()
                    name = result.system().get_name() if result.system() is not None else ""
                    if (
                        reason == SimulatorStatus.ReturnReason.kReachedTerminationCondition
                        and name in built.health
                    ):  # a health monitor ended the session (diverged, blind camera, ...)
                        outcome = RunOutcome.stopped_by(built, result)
                        break
                    if time.perf_counter() >= next_status:
                        next_status += status_period_s
                        _console(out, _status_line(diagram, context, realtime, bridge))
            except WaitStopped:  # a Ctrl-C during a wait on a worker: a stop like any other
                pass
            except Exception as e:  # noqa: BLE001 - any failure is reported with where it stopped
                outcome = RunOutcome.raised(e)
            wall = time.perf_counter() - start
    finally:
        stop_workers(diagram, context)
        if bridge is not None:
            bridge.close()  # the run-ended datagram to the device
    extra = {"input": str(live), **realtime.metrics()}
    if stop.requested:
        extra["stopped_by"] = stop.signal_name
        if outcome.status == "completed":
            outcome = RunOutcome("interrupted", f"interrupted by {stop.signal_name}")
    if diagram.HasSubsystemNamed("browser_master"):
        master = diagram.GetSubsystemByName("browser_master")
        trips = master.GetOutputPort("watchdog_trips").Eval(master.GetMyContextFromRoot(context))
        extra["watchdog_trips"] = int(trips[0])
    if bridge is not None:
        status = bridge.link.status
        for i, name in enumerate(LINK_STATUS_LABELS):
            extra[f"link_{name}"] = float(status[i])
        extra["watchdog_trips"] = int(bridge.link.count("watchdog_trips"))
    result = write_run_folder(
        output,
        built,
        context,
        wall_time_s=wall,
        outcome=outcome,
        viewer=viewer,
        snapshot=snapshot,
        extra=extra,
    )
    metrics = result.metrics
    _console(
        out,
        f"real-time factor {metrics['real_time_factor']:.3f} over {metrics['duration_s']:.2f} s "
        f"(largest lag behind real time {metrics['realtime_lag_max_s']:.3f} s)",
    )
    for line in faults_not_acted(metrics):
        _console(out, line)
    where = f"simulation stopped at t = {context.get_time():.3f} s"
    if outcome.status == "interrupted":
        raise RunInterrupted(f"{where}: {outcome.error}; logs in {output}", stop.signum)
    if outcome.error is not None:
        raise RunFailed(f"{where}: {outcome.error}; logs in {output}", outcome.status)
    return result


def _console(out, line: str) -> None:
    """One line to the console ``out``; dropped when the terminal is gone (SIGHUP): the run
    goes on and its folder holds the outcome."""
    try:
        out.write(line + "\n")
        out.flush()
    except OSError:
        pass


def _status_line(diagram, context, realtime: RealtimeMonitor, bridge) -> str:
    """One console line: time, real-time factor and lag, feedback, tank, link."""
    parts = [
        f"t {context.get_time():7.2f} s",
        f"real-time factor {realtime.recent_factor():.2f} (lag {realtime.lag_s:.3f} s)",
    ]
    for name, port, label, unit in (
        ("master", "f_f", "|f_f|", "N"),
        ("passivity_supervisor", "tank_energy", "tank", "J"),
    ):
        if diagram.HasSubsystemNamed(name):
            system = diagram.GetSubsystemByName(name)
            value = system.GetOutputPort(port).Eval(system.GetMyContextFromRoot(context))
            parts.append(f"{label} {float(np.linalg.norm(value)):.2f} {unit}")
    if bridge is not None:
        link = bridge.link
        state = "live" if link.connected else ("WATCHDOG" if link.tripped else "waiting")
        dropped = sum(
            link.count(k)
            for k in LINK_STATUS_LABELS[1:8]  # size, magic, non-finite, workspace, time, stale,
            # foreign
        )
        parts.append(
            f"device {state}: {link.count('packets_ok')} ok, {dropped} dropped, "
            f"{link.count('watchdog_trips')} watchdog trips"
        )
    return "  ".join(parts)
