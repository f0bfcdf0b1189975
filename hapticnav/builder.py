"""The diagram builder: the paper's Fig. 9 as one Drake Diagram.

:func:`build_diagram` reads like the block diagram: add, name, connect — no logic. Subsystem
names are those of DESIGN.md, so ``diagram.GetSubsystemByName("low_level_controller")``, the
logs and the drawing in ``diagrams/`` use the same names.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder, OutputPort
from pydrake.systems.primitives import LogVectorOutput, VectorLogSink

from hapticnav.scenario import Scenario
from hapticnav.systems.clearance import ClearanceMonitor
from hapticnav.systems.low_level import LowLevelController
from hapticnav.systems.quadrotor import AddQuadrotorPlant, QuadrotorHandles
from hapticnav.systems.reference import ScriptedReference
from hapticnav.trajectory import ScriptedLoop

#: Column labels of the vehicle's 13-vector state.
STATE_LABELS = [
    "qw",
    "qx",
    "qy",
    "qz",
    "x",
    "y",
    "z",
    "wx",
    "wy",
    "wz",
    "vx",
    "vy",
    "vz",
]
XYZ = ["x", "y", "z"]


@dataclass
class Signal:
    """A logged signal: ``name`` is ``subsystem.port``; one column label per element."""

    name: str
    port: OutputPort
    labels: list[str]
    unit: str
    logger: VectorLogSink | None = None


@dataclass
class BuiltDiagram:
    """The diagram and handles a run needs."""

    diagram: Diagram
    scenario: Scenario
    quadrotor: QuadrotorHandles
    signals: list[Signal] = field(default_factory=list)
    reference: ScriptedReference | None = None


def build_diagram(scenario: Scenario, *, meshcat=None) -> BuiltDiagram:
    """Builds the Diagram of ``scenario`` (validated), optionally visualised in ``meshcat``."""
    builder = DiagramBuilder()
    quad = AddQuadrotorPlant(builder, scenario)
    plant = quad.plant
    vehicle_state = plant.get_state_output_port(quad.model_instance)

    controller = builder.AddSystem(
        LowLevelController(
            params=scenario.low_level_controller,
            vehicle=quad.vehicle,
            yaw_rad=np.radians(scenario.vehicle.initial_yaw_deg),
        )
    )
    controller.set_name("low_level_controller")
    builder.Connect(vehicle_state, controller.GetInputPort("vehicle_state"))
    builder.Connect(
        controller.GetOutputPort("rotor_thrusts"), quad.rotor_saturation.get_input_port()
    )

    r = scenario.scripted_reference
    path = ScriptedLoop(
        start_m=scenario.vehicle.initial_position_m,
        wait_s=r.wait_s,
        takeoff_s=r.takeoff_s,
        altitude_m=r.altitude_m,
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
        from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Role

        MeshcatVisualizer.AddToBuilder(
            builder,
            quad.scene_graph,
            meshcat,
            MeshcatVisualizerParams(role=Role.kIllustration, prefix="illustration"),
        )

    signals = [
        Signal(
            "plant.vehicle_state", vehicle_state, STATE_LABELS, "SI (quaternion, m, rad/s, m/s)"
        ),
        Signal("reference.x_desired", reference.GetOutputPort("x_desired"), XYZ, "m"),
        Signal("reference.v_desired", reference.GetOutputPort("v_desired"), XYZ, "m/s"),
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
    period = 1.0 / scenario.logging.rate_hz
    for s in signals:
        s.logger = LogVectorOutput(s.port, builder, publish_period=period)
        s.logger.set_name("log:" + s.name)

    diagram = builder.Build()
    diagram.set_name("hapticnav")
    return BuiltDiagram(
        diagram=diagram, scenario=scenario, quadrotor=quad, signals=signals, reference=reference
    )
