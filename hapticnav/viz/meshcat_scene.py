"""The ``meshcat_scene``: the run's own drawings in Drake's Meshcat, live and recorded.

Drake's ``MeshcatVisualizer`` draws the room and the vehicle from ``SceneGraph`` (illustration
role); :class:`MeshcatScene` adds what SceneGraph does not hold: the occupancy map coloured by
state, the virtual slave as a ghost, the force vectors, the camera frustum, the target estimate
and the trajectories of the vehicle and of the virtual slave. :func:`AddMeshcatScene` adds both
and wires them from the diagram's named subsystems.

Every drawing is made to survive a recording (``Meshcat.StartRecording`` ... ``StaticHtml``),
where only transforms and properties are animated, never ``SetObject``:

- the map is one point cloud per cube state (never one object per cube), re-sent only when the
  map's ``version`` changes, at most once per ``viewer.map_snapshot_period_s``; each such
  snapshot is a new object whose ``visible`` property is animated (shown from its time until
  the next snapshot);
- the trajectories grow in polyline pieces of ``viewer.trail_chunk_s``, each shown from the end
  of its interval on;
- ghost, arrows, frustum and target estimate are fixed objects moved by ``SetTransform``, the
  arrows' length by their ``scale`` property, their presence by ``visible``.

The same calls drive a live browser: without a recording the time arguments are ignored.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    Box,
    Cylinder,
    Meshcat,
    MeshcatCone,
    MeshcatVisualizer,
    MeshcatVisualizerParams,
    Rgba,
    Role,
    Sphere,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.perception import PointCloud
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from hapticnav.perception.camera_model import CameraParams
from hapticnav.perception.occupancy import CubeState, OccupancyMap
from hapticnav.viz import colors
from hapticnav.viz.geometry import frustum_segments_C, rotation_z_to
from hapticnav.viz.params import ViewerParams
from hapticnav.viz.recording import SCENE_ROOT as ROOT  # every path this scene draws

#: The force arrows drawn: input port name -> where it is drawn.
FORCE_PORTS = ("F_V", "F_repulsive", "F_attractive", "f_f")
#: Cube states drawn, in drawing order.
DRAWN_STATES = (CubeState.IGNORED, CubeState.OCCUPIED, CubeState.OBSTACLE, CubeState.TARGET)
#: Forces below this are not drawn, N.
_MIN_FORCE_N = 1e-3


def _rgba(values) -> Rgba:
    return Rgba(*[float(v) for v in values])


class MeshcatScene(LeafSystem):
    """Draws the map, the ghost, the forces, the frustum, the target estimate and the
    trajectories in a ``Meshcat`` at ``params.rate_hz``.

    .. pydrake_system::

        name: meshcat_scene
        input_ports:
        - vehicle_state
        - map (optional)
        - x_v (optional)
        - F_V (optional)
        - F_repulsive (optional)
        - F_attractive (optional)
        - f_f (optional)
        - target_estimate (optional)

    - ``vehicle_state`` (13): the plant's vehicle state ``[q_WB (w, x, y, z), p_WB, w_WB,
      v_WB]``: the camera frustum (``X_WC = X_WB X_BC``), the force arrows' origin and the
      vehicle's trajectory.
    - ``map`` (abstract ``OccupancyMap``): cubes as one point cloud per state, coloured by
      :data:`hapticnav.viz.colors.CUBE_STATE_RGBA`; unconnected: no map drawn.
    - ``x_v`` (3): the virtual slave's position (or the scripted reference), m: a translucent
      vehicle-sized box (the ghost) and the second trajectory; unconnected: neither is drawn.
    - ``F_V``, ``F_repulsive``, ``F_attractive`` (3 each, N, in W): arrows from the vehicle,
      ``force_scale_m_per_N`` long per newton. ``f_f`` (3, N, master frame = W): the feedback
      force felt at the hand, drawn from the ghost. Unconnected or below 1 mN: not drawn.
    - ``target_estimate`` (5): ``[x, y, z, valid, n_rays]``: a sphere at the estimate while
      ``valid``; unconnected: not drawn.

    State: the two trajectories as discrete state (ring buffers of ``trail_max_points``
    positions sampled at ``rate_hz``, and a sample count). The publish event only reads the
    context; it remembers what it has already sent to Meshcat (the map version, the snapshot
    and trajectory pieces), which an initialization event resets.

    Args:
        meshcat: the ``Meshcat`` to draw in.
        params: rates, scales and the browser camera (scenario ``viewer``).
        X_BC: pose (4x4 or ``RigidTransform``) of the camera frame in the body frame.
        camera: the camera's fields of view (``CameraParams``; default: the paper's).
        ghost_size_m: size of the ghost box (the vehicle's collision box), m.
        ghost_yaw_rad: the ghost's yaw (the vehicle's held yaw), rad.
        cube_size_m: the map's cube edge (sets the point size), m.
    """

    def __init__(
        self,
        *,
        meshcat: Meshcat,
        params: ViewerParams | None = None,
        X_BC=None,
        camera: CameraParams | None = None,
        ghost_size_m=(0.5, 0.5, 0.2),
        ghost_yaw_rad: float = 0.0,
        cube_size_m: float = 0.1,
    ):
        super().__init__()
        self.set_name("meshcat_scene")
        params = params if params is not None else ViewerParams()
        self._meshcat = meshcat
        self._params = params
        self._camera = camera if camera is not None else CameraParams()
        X_BC = X_BC if X_BC is not None else np.eye(4)
        self._X_BC = X_BC if isinstance(X_BC, RigidTransform) else RigidTransform(X_BC)
        self._ghost_size = [float(v) for v in ghost_size_m]
        self._R_ghost = RotationMatrix.MakeZRotation(float(ghost_yaw_rad))
        if not (math.isfinite(cube_size_m) and cube_size_m > 0):
            raise ValueError(f"cube_size_m must be a number > 0; got {cube_size_m!r}")
        self._cube_size = float(cube_size_m)
        self._period = 1.0 / params.rate_hz
        self._n_trail = int(params.trail_max_points)
        self._chunk = max(2, int(round(params.trail_chunk_s * params.rate_hz)))

        self._state = self.DeclareVectorInputPort("vehicle_state", 13)
        self._map = self.DeclareAbstractInputPort("map", AbstractValue.Make(OccupancyMap()))
        self._x_v = self.DeclareVectorInputPort("x_v", 3)
        self._forces = {name: self.DeclareVectorInputPort(name, 3) for name in FORCE_PORTS}
        self._target = self.DeclareVectorInputPort("target_estimate", 5)

        self._count = self.DeclareDiscreteState(1)
        self._trail_vehicle = self.DeclareDiscreteState(3 * self._n_trail)
        self._trail_slave = self.DeclareDiscreteState(3 * self._n_trail)
        self.DeclarePeriodicDiscreteUpdateEvent(
            period_sec=self._period, offset_sec=0.0, update=self._sample
        )
        self.DeclareInitializationPublishEvent(self._initialize)
        self.DeclarePeriodicPublishEvent(
            period_sec=self._period, offset_sec=0.0, publish=self._publish
        )
        self._reset_sent()

    # ------------------------------------------------------------------ bookkeeping
    def _reset_sent(self) -> None:
        self._map_key = None  # (type, version, size) of the last map sent
        self._map_dirty = False
        self._snapshot = -1  # index of the last map snapshot sent
        self._snapshot_time = -math.inf
        self._trail_sent = {"vehicle": 0, "virtual_slave": 0}  # samples sent as pieces
        self._pieces = {"vehicle": 0, "virtual_slave": 0}

    @property
    def params(self) -> ViewerParams:
        return self._params

    # ------------------------------------------------------------------ state
    def _sample(self, context, discrete_state):
        count = int(context.get_discrete_state(self._count).GetAtIndex(0))
        i = 3 * (count % self._n_trail)
        state = self._state.Eval(context)
        vehicle = discrete_state.get_mutable_vector(self._trail_vehicle).get_mutable_value()
        vehicle[i : i + 3] = state[4:7]
        if self._x_v.HasValue(context):
            slave = discrete_state.get_mutable_vector(self._trail_slave).get_mutable_value()
            slave[i : i + 3] = self._x_v.Eval(context)
        discrete_state.get_mutable_vector(self._count).SetAtIndex(0, count + 1)

    # ------------------------------------------------------------------ drawing
    def _initialize(self, context):
        m = self._meshcat
        m.Delete(ROOT)
        self._reset_sent()
        p = self._params
        m.SetCameraPose(
            np.asarray(p.camera_position_m, float), np.asarray(p.camera_target_m, float)
        )
        if self._x_v.HasValue(context):
            m.SetObject(
                f"{ROOT}/virtual_slave/box", Box(*self._ghost_size), _rgba(colors.GHOST_RGBA)
            )
        for name in FORCE_PORTS:
            if self._forces[name].HasValue(context):
                self._add_arrow(f"{ROOT}/forces/{name}", colors.FORCE_RGBA[name])
        seg = frustum_segments_C(self._camera.fov_x_deg, self._camera.fov_y_deg, p.frustum_depth_m)
        m.SetLineSegments(f"{ROOT}/camera/frustum", seg[0], seg[1], 2.0, _rgba(colors.FRUSTUM_RGBA))
        if self._target.HasValue(context):
            m.SetObject(
                f"{ROOT}/target_estimate/sphere", Sphere(0.08), _rgba(colors.TARGET_ESTIMATE_RGBA)
            )
            m.SetProperty(f"{ROOT}/target_estimate", "visible", False, 0.0)
        self._publish(context)

    def _add_arrow(self, path: str, rgba) -> None:
        """A unit arrow along +z (shaft to 0.8, head to 1) scaled along z by the force."""
        m = self._meshcat
        color = _rgba(rgba)
        m.SetObject(f"{path}/shaft", Cylinder(0.012, 0.8), color)
        m.SetTransform(f"{path}/shaft", RigidTransform([0.0, 0.0, 0.4]))
        m.SetObject(f"{path}/head", MeshcatCone(0.2, 0.035, 0.035), color)
        m.SetTransform(
            f"{path}/head", RigidTransform(RotationMatrix.MakeXRotation(np.pi), [0.0, 0.0, 1.0])
        )

    def _publish(self, context):
        m = self._meshcat
        t = context.get_time()
        state = self._state.Eval(context)
        p_WB = np.asarray(state[4:7], float)
        X_WB = RigidTransform(
            RotationMatrix(Quaternion(state[0:4] / np.linalg.norm(state[0:4]))), p_WB
        )
        m.SetTransform(f"{ROOT}/camera", X_WB @ self._X_BC, t)

        x_v = None
        if self._x_v.HasValue(context):
            x_v = np.asarray(self._x_v.Eval(context), float)
            m.SetTransform(f"{ROOT}/virtual_slave", RigidTransform(self._R_ghost, x_v), t)

        for name in FORCE_PORTS:
            port = self._forces[name]
            if not port.HasValue(context):
                continue
            origin = x_v if (name == "f_f" and x_v is not None) else p_WB
            self._draw_arrow(f"{ROOT}/forces/{name}", origin, port.Eval(context), t)

        if self._target.HasValue(context):
            estimate = self._target.Eval(context)
            valid = bool(estimate[3] > 0.5)
            if valid:
                m.SetTransform(f"{ROOT}/target_estimate", RigidTransform(estimate[0:3]), t)
            m.SetProperty(f"{ROOT}/target_estimate", "visible", valid, t)

        if self._map.HasValue(context):
            self._draw_map(self._map.Eval(context), t)
        self._draw_trails(context, t)

    def _draw_arrow(self, path: str, origin, force, t: float) -> None:
        m = self._meshcat
        force = np.asarray(force, float)
        magnitude = float(np.linalg.norm(force))
        visible = math.isfinite(magnitude) and magnitude > _MIN_FORCE_N
        if visible:
            m.SetTransform(path, RigidTransform(RotationMatrix(rotation_z_to(force)), origin), t)
            length = magnitude * self._params.force_scale_m_per_N
            m.SetProperty(path, "scale", [1.0, 1.0, length], t)
        m.SetProperty(path, "visible", visible, t)

    def _draw_map(self, occupancy, t: float) -> None:
        # Drake may hand over a fresh clone of the same map at every tick: the key, not the
        # object, says whether it changed (as in vision_force).
        key = (type(occupancy), getattr(occupancy, "version", None), len(occupancy))
        if key != self._map_key:
            self._map_key = key
            self._map_dirty = True
        if not self._map_dirty:
            return
        if t - self._snapshot_time < self._params.map_snapshot_period_s - 1e-9:
            return
        m = self._meshcat
        previous = self._snapshot
        self._snapshot += 1
        self._snapshot_time = t
        self._map_dirty = False
        path = f"{ROOT}/map/{self._snapshot}"
        for state in DRAWN_STATES:
            centers = np.asarray(occupancy.centers(state), float).reshape(-1, 3)
            if len(centers) == 0:
                continue
            set_cube_cloud(m, f"{path}/{state.name}", centers, state, self._cube_size)
        # Hidden before its time, shown from now on; the previous snapshot hidden from now on.
        m.SetProperty(path, "visible", False, 0.0)
        m.SetProperty(path, "visible", True, t)
        if previous >= 0:
            m.SetProperty(f"{ROOT}/map/{previous}", "visible", False, t)

    def _draw_trails(self, context, t: float) -> None:
        count = int(context.get_discrete_state(self._count).GetAtIndex(0))
        trails = [("vehicle", self._trail_vehicle, colors.VEHICLE_TRAIL_RGBA)]
        if self._x_v.HasValue(context):
            trails.append(("virtual_slave", self._trail_slave, colors.SLAVE_TRAIL_RGBA))
        for name, index, rgba in trails:
            sent = self._trail_sent[name]
            sent = max(sent, count - self._n_trail + 1)  # older samples are overwritten
            if count - sent < self._chunk:
                continue
            first = max(sent - 1, 0)  # overlap one point: the polyline stays continuous
            buffer = context.get_discrete_state(index).get_value()
            rows = np.arange(first, count) % self._n_trail
            points = buffer.reshape(self._n_trail, 3)[rows].T
            path = f"{ROOT}/trajectories/{name}/{self._pieces[name]}"
            self._meshcat.SetLine(path, np.ascontiguousarray(points), 2.0, _rgba(rgba))
            self._meshcat.SetProperty(path, "visible", False, 0.0)
            self._meshcat.SetProperty(path, "visible", True, t)
            self._pieces[name] += 1
            self._trail_sent[name] = count


def set_cube_cloud(meshcat, path: str, centers, state: CubeState, cube_size_m: float) -> None:
    """Draws the cube centres (N, 3) m of one state as ONE point cloud at ``path``, in the
    state's colour and point size (:mod:`hapticnav.viz.colors`)."""
    centers = np.asarray(centers, float).reshape(-1, 3)
    cloud = PointCloud(len(centers))
    cloud.mutable_xyzs()[:] = centers.T
    meshcat.SetObject(
        path,
        cloud,
        point_size=colors.CUBE_STATE_POINT_SCALE[state] * cube_size_m,
        rgba=_rgba(colors.CUBE_STATE_RGBA[state]),
    )


def _optional_port(builder: DiagramBuilder, system_name: str, port_name: str):
    if not builder.HasSubsystemNamed(system_name):
        return None
    system = builder.GetSubsystemByName(system_name)
    if not system.HasOutputPort(port_name):
        return None
    return system.GetOutputPort(port_name)


def AddMeshcatScene(
    builder: DiagramBuilder,
    meshcat: Meshcat,
    *,
    scenario=None,
    params: ViewerParams | None = None,
    vehicle_state=None,
    X_BC=None,
    scene_graph=None,
) -> MeshcatScene:
    """Adds Drake's ``MeshcatVisualizer`` (illustration role, at ``params.rate_hz``) and a
    :class:`MeshcatScene` to ``builder``, wired from the named subsystems present:

    - ``map``: of ``perception`` if present, else of ``map_source``;
    - ``x_v``: ``virtual_slave.x_v``, else ``reference.x_desired`` (scripted reference);
    - ``F_V``, ``F_repulsive``, ``F_attractive``: ``vision_force``; ``f_f``:
      ``master.f_f`` (the master law's, logged as ``master_controller.f_f``);
    - ``target_estimate``: ``perception.target_estimate``.

    Missing subsystems leave the matching input unconnected (that drawing is skipped).

    Args:
        builder: the diagram builder, after every other system is added.
        meshcat: the ``Meshcat`` (``pydrake.geometry.Meshcat()``).
        scenario: the ``Scenario`` (viewer section, camera, vehicle yaw, cube size); optional.
        params: overrides ``scenario.viewer``.
        vehicle_state: the vehicle's 13-state output port (default: the ``plant``'s state
            output for the model instance ``pelican``).
        X_BC: camera pose in the body frame (default: the plant's ``camera_optical`` frame).
        scene_graph: the ``SceneGraph`` to visualise (default: the subsystem ``scene_graph``).
    """
    if params is None:
        params = scenario.viewer if scenario is not None else ViewerParams()
    plant = builder.GetSubsystemByName("plant") if builder.HasSubsystemNamed("plant") else None
    if vehicle_state is None or X_BC is None:
        if plant is None:
            raise ValueError("AddMeshcatScene: no subsystem 'plant'; pass vehicle_state and X_BC")
        instance = plant.GetModelInstanceByName("pelican")
        if vehicle_state is None:
            vehicle_state = plant.get_state_output_port(instance)
        if X_BC is None:
            X_BC = plant.GetFrameByName("camera_optical", instance).GetFixedPoseInBodyFrame()
    if scene_graph is None:
        scene_graph = builder.GetSubsystemByName("scene_graph")
    MeshcatVisualizer.AddToBuilder(
        builder,
        scene_graph,
        meshcat,
        MeshcatVisualizerParams(
            role=Role.kIllustration, prefix="illustration", publish_period=1.0 / params.rate_hz
        ),
    )

    kwargs = {}
    if scenario is not None:
        kwargs["camera"] = getattr(scenario, "camera", None)
        kwargs["ghost_yaw_rad"] = math.radians(scenario.vehicle.initial_yaw_deg)
        perception = getattr(scenario, "perception", None)
        occupancy = getattr(perception, "occupancy", None) or getattr(scenario, "occupancy", None)
        if occupancy is not None:
            kwargs["cube_size_m"] = occupancy.cube_size_m
    scene = builder.AddSystem(MeshcatScene(meshcat=meshcat, params=params, X_BC=X_BC, **kwargs))
    builder.Connect(vehicle_state, scene.GetInputPort("vehicle_state"))

    map_system = "perception" if builder.HasSubsystemNamed("perception") else "map_source"
    sources = {
        "map": [(map_system, "map")],
        "x_v": [("virtual_slave", "x_v"), ("reference", "x_desired")],
        "F_V": [("vision_force", "F_V")],
        "F_repulsive": [("vision_force", "F_repulsive")],
        "F_attractive": [("vision_force", "F_attractive")],
        "f_f": [("master", "f_f")],
        "target_estimate": [("perception", "target_estimate")],
    }
    for input_name, candidates in sources.items():
        for system_name, port_name in candidates:
            port = _optional_port(builder, system_name, port_name)
            if port is not None:
                builder.Connect(port, scene.GetInputPort(input_name))
                break
    return scene


__all__ = ["AddMeshcatScene", "MeshcatScene", "ROOT", "set_cube_cloud"]
