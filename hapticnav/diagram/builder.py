"""The diagram builder: the paper's Fig. 9 as one Drake Diagram.

:func:`build_diagram` reads like the block diagram: add, name, connect — no logic. Subsystem
names are those of the block table in ``docs/design.md``, so
``diagram.GetSubsystemByName("low_level_controller")``, the logs and the drawing in
``diagrams/`` use the same names.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder, OutputPort
from pydrake.systems.primitives import LogVectorOutput, MatrixGain

from hapticnav.common.errors import ConfigError
from hapticnav.common.labels import column_index
from hapticnav.common.run_schema import (
    PERCEPTION_DIAGNOSTICS_LABELS,
    PERCEPTION_DIAGNOSTICS_UNIT,
    STATE_UNIT,
    TARGET_ESTIMATE_LABELS,
    TARGET_ESTIMATE_UNIT,
    TRUTH_LOG,
)
from hapticnav.config.scenario import Scenario
from hapticnav.control.trajectory import ScriptedLoop, ScriptedSpiral, TakeOff
from hapticnav.diagram.health import (
    AddHealthMonitors,
    AddSignalFault,
    CameraImagePort,
    channel_fault_spans,
)
from hapticnav.diagram.odometry import AddOdometry
from hapticnav.diagram.perception import AddCameraAndPerception, PerceptionHandles
from hapticnav.diagram.signals import STATE_LABELS, XYZ, Signal
from hapticnav.perception.camera_model import RENDER_DELAY_MARGIN_S
from hapticnav.systems.camera_recorder import CameraRecorder
from hapticnav.systems.channel import Channel
from hapticnav.systems.clearance import ClearanceMonitor
from hapticnav.systems.low_level import LowLevelController
from hapticnav.systems.map_source import GroundTruthMapSource
from hapticnav.systems.master import COUNTER_LABELS as MASTER_COUNTERS
from hapticnav.systems.master import Master
from hapticnav.systems.operator import Operator
from hapticnav.systems.passivity import MakePassivitySupervisor
from hapticnav.systems.quadrotor import AddQuadrotorPlant, QuadrotorHandles
from hapticnav.systems.reference import ScriptedReference
from hapticnav.systems.safety_filter import SafetyFilter
from hapticnav.systems.slave_supervisor import COUNTER_LABELS as SLAVE_COUNTERS
from hapticnav.systems.virtual_slave import VirtualSlave
from hapticnav.systems.vision_force import VisionForce
from hapticnav.viz.meshcat_scene import AddMeshcatScene


@dataclass
class BuiltDiagram:
    """The diagram and handles a run needs."""

    diagram: Diagram
    scenario: Scenario
    quadrotor: QuadrotorHandles
    signals: list[Signal] = field(default_factory=list)
    reference: ScriptedReference | None = None
    # The camera + perception pair (map_source: perception), else None.
    perception: PerceptionHandles | None = None
    # The health monitors, {subsystem name: what a failure makes of the run}.
    health: dict[str, str] = field(default_factory=dict)


def build_diagram(
    scenario: Scenario,
    *,
    meshcat=None,
    controller_factory=None,
    master_device_factory=None,
    extend=None,
) -> BuiltDiagram:
    """Builds the Diagram of ``scenario`` (validated), optionally visualised in ``meshcat``.

    ``controller_factory`` (optional) replaces our low-level controller: a callable
    ``(scenario, vehicle) -> LeafSystem`` (``vehicle``: the plant's
    ``hapticnav.control.flight.VehicleProperties``: mass, inertia, arm, rotor limits) returning
    a system with the ports of ``low_level_controller``: inputs ``vehicle_state`` (13),
    ``x_desired``, ``v_desired`` (3 each; also ``a_desired`` with the scripted reference);
    outputs ``rotor_thrusts`` (4, N) and ``F_c`` (3, N, the coupling force on the virtual
    slave). It is named ``low_level_controller`` and wired in its place
    (``examples/swap_controller.py``).

    ``master_device_factory`` (optional, teleoperation only) replaces the scripted
    ``operator`` and the simulated ``haptic_device`` by one system (e.g. a person at a real
    device or in the browser, :mod:`hapticnav.live`): a callable ``(scenario) -> System`` with
    the input ``f_f`` (3, N) and the outputs ``p_m``, ``v_m`` (3 each), ``clutch_engaged`` and
    ``haptic_on`` (1 each); with ``passivity.master_side`` also ``f_h`` (3, N, the hand's
    force, which a real device does not measure).

    ``extend`` (optional): a callable ``(builder, signals)`` called once every block (the health
    monitors too) is added and wired and every signal listed, before the loggers: it may add
    and wire more systems (found by name) and append
    :class:`~hapticnav.diagram.signals.Signal` s to log.
    """
    builder = DiagramBuilder()
    quad = AddQuadrotorPlant(builder, scenario)
    plant = quad.plant
    vehicle_state = plant.get_state_output_port(quad.model_instance)
    signals: list[Signal] = []
    # The 13-vector the controller, the vision force and the perception read (the EKF's
    # estimate or the plant's state, scenario odometry).
    feedback_state = _AddLoggedOdometry(builder, scenario, quad, vehicle_state, signals)

    make_controller = controller_factory or _default_controller
    controller = builder.AddSystem(make_controller(scenario, quad.vehicle))
    controller.set_name("low_level_controller")
    builder.Connect(feedback_state, controller.GetInputPort("vehicle_state"))
    builder.Connect(
        controller.GetOutputPort("rotor_thrusts"), quad.rotor_saturation.get_input_port()
    )

    perception = None
    if scenario.reference_source == "scripted":
        reference = _AddScriptedReference(builder, scenario, controller, signals)
    else:
        reference = None
        perception = _AddTeleoperation(
            builder, scenario, quad, controller, feedback_state, signals, master_device_factory
        )

    clearance = builder.AddSystem(
        ClearanceMonitor(
            vehicle_ids=quad.vehicle_geometry_ids,
            excluded_ids=quad.floor_geometry_ids,
            rate_hz=scenario.logging.clearance_rate_hz,
            max_distance_m=scenario.logging.clearance_max_distance_m,
        )
    )
    clearance.set_name("clearance_monitor")
    builder.Connect(quad.scene_graph.get_query_output_port(), clearance.get_input_port())

    if meshcat is not None:
        # Drake's MeshcatVisualizer (room, vehicle) + our scene (map, ghost, forces, frustum,
        # target estimate, trajectories), wired from the subsystems' names.
        AddMeshcatScene(builder, meshcat, scenario=scenario, vehicle_state=vehicle_state)

    # The health monitors watch what the diagram has (camera, VO, EKF; divergence always).
    health = AddHealthMonitors(builder, scenario, vehicle_state)
    if scenario.logging.camera_images:
        _AddCameraRecorder(builder, scenario)

    signals += [
        Signal(TRUTH_LOG, vehicle_state, STATE_LABELS, STATE_UNIT),
        Signal(
            "low_level_controller.rotor_thrusts",
            controller.GetOutputPort("rotor_thrusts"),
            ["T0", "T1", "T2", "T3"],
            "N",
        ),
        Signal("low_level_controller.F_c", controller.GetOutputPort("F_c"), XYZ, "N"),
        Signal(
            "clearance_monitor.clearance",
            clearance.GetOutputPort("clearance"),
            ["current", "minimum", "penetration_updates"],
            "m, m, count",
        ),
    ]
    if extend is not None:  # it sees every block and every signal
        extend(builder, signals)
    if scenario.viewer.foxglove:  # every signal, served live (the export extra)
        from hapticnav.diagram.foxglove import AddFoxgloveView

        AddFoxgloveView(builder, scenario, signals)
    period = 1.0 / scenario.logging.rate_hz
    for s in signals:
        s.logger = LogVectorOutput(s.port, builder, publish_period=period)
        s.logger.set_name("log:" + s.name)

    diagram = builder.Build()
    diagram.set_name("hapticnav")
    return BuiltDiagram(
        diagram=diagram,
        scenario=scenario,
        quadrotor=quad,
        signals=signals,
        reference=reference,
        perception=perception,
        health=health,
    )


def _AddCameraRecorder(builder, scenario) -> CameraRecorder:
    """The ``camera_recorder`` on the images the camera's consumers read (after any camera
    fault), reading each at the perception's instant (``logging.camera_images``)."""
    if not builder.HasSubsystemNamed("camera"):
        raise ConfigError(
            "logging.camera_images: got True; allowed: false without a camera (map_source: "
            "perception or odometry.pose_source: visual_odometry)"
        )
    c = scenario.camera
    recorder = builder.AddSystem(
        CameraRecorder(
            width_px=c.width_px,
            height_px=c.height_px,
            rate_hz=c.rate_hz,
            ready_delay_s=c.render_delay_s + RENDER_DELAY_MARGIN_S,
        )
    )
    camera = builder.GetSubsystemByName("camera")
    builder.Connect(CameraImagePort(builder, scenario, camera), recorder.get_input_port())
    return recorder


def _AddLoggedOdometry(builder, scenario, quad, vehicle_state, signals) -> OutputPort:
    """IMU, pose source and EKF (scenario ``imu``, ``odometry``; see
    :func:`hapticnav.diagram.odometry.AddOdometry`); returns the 13-vector port the consumers
    read."""
    handles = AddOdometry(builder, scenario, quad, vehicle_state)
    signals += [Signal(*entry) for entry in handles.signals]
    return handles.feedback_state


def _default_controller(scenario: Scenario, vehicle) -> LowLevelController:
    return LowLevelController(
        params=scenario.low_level_controller,
        vehicle=vehicle,
        yaw_rad=np.radians(scenario.vehicle.initial_yaw_deg),
    )


def _AddScriptedReference(builder, scenario, controller, signals) -> ScriptedReference:
    r = scenario.scripted_reference
    # Both paths start on the ground, wait, take off and fly at one altitude.
    takeoff = TakeOff(scenario.vehicle.initial_position_m, r.wait_s, r.takeoff_s, r.altitude_m)
    if r.path == "spiral":
        path = ScriptedSpiral(
            takeoff,
            length_m=r.spiral_length_m,
            turns=r.spiral_turns,
            height_m=r.spiral_height_m,
            duration_s=r.spiral_duration_s,
            land=r.spiral_land,
        )
    else:
        path = ScriptedLoop(
            takeoff,
            center_m=r.loop_center_m,
            semi_axes_m=r.loop_semi_axes_m,
            speed_m_per_s=r.loop_speed_m_per_s,
            ramp_fraction=r.loop_ramp_fraction,
            transit_s=r.transit_s,
        )
    reference = builder.AddSystem(
        ScriptedReference(path=path, rate_hz=scenario.low_level_controller.rate_hz)
    )
    reference.set_name("reference")
    for port in ("x_desired", "v_desired", "a_desired"):
        builder.Connect(reference.GetOutputPort(port), controller.GetInputPort(port))
    signals += [
        Signal("reference.x_desired", reference.GetOutputPort("x_desired"), XYZ, "m"),
        Signal("reference.v_desired", reference.GetOutputPort("v_desired"), XYZ, "m/s"),
    ]
    return reference


def _AddSafetyFilter(builder, scenario, map_system, slave, supervisor, signals):
    """The ``safety_filter`` (``scenario.safety.enabled``) reading the map and the slave's
    position, feeding the same limits to the virtual slave and the supervisor; None when
    disabled (the paper's eq. (1) alone)."""
    params = scenario.safety
    if not params.enabled:
        return None
    safety = builder.AddSystem(
        SafetyFilter(
            params=params,
            room_size_m=scenario.room.size_m,
            cube_size_m=scenario.perception.occupancy.cube_size_m,
            yaw_rad=float(np.radians(scenario.vehicle.initial_yaw_deg)),
        )
    )
    c = builder.Connect
    c(map_system.GetOutputPort("map"), safety.GetInputPort("map"))
    c(slave.GetOutputPort("x_v"), safety.GetInputPort("x_v"))
    c(safety.GetOutputPort("safety_limits"), slave.GetInputPort("safety_limits"))
    c(safety.GetOutputPort("safety_limits"), supervisor.GetInputPort("safety_limits"))
    return safety


def _AddMasterSide(builder, scenario, master_device_factory, signals):
    """The human's intent (the scripted ``operator``, or the factory's hand or device) and the
    ``master`` block stepping hand, device, law and tank; returns the ``master``."""
    intent = device = None
    if master_device_factory is None:
        intent = builder.AddSystem(Operator(params=scenario.operator))
    else:
        system = builder.AddSystem(master_device_factory(scenario))
        if not system.get_name() or system.get_name().startswith("_"):
            system.set_name("master_device")
        if system.HasOutputPort("p_des"):
            intent = system  # a hand target from a person: the simulated device is kept
        else:
            device = system
            if scenario.passivity.master_side and not device.HasOutputPort("f_h"):
                raise ConfigError(
                    "passivity.master_side: got True; allowed: false with a master device that "
                    "does not output the hand's force f_h (the master-side tank meters it)"
                )
    master = builder.AddSystem(
        Master(
            operator=scenario.operator,
            device=scenario.haptic_device,
            master=scenario.master,
            passivity=scenario.passivity,
            device_input=device is not None,
        )
    )
    c = builder.Connect
    source = intent if device is None else device
    if device is None:
        # An injected operator_release lets go of the handle: no hand force, the dead-man
        # clutch released (the master commands v* = 0).
        hand_on = AddSignalFault(
            builder, scenario, intent.GetOutputPort("hand_on"), "operator_release", "operator_fault"
        )
        c(intent.GetOutputPort("p_des"), master.GetInputPort("p_des"))
        c(hand_on, master.GetInputPort("hand_on"))
    else:
        c(device.GetOutputPort("clutch_engaged"), master.GetInputPort("hand_on"))
        for port in ("p_m", "v_m", "f_h"):
            if device.HasOutputPort(port):
                c(device.GetOutputPort(port), master.GetInputPort(port))
        c(master.GetOutputPort("f_f_out"), device.GetInputPort("f_f"))
    c(source.GetOutputPort("haptic_on"), master.GetInputPort("haptic_on"))

    def sig(name, system, port, labels, unit):
        signals.append(Signal(name, system.GetOutputPort(port), labels, unit))

    # The sub-models' signals under their own names (the energy ledgers read them).
    if device is None:
        sig("operator.f_h", master, "f_h", XYZ, "N")
        sig("haptic_device.kinetic_energy", master, "kinetic_energy", ["E"], "J")
        sig("haptic_device.port_powers", master, "port_powers", ["operator", "feedback"], "W")
        sig("haptic_device.dissipated_power", master, "dissipated_power", ["P"], "W")
        sig("haptic_device.p_m", master, "p_m", XYZ, "m")
    else:
        sig(f"{device.get_name()}.p_m", device, "p_m", XYZ, "m")
    sig(f"{source.get_name()}.haptic_on", source, "haptic_on", ["on"], "1")
    sig("master_controller.v_star", master, "v_star", XYZ, "m/s")
    sig("master_controller.f_f", master, "f_f", XYZ, "N")
    sig("master_controller.energy_packet", master, "metered_energy", ["sent"], "J")
    if scenario.passivity.master_side:
        for port, labels, unit in (
            ("tank_energy", ["T"], "J"),
            ("energy_packet", ["sent"], "J"),
            ("scaling", ["s"], "1"),
            ("feedback_work_power", ["P"], "W"),
            ("energy_counters", MASTER_COUNTERS, "J"),
        ):
            sig(f"master_supervisor.{port}", master, port, labels, unit)
    return master


def _AddMapSource(builder, scenario, quad, vehicle_state):
    """The system whose output port ``map`` the vision force reads, and the camera +
    perception handles (``map_source: perception``; else the oracle ``map_source`` and None)."""
    if scenario.map_source != "perception":
        source = GroundTruthMapSource(scenario=scenario, params=scenario.perception.occupancy)
        return builder.AddSystem(source), None
    perception = AddCameraAndPerception(builder, scenario, quad)
    # The vehicle state paired with each image (only its pose is used): the 13-vector the
    # consumers read (the odometry's estimate, or the plant's state).
    builder.Connect(vehicle_state, perception.perception.GetInputPort("vehicle_state"))
    # ... and, when it is the odometry's estimate, that pose's uncertainty (else it is exact).
    if builder.HasSubsystemNamed("odometry") and scenario.odometry.feedback == "estimate":
        builder.Connect(
            builder.GetSubsystemByName("odometry").GetOutputPort("pose_sigma"),
            perception.perception.GetInputPort("pose_sigma"),
        )
    return perception.perception, perception


def _AddTeleoperation(
    builder, scenario, quad, controller, vehicle_state, signals, master_device_factory=None
) -> PerceptionHandles | None:
    """The paper's Fig. 9: operator, master, channel, virtual slave, supervisor, vision force;
    the map from ``map_source`` or from ``camera`` + ``perception`` (returned, else None)."""
    master = _AddMasterSide(builder, scenario, master_device_factory, signals)
    channel = builder.AddSystem(Channel(params=scenario.channel, **channel_fault_spans(scenario)))
    slave_params = dataclasses.replace(
        scenario.virtual_slave, initial_position_m=list(scenario.vehicle.initial_position_m)
    )
    slave = builder.AddSystem(VirtualSlave(params=slave_params))
    supervisor = builder.AddSystem(
        MakePassivitySupervisor(params=scenario.passivity, slave_params=slave_params)
    )
    vision = builder.AddSystem(VisionForce(params=scenario.vision_force))
    map_system, perception = _AddMapSource(builder, scenario, quad, vehicle_state)
    position_rows = np.eye(len(STATE_LABELS))[column_index(STATE_LABELS, *XYZ)]
    select_position = builder.AddSystem(MatrixGain(position_rows))
    select_position.set_name("vehicle_position")

    c = builder.Connect
    # Master -> channel -> virtual slave, and back.
    c(master.GetOutputPort("v_star"), channel.GetInputPort("v_star_in"))
    c(master.GetOutputPort("energy_packet"), channel.GetInputPort("energy_packet_in"))
    c(slave.GetOutputPort("v_v"), channel.GetInputPort("v_v_in"))
    c(channel.GetOutputPort("v_v_out"), master.GetInputPort("v_v"))
    c(channel.GetOutputPort("v_star_out"), slave.GetInputPort("v_star"))
    # Forces on the virtual slave, metered and scaled by the supervisor.
    c(controller.GetOutputPort("F_c"), slave.GetInputPort("F_c"))
    c(vision.GetOutputPort("F_V"), slave.GetInputPort("F_V"))
    c(slave.GetOutputPort("v_v"), supervisor.GetInputPort("v_v"))
    c(channel.GetOutputPort("v_star_out"), supervisor.GetInputPort("v_star"))
    c(controller.GetOutputPort("F_c"), supervisor.GetInputPort("F_c"))
    c(vision.GetOutputPort("F_V"), supervisor.GetInputPort("F_V"))
    c(channel.GetOutputPort("energy_packet_out"), supervisor.GetInputPort("energy_packet"))
    c(supervisor.GetOutputPort("scaling"), slave.GetInputPort("scaling"))
    c(supervisor.GetOutputPort("slave_step"), slave.GetInputPort("supervised_step"))
    # The safety layer (scenario safety): its limits act in the slave's step and the
    # supervisor's copy of it.
    safety = _AddSafetyFilter(builder, scenario, map_system, slave, supervisor, signals)
    # Vision force from the map and the vehicle's position.
    c(map_system.GetOutputPort("map"), vision.GetInputPort("map"))
    # A goal-directed operator feels the target's pull (its schedule's until_pull_N).
    intent = (
        builder.GetSubsystemByName("operator") if builder.HasSubsystemNamed("operator") else None
    )
    if intent is not None and intent.HasInputPort("pull"):
        c(vision.GetOutputPort("F_attractive"), intent.GetInputPort("pull"))
    c(vehicle_state, select_position.get_input_port())
    c(select_position.get_output_port(), vision.GetInputPort("p_WR"))
    # The virtual slave is the low-level controller's reference.
    c(slave.GetOutputPort("x_v"), controller.GetInputPort("x_desired"))
    c(slave.GetOutputPort("v_v"), controller.GetInputPort("v_desired"))
    c(slave.GetOutputPort("a_v"), controller.GetInputPort("a_desired"))

    def sig(system, port, labels, unit):
        signals.append(
            Signal(f"{system.get_name()}.{port}", system.GetOutputPort(port), labels, unit)
        )

    sig(channel, "energy_in_transit", ["E"], "J")
    sig(channel, "energy_packet_out", ["delivered"], "J")
    sig(channel, "energy_lost", ["E"], "J")
    sig(slave, "x_v", XYZ, "m")
    sig(slave, "v_v", XYZ, "m/s")
    sig(slave, "kinetic_energy", ["E"], "J")
    sig(slave, "port_powers", ["master", "coupling", "vision"], "W")
    if safety is not None:
        sig(slave, "safety_force", XYZ, "N")
        sig(safety, "min_barrier", ["h"], "m")
    sig(supervisor, "tank_energy", ["T"], "J")
    sig(supervisor, "scaling", ["master", "coupling", "vision"], "1")
    sig(supervisor, "dissipated_power", ["P"], "W")
    sig(supervisor, "received_power", ["P"], "W")
    sig(supervisor, "injected_power", ["P"], "W")
    sig(supervisor, "spilled_power", ["P"], "W")
    sig(supervisor, "energy_counters", SLAVE_COUNTERS, "J")
    sig(vision, "F_V", XYZ, "N")
    sig(vision, "F_repulsive", XYZ, "N")
    sig(vision, "F_attractive", XYZ, "N")
    sig(vision, "n_obstacles_acting", ["n"], "1")
    if perception is not None:
        sig(map_system, "target_estimate", TARGET_ESTIMATE_LABELS, TARGET_ESTIMATE_UNIT)
        sig(map_system, "diagnostics", PERCEPTION_DIAGNOSTICS_LABELS, PERCEPTION_DIAGNOSTICS_UNIT)
    return perception
