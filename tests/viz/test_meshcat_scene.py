"""The Meshcat scene draws what its inputs say, in few objects, re-sending the map only on change.

A fake Meshcat records every call, so the drawings are checked against the inputs exactly: the
map's point clouds against the map's cube centres, the arrows' pose and length against the
forces, the ghost and frustum against the poses, the trajectory pieces against the samples.
"""

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.geometry import Meshcat
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.perception import PointCloud
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from hapticnav.diagram.builder import build_diagram
from hapticnav.perception.occupancy import CubeState, OccupancyMap
from hapticnav.viz.meshcat_scene import ROOT, MeshcatScene
from hapticnav.viz.params import ViewerParams


class FakeMeshcat:
    """Records the calls MeshcatScene makes (the subset of pydrake.geometry.Meshcat it uses)."""

    def __init__(self):
        self.objects = []  # (path, object)
        self.transforms = []  # (path, RigidTransform, time)
        self.properties = []  # (path, property, value, time)
        self.lines = []  # (path, vertices 3xN)
        self.deleted = []

    def Delete(self, path=""):
        self.deleted.append(path)

    def SetCameraPose(self, camera, target):
        self.camera = (np.asarray(camera), np.asarray(target))

    def SetObject(self, path, obj, *args, **kwargs):
        if isinstance(obj, PointCloud):
            obj = np.array(obj.xyzs(), copy=True)  # the cloud's points, 3 x N
        self.objects.append((path, obj))

    def SetTransform(self, path, X, time_in_recording=None):
        self.transforms.append((path, RigidTransform(X), time_in_recording))

    def SetProperty(self, path, prop, value, time_in_recording=None):
        self.properties.append((path, prop, value, time_in_recording))

    def SetLine(self, path, vertices, line_width=1.0, rgba=None):
        self.lines.append((path, np.array(vertices, copy=True)))

    def SetLineSegments(self, path, start, end, line_width=1.0, rgba=None):
        self.objects.append((path, (np.array(start), np.array(end))))

    def last_transform(self, path):
        return [X for p, X, _ in self.transforms if p == path][-1]

    def last_property(self, path, prop):
        return [v for p, q, v, _ in self.properties if p == path and q == prop][-1]


def _map(points, state):
    occupancy = OccupancyMap()
    occupancy.set_state(np.asarray(points, float), state, 0.0)
    return occupancy


class TwoMaps(LeafSystem):
    """Outputs map ``first`` before ``switch_s`` and ``second`` from then on."""

    def __init__(self, first, second, switch_s):
        super().__init__()
        self._maps = (first, second)
        self._switch = switch_s
        self.DeclareAbstractOutputPort(
            "map",
            lambda: AbstractValue.Make(OccupancyMap()),
            self._calc,
            prerequisites_of_calc={self.time_ticket()},
        )

    def _calc(self, context, output):
        output.set_value(self._maps[int(context.get_time() >= self._switch - 1e-9)])


def vehicle_position(t):
    return np.array([-2.0 + 0.5 * t, 0.2 * t, 1.0])


def slave_position(t):
    return vehicle_position(t) + [0.1, 0.0, 0.0]


X_BC = RigidTransform(RollPitchYaw(-np.pi / 2, 0, -np.pi / 2), [0.15, 0.0, 0.0])
FORCES = {
    "F_V": [0.0, 2.0, 0.0],
    "F_repulsive": [1.0, 2.0, -2.0],
    "F_attractive": [0.0, 0.0, -1.0],
    "f_f": [0.0, 0.0, 0.0],
}


@pytest.fixture(scope="module")
def drawn():
    duration = 2.5
    times = np.linspace(0.0, 3.0, 31)
    yaw = 0.3
    q = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
    states = np.array([np.concatenate([q, vehicle_position(t), np.zeros(6)]) for t in times]).T
    slaves = np.array([slave_position(t) for t in times]).T

    first = _map([[0.0, 0.0, 1.0], [0.3, 0.0, 1.0], [0.6, 0.0, 1.0]], CubeState.OBSTACLE)
    second = first.copy()
    second.set_state(np.array([[1.0, 1.0, 1.0], [1.0, 1.1, 1.0]]), CubeState.OCCUPIED, 1.0)
    second.set_target(np.array([3.0, 0.5, 1.2]), np.zeros((0, 3)), np.zeros((0, 3)), 1.0)

    meshcat = FakeMeshcat()
    params = ViewerParams(rate_hz=10.0, map_snapshot_period_s=0.5, trail_chunk_s=0.5)
    builder = DiagramBuilder()
    scene = builder.AddSystem(
        MeshcatScene(meshcat=meshcat, params=params, X_BC=X_BC, ghost_yaw_rad=0.0)
    )
    c = builder.Connect
    state_source = builder.AddSystem(
        TrajectorySource(PiecewisePolynomial.FirstOrderHold(times, states))
    )
    c(state_source.get_output_port(), scene.GetInputPort("vehicle_state"))
    slave_source = builder.AddSystem(
        TrajectorySource(PiecewisePolynomial.FirstOrderHold(times, slaves))
    )
    c(slave_source.get_output_port(), scene.GetInputPort("x_v"))
    for name, value in FORCES.items():
        source = builder.AddSystem(ConstantVectorSource(value))
        c(source.get_output_port(), scene.GetInputPort(name))
    target = builder.AddSystem(ConstantVectorSource([3.0, 0.5, 1.2, 1.0, 9.0]))
    c(target.get_output_port(), scene.GetInputPort("target_estimate"))
    maps = builder.AddSystem(TwoMaps(first, second, switch_s=1.05))
    c(maps.get_output_port(), scene.GetInputPort("map"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.Initialize()
    simulator.AdvanceTo(duration)
    return meshcat, first, second, params, duration


def test_map_is_one_point_cloud_per_state_resent_only_when_it_changes(drawn):
    meshcat, first, second, params, _ = drawn
    map_objects = [(p, o) for p, o in meshcat.objects if p.startswith(f"{ROOT}/map/")]
    # 26 publishes at 10 Hz, but the map changed once: two snapshots, one cloud per state.
    assert sorted(p for p, _ in map_objects) == [
        f"{ROOT}/map/0/OBSTACLE",
        f"{ROOT}/map/1/OBSTACLE",
        f"{ROOT}/map/1/OCCUPIED",
        f"{ROOT}/map/1/TARGET",
    ]
    clouds = dict(map_objects)
    for path, occupancy, state in [
        (f"{ROOT}/map/0/OBSTACLE", first, CubeState.OBSTACLE),
        (f"{ROOT}/map/1/OBSTACLE", second, CubeState.OBSTACLE),
        (f"{ROOT}/map/1/OCCUPIED", second, CubeState.OCCUPIED),
        (f"{ROOT}/map/1/TARGET", second, CubeState.TARGET),
    ]:
        expected = occupancy.centers(state)
        np.testing.assert_allclose(clouds[path].T, expected, atol=1e-6)
    # The first snapshot is shown from 0 and hidden when the second appears (t = 1.1 s: the
    # first publish after the switch); the second is hidden before its time.
    visibility = [(p, v, t) for p, q, v, t in meshcat.properties if q == "visible"]
    assert (f"{ROOT}/map/0", True, 0.0) in visibility
    assert (f"{ROOT}/map/1", False, 0.0) in visibility
    assert (f"{ROOT}/map/1", True, pytest.approx(1.1)) in visibility
    assert (f"{ROOT}/map/0", False, pytest.approx(1.1)) in visibility


def test_arrows_ghost_frustum_and_target_follow_their_inputs(drawn):
    meshcat, _, _, params, duration = drawn
    p_WB = vehicle_position(duration)
    for name in ("F_V", "F_repulsive", "F_attractive"):
        force = np.array(FORCES[name])
        X = meshcat.last_transform(f"{ROOT}/forces/{name}")
        np.testing.assert_allclose(X.translation(), p_WB, atol=1e-9)
        # The arrow's +z points along the force; its length is |F| * scale.
        np.testing.assert_allclose(
            X.rotation().matrix()[:, 2], force / np.linalg.norm(force), atol=1e-9
        )
        scale = meshcat.last_property(f"{ROOT}/forces/{name}", "scale")
        assert scale[2] == pytest.approx(np.linalg.norm(force) * params.force_scale_m_per_N)
        assert meshcat.last_property(f"{ROOT}/forces/{name}", "visible") is True
    assert meshcat.last_property(f"{ROOT}/forces/f_f", "visible") is False  # zero force

    X_ghost = meshcat.last_transform(f"{ROOT}/virtual_slave")
    np.testing.assert_allclose(X_ghost.translation(), slave_position(duration), atol=1e-9)
    X_WC = meshcat.last_transform(f"{ROOT}/camera")
    X_WB = RigidTransform(RollPitchYaw(0, 0, 0.3), p_WB)
    np.testing.assert_allclose(X_WC.GetAsMatrix4(), (X_WB @ X_BC).GetAsMatrix4(), atol=1e-9)
    np.testing.assert_allclose(
        meshcat.last_transform(f"{ROOT}/target_estimate").translation(), [3.0, 0.5, 1.2]
    )
    assert meshcat.last_property(f"{ROOT}/target_estimate", "visible") is True
    # Every transform is also recorded at the publish time.
    times = {t for p, _, t in meshcat.transforms if p == f"{ROOT}/camera"}
    assert min(times) == 0.0 and max(times) == pytest.approx(duration)


def test_trajectories_are_continuous_pieces_of_the_sampled_positions(drawn):
    meshcat, _, _, params, duration = drawn
    for name, position in (("vehicle", vehicle_position), ("virtual_slave", slave_position)):
        pieces = [v for p, v in meshcat.lines if p.startswith(f"{ROOT}/trajectories/{name}/")]
        assert len(pieces) >= 4
        for a, b in zip(pieces, pieces[1:], strict=False):
            np.testing.assert_allclose(a[:, -1], b[:, 0])  # continuous polyline
        points = np.hstack([pieces[0]] + [p[:, 1:] for p in pieces[1:]]).T
        # Samples at 0, 0.1, 0.2, ... s (the discrete update at the viewer rate).
        expected = np.array([position(0.1 * k) for k in range(len(points))])
        np.testing.assert_allclose(points, expected, atol=1e-9)
        assert len(points) >= int(duration * params.rate_hz) - 5


def test_the_default_diagram_wires_the_scene_from_the_named_subsystems(make_scenario):
    meshcat = Meshcat()
    scenario = make_scenario("duration_s=0.3", "map_source=ground_truth")
    built = build_diagram(scenario, meshcat=meshcat)
    scene = built.diagram.GetSubsystemByName("meshcat_scene")
    simulator = Simulator(built.diagram)
    simulator.AdvanceTo(0.3)
    context = scene.GetMyContextFromRoot(simulator.get_context())
    for name in ("vehicle_state", "map", "x_v", "F_V", "F_repulsive", "F_attractive", "f_f"):
        assert scene.GetInputPort(name).HasValue(context), name
    assert not scene.GetInputPort("target_estimate").HasValue(context)  # no perception block
    for path in ("map/0/OBSTACLE", "map/0/TARGET", "virtual_slave/box", "camera/frustum"):
        assert meshcat.HasPath(f"{ROOT}/{path}"), path
    assert not meshcat.HasPath(f"{ROOT}/map/1")  # the oracle map never changes
    assert meshcat.HasPath("/drake/illustration")  # Drake's MeshcatVisualizer: room, vehicle
