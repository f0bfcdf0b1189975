"""The ``camera``: the default room renders textured and lit, and images follow the pinhole
model of ``CameraIntrinsics`` with the vehicle's ``X_BC`` (frame conventions, FOVs)."""

import math
import os
import signal

import cv2
import numpy as np
import pytest
from pydrake.geometry import Box
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.multibody.tree import SpatialInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from hapticnav.common.errors import ConfigError
from hapticnav.config.resources import scenario_file
from hapticnav.config.scenario import load_scenario
from hapticnav.perception.camera_model import CameraParams
from hapticnav.systems.camera import AddCamera, AddVehicleCamera, BackgroundGlCamera, camera_info
from hapticnav.systems.quadrotor import OBSTACLE_LABEL_BASE, AddQuadrotorPlant
from hapticnav.world.geometry import obstacle_pose


class Rig:
    """The default room, the vehicle (rotors off) and the camera; renders on demand."""

    def __init__(self, params=None, hide_body=True):
        self.scenario = load_scenario()
        builder = DiagramBuilder()
        self.quad = AddQuadrotorPlant(builder, self.scenario)
        off = builder.AddSystem(ConstantVectorSource(np.zeros(4)))
        builder.Connect(off.get_output_port(), self.quad.rotor_saturation.get_input_port())
        plant = self.quad.plant
        frame = plant.GetFrameByName("camera_optical", self.quad.model_instance)
        self.X_BC = frame.GetFixedPoseInBodyFrame()
        self.params = params or CameraParams()
        self.camera, self.intrinsics = AddCamera(
            builder,
            plant=plant,
            scene_graph=self.quad.scene_graph,
            body=self.quad.body,
            X_BC=self.X_BC,
            params=self.params,
            hide_body=hide_body,
        )
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()
        # The camera in the simulation's thread is a Diagram around an RgbdSensor; the
        # background gl camera a LeafSystem.
        sync = self.params.render_delay_s == 0.0 or self.params.renderer == "vtk"
        self.sensor = self.camera.GetSubsystemByName("rgbd_sensor") if sync else None

    def place(self, p_WB, yaw_deg=0.0):
        X_WB = RigidTransform(RollPitchYaw(0.0, 0.0, math.radians(yaw_deg)), p_WB)
        plant_context = self.quad.plant.GetMyMutableContextFromRoot(self.context)
        self.quad.plant.SetFreeBodyPose(plant_context, self.quad.body, X_WB)
        return X_WB

    def _sensor_context(self):
        return self.sensor.GetMyContextFromRoot(self.context)

    def gray(self):
        rgba = self.sensor.color_image_output_port().Eval(self._sensor_context()).data
        return cv2.cvtColor(rgba, cv2.COLOR_RGBA2GRAY)

    def labels(self):
        return self.sensor.label_image_output_port().Eval(self._sensor_context()).data[:, :, 0]


@pytest.fixture(scope="module")
def rig():
    return Rig()


def test_camera_info_matches_the_paper_camera():
    info, intrinsics = camera_info(CameraParams())
    assert (info.width(), info.height()) == (752, 480)
    assert info.focal_x() == pytest.approx(376.0 / math.tan(math.radians(35.5)))
    assert info.focal_y() == pytest.approx(240.0 / math.tan(math.radians(24.5)))
    assert (info.center_x(), info.center_y()) == (375.5, 239.5)
    np.testing.assert_allclose(info.intrinsic_matrix(), intrinsics.K)
    # Drake's own FOVs of the CameraInfo are the paper's.
    assert math.degrees(info.fov_x()) == pytest.approx(71.0)
    assert math.degrees(info.fov_y()) == pytest.approx(49.0)


def test_the_textured_box_renders_with_corners(rig):
    box = rig.scenario.obstacles[0]
    assert box.name == "box_obstacle"
    # 1.1 m in front of the box's -x face, looking at it.
    rig.place([box.position_m[0] - 0.4 - 1.1 - 0.15, box.position_m[1], 1.0])
    gray = rig.gray()
    on_box = rig.labels() == OBSTACLE_LABEL_BASE
    assert on_box.mean() > 0.3  # the face fills a good part of the image
    assert gray[on_box].std() > 30.0  # texture, not a flat colour
    mask = np.where(on_box, 255, 0).astype(np.uint8)
    corners = cv2.goodFeaturesToTrack(gray, 300, 0.01, 7, mask=mask)
    assert corners is not None and len(corners) >= 150


def test_walls_floor_and_side_faces_are_lit(rig):
    # Looking diagonally at the box: its -x face, its -y side face, the floor and the walls.
    rig.place([-1.3, -2.9, 1.0], yaw_deg=45.0)
    gray = rig.gray().astype(float)
    labels = rig.labels()
    box = labels == OBSTACLE_LABEL_BASE
    floor, walls = labels == 1, labels == 2
    assert box.mean() > 0.05 and floor.mean() > 0.05 and walls.mean() > 0.05
    # No part of the scene is left black (the default headlight-only light would leave the
    # floor and grazing faces dark).
    assert gray[floor].mean() > 80.0
    assert gray[walls].mean() > 40.0
    # Both visible faces of the box are lit: split the box pixels at the vertical edge
    # between its -x and -y faces (the column of the edge's projection).
    b = rig.scenario.obstacles[0]
    edge_W = np.array([b.position_m[0] - 0.4, b.position_m[1] - 0.4, 1.0])
    X_WC = (rig.place([-1.3, -2.9, 1.0], yaw_deg=45.0) @ rig.X_BC).GetAsMatrix4()
    p_C = np.linalg.solve(X_WC, np.r_[edge_W, 1.0])[:3]
    u_edge = rig.intrinsics.project(p_C[None])[0, 0]
    columns = np.arange(gray.shape[1])[None, :].repeat(gray.shape[0], 0)
    left, right = box & (columns < u_edge - 3), box & (columns > u_edge + 3)
    assert left.sum() > 500 and right.sum() > 500
    assert gray[left].mean() > 60.0 and gray[right].mean() > 60.0


@pytest.mark.parametrize(
    ("p_WB", "yaw_deg"),
    [([-3.4, -1.5, 1.0], 0.0), ([-3.6, -1.0, 1.15], -10.0), ([-3.5, -2.3, 0.85], 15.0)],
)
def test_obstacle_appears_where_the_pinhole_model_predicts(rig, p_WB, yaw_deg):
    """The box's silhouette in the label image has the bounding box of its 8 corners
    projected with CameraIntrinsics and X_WC = X_WB X_BC (camera looks along body +x)."""
    box = rig.scenario.obstacles[0]
    X_WB = rig.place(p_WB, yaw_deg)
    X_WC = (X_WB @ rig.X_BC).GetAsMatrix4()
    half = 0.5 * np.asarray(box.size_m)
    signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij")).reshape(3, -1).T
    X_WO = obstacle_pose(box)
    corners_W = (signs * half) @ X_WO[:3, :3].T + X_WO[:3, 3]
    p_C = (corners_W - X_WC[:3, 3]) @ X_WC[:3, :3]
    assert np.all(p_C[:, 2] > 0.5)
    uv = rig.intrinsics.project(p_C)
    assert rig.intrinsics.in_image(uv, margin_px=2).all()
    rows, cols = np.nonzero(rig.labels() == OBSTACLE_LABEL_BASE)
    # Pixel centres inside the silhouette: min/max within about a pixel of the projection.
    measured = np.array([cols.min(), rows.min(), cols.max(), rows.max()], float)
    predicted = np.array([uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max()])
    np.testing.assert_allclose(measured, predicted, atol=1.5)


def test_held_outputs_and_depth():
    rig = Rig(CameraParams(depth=True, rate_hz=30.0))
    box = rig.scenario.obstacles[0]
    rig.place([-2.0, box.position_m[1], 1.0])
    before = rig.gray()  # rendered from the initial state
    simulator = Simulator(rig.diagram, rig.context)
    simulator.AdvanceTo(0.0)  # the holds sample at t = 0 (pre-update state), then the plant steps
    camera_context = rig.camera.GetMyContextFromRoot(rig.context)
    color = rig.camera.GetOutputPort("color_image").Eval(camera_context)
    depth = rig.camera.GetOutputPort("depth_image_32f").Eval(camera_context).data[:, :, 0]
    assert (color.width(), color.height()) == (752, 480)
    # The held image is the one rendered from the state at the sample time (pre-update).
    np.testing.assert_array_equal(cv2.cvtColor(color.data, cv2.COLOR_RGBA2GRAY), before)
    # Centre pixel: the box's -x face at x = -0.4, the camera at x = -2.0 + 0.15.
    assert depth[239:241, 375:377].mean() == pytest.approx(-0.4 - (-2.0 + 0.15), abs=2e-3)
    # Colour only by default: no depth port.
    assert not Rig().camera.HasOutputPort("depth_image_32f")


def test_vtk_camera_with_a_delay_outputs_its_images_later():
    """render_delay_s > 0 with VTK: the image of the scene at t_k (rendered then, in the
    simulation's thread) is output from t_k + render_delay_s on; the synchronous camera's."""
    box = obstacle_pose(load_scenario().obstacles[0])
    p_WB = [-2.0, float(box[1, 3]), 1.0]
    sync = Rig(CameraParams(renderer="vtk"))
    sync.place(p_WB)
    expected = sync.gray()
    delay = 0.02
    rig = Rig(CameraParams(render_delay_s=delay, renderer="vtk"))
    assert not rig.camera.HasOutputPort("depth_image_32f")
    rig.place(p_WB)
    simulator = Simulator(rig.diagram, rig.context)
    camera_context = rig.camera.GetMyContextFromRoot(rig.context)
    port = rig.camera.GetOutputPort("color_image")
    simulator.AdvanceTo(0.5 * delay)
    assert not port.Eval(camera_context).data.any()  # black before the first image is out
    simulator.AdvanceTo(delay + 1e-3)
    gray = cv2.cvtColor(port.Eval(camera_context).data, cv2.COLOR_RGBA2GRAY)
    np.testing.assert_array_equal(gray, expected)
    # The vehicle (rotors off) falls meanwhile; the next capture (t = 1/30 s) shows it lower,
    # but not before 1/30 s + delay.
    simulator.AdvanceTo(1.0 / 30.0 + 0.5 * delay)
    np.testing.assert_array_equal(
        cv2.cvtColor(port.Eval(camera_context).data, cv2.COLOR_RGBA2GRAY), expected
    )
    simulator.AdvanceTo(1.0 / 30.0 + delay + 1e-3)
    later = cv2.cvtColor(port.Eval(camera_context).data, cv2.COLOR_RGBA2GRAY)
    assert np.abs(later.astype(int) - expected.astype(int)).mean() > 0.5


class FallingBoxRig:
    """A camera fixed in the world looking at a free box that falls (a moving perception
    geometry, whose pose the camera must take at each capture)."""

    def __init__(self, params):
        builder = DiagramBuilder()
        self.plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 1e-3)
        body = self.plant.AddRigidBody("box", SpatialInertia.SolidBoxWithMass(1, 1, 1, 1))
        self.plant.RegisterVisualGeometry(
            body, RigidTransform(), Box(0.5, 0.5, 0.5), "box", [0.8, 0.4, 0.1, 1.0]
        )
        self.plant.Finalize()
        self.quad = self  # the Rig's interface below
        # Camera 2 m in front of the box, looking along +x (z_C = x_W, x_C = -y_W, y_C = -z_W).
        X_WC = RigidTransform(
            RotationMatrix(np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]])), [-2, 0, 0]
        )
        self.camera, _ = AddCamera(
            builder,
            plant=self.plant,
            scene_graph=scene_graph,
            body=self.plant.world_body(),
            X_BC=X_WC,
            params=params,
            hide_body=False,
        )
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()
        self.sensor = (
            None if params.render_delay_s else self.camera.GetSubsystemByName("rgbd_sensor")
        )

    def _sensor_context(self):
        return self.sensor.GetMyContextFromRoot(self.context)


@pytest.mark.parametrize("scene", ["room", "falling box"])
def test_background_gl_camera_outputs_the_synchronous_images_later(scene):
    """gl with render_delay_s > 0: the scene at each capture instant t_k, rendered in the
    camera's worker process, is output from t_k + render_delay_s on, pixel for pixel the
    synchronous camera's image of that instant; image_time says which instant. In the room
    the camera moves (on the falling vehicle); in the other scene the seen object does."""
    delay = 0.012
    if scene == "room":
        box = obstacle_pose(load_scenario().obstacles[0])
        rig = Rig(CameraParams(render_delay_s=delay))
        sync = Rig(CameraParams())
        rig.place([-2.0, float(box[1, 3]), 1.0])
        sync.place([-2.0, float(box[1, 3]), 1.0])
    else:
        small = dict(width_px=160, height_px=120)
        rig = FallingBoxRig(CameraParams(render_delay_s=delay, **small))
        sync = FallingBoxRig(CameraParams(**small))
    assert rig.camera.get_name() == "camera" and not rig.camera.HasOutputPort("depth_image_32f")
    # The same flight with the synchronous camera, whose hold gives the image of t_k from t_k
    # on; four captures, the fourth (t = 0.1 s) also an instant of the plant's 1 kHz step.
    simulator = Simulator(rig.diagram, rig.context)
    simulator.Initialize()
    sync_simulator = Simulator(sync.diagram, sync.context)
    sync_simulator.Initialize()
    camera_context = rig.camera.GetMyContextFromRoot(rig.context)
    sync_camera_context = sync.camera.GetMyContextFromRoot(sync.context)
    color = rig.camera.GetOutputPort("color_image")
    image_time = rig.camera.GetOutputPort("image_time")
    previous = None
    for k in range(4):  # the vehicle or the box falls: each capture differs from the last
        t_k = k / 30.0
        simulator.AdvanceTo(t_k + delay - 1e-4)
        if k == 0:  # black before the first image
            assert not color.Eval(camera_context).data.any()
            assert math.isnan(image_time.Eval(camera_context)[0])
        else:  # still the previous capture's image
            assert image_time.Eval(camera_context)[0] == pytest.approx((k - 1) / 30.0)
            np.testing.assert_array_equal(color.Eval(camera_context).data, previous)
        simulator.AdvanceTo(t_k + delay + 1e-4)
        assert image_time.Eval(camera_context)[0] == pytest.approx(t_k)
        got = color.Eval(camera_context).data.copy()
        sync_simulator.AdvanceTo(t_k + 1e-4)
        expected = sync.camera.GetOutputPort("color_image").Eval(sync_camera_context).data
        np.testing.assert_array_equal(got, expected)
        if previous is not None:
            assert np.abs(got.astype(int) - previous.astype(int)).mean() > 0.1
        previous = got


def test_a_render_worker_that_dies_stops_the_simulation_with_its_exit_code():
    """The background camera's render worker is a process: if it dies, the next delivery
    raises an error naming it and its exit code (never a stale or black image)."""
    from hapticnav.common.worker import WorkerError

    rig = FallingBoxRig(CameraParams(render_delay_s=0.012, width_px=160, height_px=120))
    simulator = Simulator(rig.diagram, rig.context)
    simulator.Initialize()
    simulator.AdvanceTo(0.05)  # two images delivered
    worker = rig.camera.worker()
    assert worker.pid != os.getpid()
    os.kill(worker.pid, signal.SIGKILL)
    with pytest.raises(WorkerError, match=r"render worker exited \(process \d+, exit code -9\)"):
        simulator.AdvanceTo(0.1)


def test_bad_camera_parameters_are_named():
    with pytest.raises(ConfigError, match=r"camera\.rate_hz: got 120"):
        CameraParams(rate_hz=120.0).validate()
    with pytest.raises(ConfigError, match=r"camera\.fov_y_deg"):
        CameraParams(fov_y_deg=0.0).validate()
    with pytest.raises(ConfigError, match=r"camera\.width_px"):
        CameraParams(width_px=3).validate()
    with pytest.raises(ConfigError, match=r"camera\.render_delay_s: got 0\.04; allowed: 0 <="):
        CameraParams(render_delay_s=0.04).validate()  # longer than the 33 ms period
    with pytest.raises(ConfigError, match=r"camera\.render_delay_s"):
        CameraParams(render_delay_s=-0.01).validate()
    # The perception's delay fits in the period with the render's and the 1 ms start.
    CameraParams(perception_delay_s=0.03).validate()
    with pytest.raises(ConfigError, match=r"camera\.perception_delay_s: got 0\.033; allowed: 0 <="):
        CameraParams(perception_delay_s=0.033).validate()
    with pytest.raises(ConfigError, match=r"camera\.perception_delay_s: got 0\.02; .*render_delay"):
        CameraParams(renderer="vtk", render_delay_s=0.02, perception_delay_s=0.02).validate()
    with pytest.raises(ConfigError, match=r"camera\.perception_delay_s"):
        CameraParams(perception_delay_s=-0.001).validate()


@pytest.mark.parametrize("name", ["default", "outdoor", "spiral", "live"])
def test_shipped_scenarios_render_lit_textured_images_in_the_render_worker(name):
    """Every shipped scenario renders with the gl engine in the camera's worker process, and its
    first image, from the start pose, is a lit, textured scene, output after the delay."""
    scenario = load_scenario(scenario_file(name))
    assert scenario.camera.renderer == "gl" and scenario.camera.render_delay_s > 0.0
    builder = DiagramBuilder()
    quad = AddQuadrotorPlant(builder, scenario)
    camera, _, _ = AddVehicleCamera(builder, quad, scenario.camera)
    assert isinstance(camera, BackgroundGlCamera)
    off = builder.AddSystem(ConstantVectorSource(np.zeros(4)))
    builder.Connect(off.get_output_port(), quad.rotor_saturation.get_input_port())
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    # The vehicle at its start, lifted to 1 m so the camera sees the room, not the floor only.
    p_WB = list(scenario.vehicle.initial_position_m[:2]) + [1.0]
    quad.plant.SetFreeBodyPose(
        quad.plant.GetMyMutableContextFromRoot(context), quad.body, RigidTransform(p_WB)
    )
    Simulator(diagram, context).AdvanceTo(scenario.camera.render_delay_s + 1e-4)
    rgba = camera.GetOutputPort("color_image").Eval(camera.GetMyContextFromRoot(context)).data
    gray = cv2.cvtColor(rgba, cv2.COLOR_RGBA2GRAY)
    assert gray.mean() > 20 and gray.std() > 10, (gray.mean(), gray.std())
