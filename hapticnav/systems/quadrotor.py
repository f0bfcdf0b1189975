"""The ``plant``: a discrete MultibodyPlant with the vehicle, four Propellers and the room.

:func:`AddQuadrotorPlant` adds to a ``DiagramBuilder``:

- ``plant``: a discrete ``MultibodyPlant`` (default 1 kHz, point contact) holding the vehicle as a
  free body (``models/quadrotor/pelican.sdf``) and the room (floor, walls, ceiling), the
  obstacles and the target plate welded to the world; registered with ``scene_graph``.
  Each welded geometry has the proximity role (for contact and the clearance metric), the
  illustration role (Meshcat) and the perception role with its texture (the camera).
- ``rotor_saturation``: a ``Saturation`` on the four rotor thrust commands, [0, T_max] with
  ``T_max = thrust_to_weight * m g / 4`` (thrust-to-weight ~2 for a Pelican-like vehicle).
- ``propellers``: Drake's ``Propeller`` with one ``PropellerInfo`` per rotor frame of the model:
  thrust = command (thrust_ratio 1), drag moment = ``±moment_ratio_m * command`` about the rotor
  axis with the sign pattern [+, -, +, -] of Drake's ``QuadrotorPlant``.

The rotor command input is ``rotor_saturation``'s input port; the vehicle's state is the plant's
state output for the vehicle's model instance (13: quaternion wxyz, p_WB, w_WB, v_WB).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import (
    AddContactMaterial,
    Box,
    Cylinder,
    GeometryId,
    GeometryInstance,
    IllustrationProperties,
    PerceptionProperties,
    ProximityProperties,
    RenderLabel,
    Rgba,
    SceneGraph,
    Sphere,
)
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    CoulombFriction,
    MultibodyPlant,
    Propeller,
    PropellerInfo,
)
from pydrake.multibody.tree import ModelInstanceIndex, RigidBody
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Saturation

from hapticnav.common.errors import ConfigError
from hapticnav.config.resources import PACKAGE_ROOT
from hapticnav.config.scenario import Scenario
from hapticnav.control.flight import GRAVITY_M_PER_S2, VehicleProperties

#: Sign of each rotor's drag moment (Drake QuadrotorPlant: uM0 - uM1 + uM2 - uM3).
ROTOR_SPIN_SIGNS = (1.0, -1.0, 1.0, -1.0)
#: Render label of every obstacle surface (the camera's label image, if used).
OBSTACLE_LABEL_BASE = 100


@dataclass
class QuadrotorHandles:
    """What :func:`AddQuadrotorPlant` added."""

    plant: MultibodyPlant
    scene_graph: SceneGraph
    propellers: Propeller
    rotor_saturation: Saturation
    model_instance: ModelInstanceIndex
    body: RigidBody
    vehicle: VehicleProperties
    # Collision geometry of the vehicle.
    vehicle_geometry_ids: list[GeometryId] = field(default_factory=list)
    # Collision geometries of the floor (excluded from the clearance metric).
    floor_geometry_ids: list[GeometryId] = field(default_factory=list)
    # Collision geometries of the walls and ceiling.
    wall_geometry_ids: list[GeometryId] = field(default_factory=list)
    # Collision geometries of the obstacles, by obstacle name.
    obstacle_geometry_ids: dict[str, GeometryId] = field(default_factory=dict)


def _pose(position, rpy_deg) -> RigidTransform:
    return RigidTransform(RollPitchYaw(np.radians(rpy_deg)), np.asarray(position, dtype=float))


def _register_welded(
    plant: MultibodyPlant,
    *,
    name: str,
    shape,
    X_WG: RigidTransform,
    texture: str | None,
    color_rgba,
    proximity: ProximityProperties | None,
    label: int,
) -> GeometryId | None:
    """Registers visual (illustration + perception) and, optionally, collision geometry."""
    world = plant.world_body()
    instance = GeometryInstance(X_WG, shape, name + "_visual")
    perception = PerceptionProperties()
    perception.AddProperty("phong", "diffuse", Rgba(1.0, 1.0, 1.0, 1.0))
    if texture is not None:
        perception.AddProperty("phong", "diffuse_map", texture)
    perception.AddProperty("label", "id", RenderLabel(label))
    instance.set_perception_properties(perception)
    illustration = IllustrationProperties()
    illustration.AddProperty("phong", "diffuse", Rgba(*color_rgba))
    instance.set_illustration_properties(illustration)
    plant.RegisterVisualGeometry(world, instance)
    if proximity is None:
        return None
    return plant.RegisterCollisionGeometry(world, X_WG, shape, name + "_collision", proximity)


def _world_proximity(scenario: Scenario) -> ProximityProperties:
    props = ProximityProperties()
    AddContactMaterial(
        dissipation=scenario.plant.contact_dissipation_s_per_m,
        point_stiffness=scenario.plant.contact_stiffness_N_per_m,
        friction=CoulombFriction(0.6, 0.5),
        properties=props,
    )
    return props


def AddRoom(plant: MultibodyPlant, scenario: Scenario, handles: QuadrotorHandles) -> None:
    """Welds the floor, walls, ceiling, obstacles and target plate of ``scenario`` to W."""
    room = scenario.room
    sx, sy, sz = room.size_m
    t = room.wall_thickness_m
    wall_tex = str(scenario.path(room.wall_texture))
    floor_tex = str(scenario.path(room.floor_texture))
    grey = [0.75, 0.75, 0.72, 1.0]
    floor = _register_welded(
        plant,
        name="floor",
        shape=Box(sx + 2 * t, sy + 2 * t, t),
        X_WG=RigidTransform([0.0, 0.0, -0.5 * t]),
        texture=floor_tex,
        color_rgba=[0.55, 0.55, 0.55, 1.0],
        proximity=_world_proximity(scenario),
        label=1,
    )
    handles.floor_geometry_ids.append(floor)
    walls = [
        ("wall_pos_x", Box(t, sy + 2 * t, sz), [0.5 * sx + 0.5 * t, 0.0, 0.5 * sz]),
        ("wall_neg_x", Box(t, sy + 2 * t, sz), [-0.5 * sx - 0.5 * t, 0.0, 0.5 * sz]),
        ("wall_pos_y", Box(sx, t, sz), [0.0, 0.5 * sy + 0.5 * t, 0.5 * sz]),
        ("wall_neg_y", Box(sx, t, sz), [0.0, -0.5 * sy - 0.5 * t, 0.5 * sz]),
    ]
    if room.ceiling:
        walls.append(("ceiling", Box(sx + 2 * t, sy + 2 * t, t), [0.0, 0.0, sz + 0.5 * t]))
    for name, shape, p in walls:
        gid = _register_welded(
            plant,
            name=name,
            shape=shape,
            X_WG=RigidTransform(p),
            texture=wall_tex,
            color_rgba=grey if name != "ceiling" else [0.9, 0.9, 0.9, 0.15],
            proximity=_world_proximity(scenario),
            label=2,
        )
        handles.wall_geometry_ids.append(gid)
    for i, ob in enumerate(scenario.obstacles):
        if ob.shape == "box":
            shape = Box(*ob.size_m)
        else:
            shape = Cylinder(ob.radius_m, ob.length_m)
        gid = _register_welded(
            plant,
            name=ob.name,
            shape=shape,
            X_WG=_pose(ob.position_m, ob.rpy_deg),
            texture=str(scenario.path(ob.texture)),
            color_rgba=ob.color_rgba,
            proximity=_world_proximity(scenario),
            label=OBSTACLE_LABEL_BASE + i,
        )
        handles.obstacle_geometry_ids[ob.name] = gid
    target = scenario.target
    if target.enabled:
        # A thin plate whose local +x is the normal into the room; the image lies on the +x
        # face (Drake maps a texture onto each face of a Box).
        w, h = target.size_m
        _register_welded(
            plant,
            name="target",
            shape=Box(0.01, w, h),
            X_WG=_pose(target.position_m, target.rpy_deg),
            texture=str(scenario.path(target.image)),
            color_rgba=[1.0, 1.0, 1.0, 1.0],
            proximity=None,
            label=3,
        )


def _vehicle_sdf(scenario: Scenario) -> str:
    """The vehicle's SDF text with base_link's mass and inertia taken from the scenario."""
    import xml.etree.ElementTree as ET

    path = scenario.path(scenario.vehicle.model)
    root = ET.fromstring(path.read_text())
    inertial = root.find(".//link[@name='base_link']/inertial")
    if inertial is None:
        raise ConfigError(
            f"vehicle.model: got {str(path)!r}; allowed: an SDF with a link 'base_link' that has "
            "an <inertial> element"
        )
    mass = inertial.find("mass")
    mass.text = repr(float(scenario.vehicle.mass_kg))
    inertia = inertial.find("inertia")
    for tag, value in zip(("ixx", "iyy", "izz"), scenario.vehicle.inertia_kg_m2, strict=True):
        inertia.find(tag).text = repr(float(value))
    for tag in ("ixy", "ixz", "iyz"):
        inertia.find(tag).text = "0"
    return ET.tostring(root, encoding="unicode")


def _rest_height(scene_graph: SceneGraph, geometry_ids) -> float:
    """Height of the body origin above a level floor the body stands on, m: the depth of its
    collision geometries' lowest point below the origin (boxes, cylinders, spheres)."""
    inspector = scene_graph.model_inspector()
    lowest = np.inf
    for gid in geometry_ids:
        shape, X_BG = inspector.GetShape(gid), inspector.GetPoseInFrame(gid)
        R, p = X_BG.rotation().matrix(), X_BG.translation()
        if isinstance(shape, Box):
            corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
            z = float(np.min((corners * (0.5 * shape.size())) @ R[2])) + p[2]
        elif isinstance(shape, Sphere):
            z = p[2] - shape.radius()
        elif isinstance(shape, Cylinder):
            az = abs(R[2, 2])  # the axis' vertical component
            reach = 0.5 * shape.length() * az + shape.radius() * np.sqrt(max(0.0, 1 - az * az))
            z = p[2] - reach
        else:
            raise ConfigError(
                f"vehicle collision geometry {inspector.GetName(gid)!r}: got a "
                f"{type(shape).__name__}; allowed: Box, Cylinder or Sphere (the resting height "
                "is computed from them)"
            )
        lowest = min(lowest, z)
    if not np.isfinite(lowest):
        raise ConfigError("vehicle: no collision geometry (the resting height needs one)")
    return float(-lowest)


#: The settling of :func:`contact_sag_m`: its duration, s, and the height change below which
#: the vehicle counts as resting on its contact, m.
SETTLE_S = 2.0
SETTLE_REST_M = 1e-4


def contact_sag_m(scenario: Scenario) -> float:
    """How far the vehicle sinks into its contact with the floor at the controller's ground
    idle thrust (``low_level_controller.ground_idle_thrust_fraction`` of its weight), m: the
    plant and the room alone, that thrust shared by the four rotors (the propellers' command,
    as the controller gives it on the floor), simulated for :data:`SETTLE_S` from the start
    pose. 0 when the start is not on the floor (higher than
    the body's resting height by more than :data:`SETTLE_REST_M`) or the thrust carries the
    weight. With ``plant.start_settled`` the plant starts there. Released at its resting
    height (the default), the discrete contact takes 0.5 s to settle (0.86 mm at 0.9 of the
    weight), an acceleration the IMU measures while the image shows no motion: an estimator
    fed static frames learns it as an accelerometer bias. Cached per plant, vehicle and idle
    thrust."""
    key = repr(
        (
            scenario.plant,
            scenario.vehicle,
            scenario.room,
            scenario.low_level_controller.ground_idle_thrust_fraction,
        )
    )
    if key not in _SAG_CACHE:
        _SAG_CACHE[key] = _simulate_sag(scenario)
    return _SAG_CACHE[key]


_SAG_CACHE: dict[str, float] = {}


def _simulate_sag(scenario: Scenario) -> float:
    from pydrake.systems.analysis import Simulator

    fraction = scenario.low_level_controller.ground_idle_thrust_fraction
    if fraction >= 1.0:
        return 0.0
    builder = DiagramBuilder()
    handles = AddQuadrotorPlant(builder, scenario, time_step_s=scenario.plant.multibody.time_step)
    plant, body = handles.plant, handles.body
    z0 = float(scenario.vehicle.initial_position_m[2])
    if z0 > handles.vehicle.rest_height_m + SETTLE_REST_M:
        return 0.0
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    weight = handles.vehicle.mass_kg * GRAVITY_M_PER_S2
    saturation = handles.rotor_saturation
    saturation.get_input_port().FixValue(
        saturation.GetMyContextFromRoot(context), np.full(4, 0.25 * fraction * weight)
    )
    Simulator(diagram, context).AdvanceTo(SETTLE_S)
    plant_context = plant.GetMyContextFromRoot(context)
    z = float(plant.EvalBodyPoseInWorld(plant_context, body).translation()[2])
    return max(0.0, z0 - z)


def AddQuadrotorPlant(
    builder: DiagramBuilder, scenario: Scenario, *, time_step_s: float | None = None
) -> QuadrotorHandles:
    """Adds ``plant``, ``scene_graph``, ``rotor_saturation`` and ``propellers`` (see module).

    Args:
        builder: the builder.
        scenario: a validated scenario.
        time_step_s: overrides ``scenario.plant.multibody.time_step``; 0 gives a continuous plant
            (used by the cross-check against Drake's QuadrotorPlant).
    """
    config = copy.copy(scenario.plant.multibody)
    if time_step_s is not None:
        config.time_step = time_step_s
    plant, scene_graph = AddMultibodyPlant(config, builder)
    plant.set_name("plant")
    scene_graph.set_name("scene_graph")
    parser = Parser(plant)
    parser.package_map().Add("hapticnav", str(PACKAGE_ROOT))
    (model_instance,) = parser.AddModelsFromString(_vehicle_sdf(scenario), "sdf")
    body = plant.GetBodyByName("base_link", model_instance)
    handles = QuadrotorHandles(
        plant=plant,
        scene_graph=scene_graph,
        propellers=None,
        rotor_saturation=None,
        model_instance=model_instance,
        body=body,
        vehicle=None,
    )
    AddRoom(plant, scenario, handles)
    plant.Finalize()
    handles.vehicle_geometry_ids = list(plant.GetCollisionGeometriesForBody(body))

    X_WB0 = RigidTransform(
        RollPitchYaw(0.0, 0.0, np.radians(scenario.vehicle.initial_yaw_deg)),
        scenario.vehicle.initial_position_m,
    )
    plant.SetDefaultFloatingBaseBodyPose(body, X_WB0)
    if scenario.plant.start_settled and time_step_s is None:
        # A vehicle waiting on the floor has settled on its contact: start it there (not the
        # sag's own simulation, time_step_s given).
        sag = contact_sag_m(scenario)
        if sag:
            p0 = np.asarray(scenario.vehicle.initial_position_m, float) - [0.0, 0.0, sag]
            plant.SetDefaultFloatingBaseBodyPose(body, RigidTransform(X_WB0.rotation(), p0))

    mass = body.default_mass()
    inertia = body.default_rotational_inertia().get_moments()
    infos = []
    arm_lengths = []
    for i in range(4):
        frame = plant.GetFrameByName(f"rotor_{i}", model_instance)
        X_BP = frame.GetFixedPoseInBodyFrame()
        arm_lengths.append(float(np.linalg.norm(X_BP.translation()[:2])))
        infos.append(
            PropellerInfo(
                body.index(),
                X_BP,
                thrust_ratio=1.0,
                moment_ratio=ROTOR_SPIN_SIGNS[i] * scenario.vehicle.moment_ratio_m,
            )
        )
    max_rotor_thrust = scenario.vehicle.thrust_to_weight * mass * GRAVITY_M_PER_S2 / 4.0
    handles.vehicle = VehicleProperties(
        mass_kg=float(mass),
        inertia_kg_m2=tuple(float(x) for x in inertia),
        arm_length_m=float(np.mean(arm_lengths)),
        moment_ratio_m=scenario.vehicle.moment_ratio_m,
        max_rotor_thrust_N=float(max_rotor_thrust),
        rest_height_m=_rest_height(scene_graph, handles.vehicle_geometry_ids),
    )

    propellers = builder.AddSystem(Propeller(infos))
    propellers.set_name("propellers")
    saturation = builder.AddSystem(Saturation(np.zeros(4), np.full(4, max_rotor_thrust)))
    saturation.set_name("rotor_saturation")
    builder.Connect(saturation.get_output_port(), propellers.get_command_input_port())
    builder.Connect(plant.get_body_poses_output_port(), propellers.get_body_poses_input_port())
    builder.Connect(
        propellers.get_spatial_forces_output_port(), plant.get_applied_spatial_force_input_port()
    )
    handles.propellers = propellers
    handles.rotor_saturation = saturation
    return handles
