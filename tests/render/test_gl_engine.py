"""The gl engine behind Drake's RenderEngine: the same images as VTK, the same map, and a
clear refusal of what it cannot draw.

Both engines render the default room through SceneGraph and the camera's RgbdSensor from the
same poses. The colour images agree in mean brightness and colour, in the number of Canny edge
pixels and of Shi-Tomasi corners (what the perception tracks), and the label images agree
pixel for pixel away from object boundaries (same geometry, same projection)."""

import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from pydrake.geometry import (
    Box,
    GeometryInstance,
    PerceptionProperties,
    RenderLabel,
    Rgba,
    SceneGraph,
    Sphere,
)
from pydrake.math import RigidTransform

from hapticnav.common.errors import ConfigError
from hapticnav.perception.camera_model import CameraParams
from hapticnav.render.engine import UnsupportedGeometryError
from hapticnav.systems.camera import AddCameraRenderer

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "systems"))
from test_camera import Rig  # noqa: E402

# (p_WB m, yaw deg): the start, along and across the box, the cylinder, a corner of the room,
# the target, a near-blank wall.
POSES = [
    ([-3.5, 0.0, 1.2], 0.0),
    ([-1.6, -2.3, 1.0], 0.0),
    ([-1.6, -1.0, 1.0], 10.0),
    ([0.5, 1.5, 1.3], -60.0),
    ([1.0, 0.25, 1.2], 0.0),
    ([-2.0, 2.0, 0.6], -20.0),
    ([2.4, 0.4, 1.2], 0.0),
    ([1.0, -2.5, 1.5], 30.0),
]
# Tolerances (measured: means within 0.1 grey level, edges within 6 %, corners within 15 %
# where there are more than 100; the engines differ in their anti-aliasing filter).
MEAN_TOL = 1.5  # grey levels, and per colour channel
EDGE_REL_TOL = 0.10
CORNER_REL_TOL, CORNER_ABS_TOL = 0.25, 20
LABEL_AGREEMENT = 0.99


def _stats(rgba):
    gray = cv2.cvtColor(rgba, cv2.COLOR_RGBA2GRAY)
    corners = cv2.goodFeaturesToTrack(gray, 1000, 0.01, 8)
    edges = int((cv2.Canny(gray, 50, 150) > 0).sum())
    return rgba[..., :3].reshape(-1, 3).mean(axis=0), 0 if corners is None else len(corners), edges


@pytest.fixture(scope="module")
def rigs():
    return {r: Rig(CameraParams(renderer=r)) for r in ("vtk", "gl")}


def _render(rig, p, yaw):
    rig.place(p, yaw)
    return rig.sensor.color_image_output_port().Eval(rig._sensor_context()).data.copy()


@pytest.mark.parametrize("p_WB, yaw_deg", POSES)
def test_gl_images_match_vtk(rigs, p_WB, yaw_deg):
    vtk = _stats(_render(rigs["vtk"], p_WB, yaw_deg))
    gl = _stats(_render(rigs["gl"], p_WB, yaw_deg))
    assert np.all(np.abs(gl[0] - vtk[0]) <= MEAN_TOL), (vtk[0], gl[0])
    assert abs(gl[2] - vtk[2]) <= EDGE_REL_TOL * vtk[2], (vtk[2], gl[2])
    assert abs(gl[1] - vtk[1]) <= max(CORNER_REL_TOL * vtk[1], CORNER_ABS_TOL), (vtk[1], gl[1])


def _label_agreement(a, b):
    # Away from boundaries: a pixel counts where its 3 x 3 neighbourhood has one label in a.
    a = a.astype(np.int32)
    interior = cv2.dilate(a.astype(np.float32), np.ones((3, 3))) == cv2.erode(
        a.astype(np.float32), np.ones((3, 3))
    )
    return float(np.mean(a[interior] == b[interior]))


@pytest.mark.parametrize("p_WB, yaw_deg", POSES[:4])
def test_gl_labels_match_vtk_pixel_for_pixel(rigs, p_WB, yaw_deg):
    labels = {}
    for r, rig in rigs.items():
        rig.place(p_WB, yaw_deg)
        labels[r] = rig.labels()
    assert _label_agreement(labels["vtk"], labels["gl"]) >= LABEL_AGREEMENT


def _labels_of_the_vehicle_from_the_world(renderer, X_WB):
    """Labels of a camera fixed in the world 2.5 m in front of the vehicle, looking at it,
    with the vehicle's opaque geometry visible (its translucent rotor discs, which the gl
    engine refuses, taken out of the camera's view) and the vehicle at ``X_WB``."""
    from pydrake.geometry import Role
    from pydrake.systems.framework import DiagramBuilder

    from hapticnav.config.scenario import load_scenario
    from hapticnav.perception.camera_model import look_at
    from hapticnav.systems.camera import AddCamera
    from hapticnav.systems.quadrotor import AddQuadrotorPlant

    builder = DiagramBuilder()
    quad = AddQuadrotorPlant(builder, load_scenario())
    plant, scene_graph = quad.plant, quad.scene_graph
    inspector = scene_graph.model_inspector()
    for gid in plant.GetVisualGeometriesForBody(quad.body):
        props = inspector.GetPerceptionProperties(gid)
        if props is not None and props.GetProperty("phong", "diffuse").a() < 1.0:
            scene_graph.RemoveRole(plant.get_source_id(), gid, Role.kPerception)
    camera, _ = AddCamera(
        builder,
        plant=plant,
        scene_graph=scene_graph,
        body=plant.world_body(),
        X_BC=RigidTransform(look_at([-2.5, 0.0, 1.3], [0.0, 0.0, 1.0])),
        params=CameraParams(renderer=renderer),
        hide_body=False,
    )
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant.SetFreeBodyPose(plant.GetMyMutableContextFromRoot(context), quad.body, X_WB)
    sensor = camera.GetSubsystemByName("rgbd_sensor")
    image = sensor.label_image_output_port().Eval(sensor.GetMyContextFromRoot(context))
    return image.data[:, :, 0].copy()


def test_moving_geometry_follows_its_body():
    """The vehicle's geometry moves with its body: the gl engine poses it through
    SceneGraph's pose updates (in the engine's clone in the diagram's context), as VTK does."""
    from pydrake.math import RollPitchYaw

    seen = []
    for X_WB in (
        RigidTransform([0.0, 0.0, 1.0]),
        RigidTransform(RollPitchYaw(0.3, 0.0, 0.8), [0.1, 0.3, 1.2]),
    ):
        labels = {r: _labels_of_the_vehicle_from_the_world(r, X_WB) for r in ("vtk", "gl")}
        # The hub sits at the image centre; its label is its body index (1, the plant's
        # default, which is also the floor's): the mask is the vehicle plus the floor.
        vehicle = labels["vtk"] == labels["vtk"][240, 376]
        assert vehicle.mean() > 0.002
        assert _label_agreement(labels["vtk"], labels["gl"]) >= LABEL_AGREEMENT
        seen.append(vehicle)
    assert np.mean(seen[0] != seen[1]) > 0.001  # it moved in the image


@pytest.mark.parametrize("antialiasing", [True, False])
def test_flight_map_on_the_gl_engine_is_precise(antialiasing):
    """The perception's map from a 2.5 s flight past the box, rendered by the gl engine, with
    its anti-aliasing pass (VTK's images) and without it (staircase edges)."""
    from perception_flight import fly, target_gray

    from hapticnav.config.scenario import load_scenario
    from hapticnav.perception.groundtruth import map_precision_recall
    from hapticnav.perception.occupancy import CubeState
    from hapticnav.world.geometry import true_surface_keys

    start, end = [-1.6, -2.3, 1.0], [-1.6, -0.7, 1.0]
    scenario = load_scenario(overrides=[f"vehicle.initial_position_m={start}"])
    flight = fly(
        scenario,
        start,
        end,
        2.5,
        target_image=target_gray(scenario),
        camera_params=CameraParams(renderer="gl", antialiasing=antialiasing),
    )
    occupancy = flight.output("map")
    assert occupancy.counts()[CubeState.OBSTACLE] >= 80, occupancy.counts()
    precision, _ = map_precision_recall(occupancy, true_surface_keys(scenario, 0.1))
    assert precision >= 0.95


# The anti-aliasing pass's test for an edge (hapticnav.render.gl): the luminance range over a
# pixel and its four diagonal neighbours against max(1/16, max / 8).
_LUMA = np.array([0.299, 0.587, 0.114])


def _may_be_smoothed(rgba, slack=0.9):
    """Pixels whose luminance range over themselves and their diagonal neighbours reaches
    ``slack`` times the pass's threshold (the pass leaves every other pixel as it is)."""
    luma = np.pad(rgba[..., :3] @ _LUMA / 255.0, 1, mode="edge")
    stack = [luma[1:-1, 1:-1]] + [
        luma[1 + dy : luma.shape[0] - 1 + dy, 1 + dx : luma.shape[1] - 1 + dx]
        for dy in (-1, 1)
        for dx in (-1, 1)
    ]
    low, high = np.min(stack, axis=0), np.max(stack, axis=0)
    return high - low >= slack * np.maximum(1.0 / 16.0, high / 8.0)


def test_without_antialiasing_only_edge_pixels_change(rigs):
    """``camera.antialiasing: false`` leaves out the pass and nothing else: the image is the
    colour pass's, which differs from the anti-aliased one only at pixels the pass smooths
    (edges: 6-10 % of these images), with the same mean, and the Canny edges and the corners
    the perception tracks within the tolerances the gl engine meets against VTK."""
    aliased = Rig(CameraParams(renderer="gl", antialiasing=False))
    for p_WB, yaw_deg in POSES[:4]:
        smooth = _render(rigs["gl"], p_WB, yaw_deg)
        rough = _render(aliased, p_WB, yaw_deg)
        changed = np.any(smooth != rough, axis=2)
        assert 0.002 < changed.mean() < 0.15, changed.mean()
        assert not np.any(changed & ~_may_be_smoothed(rough))
        s, r = _stats(smooth), _stats(rough)
        assert np.all(np.abs(s[0] - r[0]) <= 0.5), (s[0], r[0])
        assert abs(r[2] - s[2]) <= EDGE_REL_TOL * s[2], (s[2], r[2])
        assert abs(r[1] - s[1]) <= max(CORNER_REL_TOL * s[1], CORNER_ABS_TOL), (s[1], r[1])


def test_antialiasing_is_checked():
    with pytest.raises(ConfigError, match=r"camera\.antialiasing: got 'yes'; allowed: true or"):
        CameraParams(antialiasing="yes").validate()
    with pytest.raises(ConfigError, match=r"camera\.antialiasing: got False with camera\.rend"):
        CameraParams(renderer="vtk", antialiasing=False).validate()
    CameraParams(renderer="gl", antialiasing=False).validate()
    # The cameras of a scene share its engine, so they share its setting.
    scene_graph = _scene(Box(1, 1, 1), _props())
    AddCameraRenderer(scene_graph, "gl", antialiasing=False)
    AddCameraRenderer(scene_graph, "gl", antialiasing=False)
    with pytest.raises(ConfigError, match=r"camera\.antialiasing: got True for a scene whose"):
        AddCameraRenderer(scene_graph, "gl", antialiasing=True)


def _scene(shape, props):
    scene_graph = SceneGraph()
    source = scene_graph.RegisterSource("test")
    instance = GeometryInstance(RigidTransform(), shape, "odd_thing")
    instance.set_perception_properties(props)
    scene_graph.RegisterAnchoredGeometry(source, instance)
    return scene_graph


def _props(**phong):
    props = PerceptionProperties()
    props.AddProperty("label", "id", RenderLabel(5))
    for name, value in phong.items():
        props.AddProperty("phong", name, value)
    return props


def test_unsupported_geometry_is_refused_by_name(tmp_path):
    with pytest.raises(UnsupportedGeometryError, match=r"'odd_thing'.*Sphere.*Box, Cylinder"):
        AddCameraRenderer(_scene(Sphere(0.5), _props()), "gl")

    transparent = _props(diffuse=Rgba(1.0, 1.0, 1.0, 0.5))
    with pytest.raises(UnsupportedGeometryError, match=r"'odd_thing'.*alpha 0.5"):
        AddCameraRenderer(_scene(Box(1, 1, 1), transparent), "gl")
    missing = _props(diffuse_map=str(tmp_path / "missing.png"))
    with pytest.raises(UnsupportedGeometryError, match=r"'odd_thing'.*missing.png"):
        AddCameraRenderer(_scene(Box(1, 1, 1), missing), "gl")
    # One renderer kind per scene: the gl engine takes the perception geometry over.
    scene_graph = _scene(Box(1, 1, 1), _props())
    AddCameraRenderer(scene_graph, "gl")
    with pytest.raises(ConfigError, match="camera.renderer"):
        AddCameraRenderer(scene_graph, "vtk")


def test_renderer_names_are_checked():
    with pytest.raises(ConfigError, match=r"camera\.renderer: got 'opengl'; allowed"):
        CameraParams(renderer="opengl").validate()
    CameraParams(renderer="gl").validate()
    CameraParams(renderer="gl", render_delay_s=0.02).validate()  # the background camera
