"""The ``camera``: the vehicle's forward monocular camera (Drake ``RgbdSensor``, or
``RgbdSensorAsync`` as an opt-in).

Paper, "Camera Model" / "Experiments": 752 x 480 px, 71 x 49 deg field of view, up to 87 fps.
The render engine is ``params.renderer``:

- ``"vtk"``: Drake's ``RenderEngineVtk`` (headless, Mesa EGL on the CPU), the reference;
- ``"gl"``: :class:`hapticnav.render.engine.GlRenderEngine`, a lean OpenGL 3.3 engine behind
  the same Drake ``RenderEngine`` interface (boxes and cylinders, diffuse colours and
  textures, the same directional lights and anti-aliasing), cheaper per frame.

Both give the perception the same images to within the tolerances of
``tests/render/test_gl_engine.py``; ``benchmarks/bench_render.py`` measures both next to a
minimal OpenGL program drawing the same room (the floor of the render cost).

With ``params.render_delay_s == 0`` :func:`AddCamera` adds one subsystem named ``camera``: a
small Diagram holding

- ``rgbd_sensor``: a continuous Drake ``RgbdSensor`` on the vehicle body at ``X_BC`` (the
  Drake camera convention: x right, y down, z forward along the optical axis);
- ``color_hold``: a ``ZeroOrderHold`` of the colour image at ``params.rate_hz`` (offset 0), so
  that one image is rendered per period, at the sample instant ``t_k = k / rate_hz``, from the
  scene's pose at ``t_k`` (the pre-update state at ``t_k``, as every discrete sampler reads);
- ``depth_hold`` (only when ``params.depth``): the same for the float32 depth image.

Why not ``RgbdSensorDiscrete``: it always holds (and so renders) the depth images too, which
costs render time the perception does not use. This diagram is ``RgbdSensorDiscrete`` with only
the holds that are asked for.

With ``params.render_delay_s > 0`` (an opt-in, VTK only) the ``camera`` is instead Drake's
``RgbdSensorAsync`` (same port names): it captures the scene at ``t_k`` and renders it on a
background C++ thread, so the render overlaps the control loop's Python blocks; the image of
``t_k`` is output from ``t_k + render_delay_s`` on (before the first one: an empty, zero-sized
image). Drake marks the class experimental and documents it for its glTF client engine; with
the VTK engine on EGL it is not reliable: in the default room it renders the synchronous
camera's images (``tests/systems/test_camera.py`` compares them), but in other rooms VTK
fails to make its context current on the worker thread ("Unable to eglMakeCurrent") and the
frames come out empty. The shipped scenarios therefore use ``render_delay_s: 0``. The gl
engine renders in the simulation's thread only (its Python code would run on Drake's worker
thread): ``CameraParams.validate`` refuses it with ``render_delay_s > 0``. The async camera
also has the outputs ``body_pose_in_world`` and ``image_time`` (the capture time of the image
on ``color_image``).

Exported ports of ``camera``:

- input ``geometry_query``: connect ``scene_graph.get_query_output_port()`` (done here).
- output ``color_image``: ``ImageRgba8U`` (width x height), the image captured at the last
  sample instant ``t_k <= t`` (async: ``t_k <= t - render_delay_s``). Before the first sample
  it is a black image (async: an empty one).
- output ``depth_image_32f``: ``ImageDepth32F`` (only with ``params.depth``), m.

Lighting: Drake's default VTK light is a single headlight, which leaves the floor and any face
seen at a grazing angle nearly black. :data:`LIGHTS` is a dim headlight plus two world
directional lights falling obliquely from above from two opposite horizontal diagonals, so
every wall, the floor and every side face of an obstacle is lit from at least one of them.

Timing contract for consumers (the ``perception`` system): an image read at time ``t`` was
captured at ``floor(t * rate_hz) / rate_hz``; a consumer updating at the same instants as the
hold reads the *previous* image (pre-update values), so it must read the image slightly after
the sample instant and take the pose it sampled *at* the instant (see
``hapticnav.systems.perception``).
"""

from __future__ import annotations

from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    ClippingRange,
    ColorRenderCamera,
    DepthRange,
    DepthRenderCamera,
    LightParameter,
    MakeRenderEngineVtk,
    RenderCameraCore,
    RenderEngineVtkParams,
    Rgba,
    Role,
    SceneGraph,
)
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import RigidBody
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import ZeroOrderHold
from pydrake.systems.sensors import (
    CameraInfo,
    ImageDepth32F,
    ImageRgba8U,
    RgbdSensor,
    RgbdSensorAsync,
)

from hapticnav.common.errors import ConfigError
from hapticnav.perception.camera_model import CameraIntrinsics, CameraParams

#: Name of the render engine registered in SceneGraph for the camera, by ``params.renderer``.
RENDERER_NAMES = {"vtk": "camera_vtk", "gl": "camera_gl"}
#: The VTK engine's name (the reference renderer).
RENDERER_NAME = RENDERER_NAMES["vtk"]


def _light(direction, intensity: float, frame: str = "world") -> LightParameter:
    return LightParameter(
        type="directional",
        color=Rgba(1.0, 1.0, 1.0, 1.0),
        intensity=intensity,
        direction=list(direction),
        frame=frame,
    )


#: Lights of the camera's render engine: a dim headlight (directional along the optical axis,
#: camera frame) and two world directional lights falling obliquely from above from opposite
#: horizontal diagonals, (+1, +1) and (-1, -1). A face with outward normal n is lit by a light
#: of direction d when n . d < 0: the floor by both, faces with normals -x or -y by the first,
#: +x or +y by the second, so every wall and every side face of an obstacle is lit. Each light
#: costs render time (measured here: 1 light ~50 ms, 6 lights ~68 ms per 752 x 480 frame on a
#: loaded machine), hence three.
LIGHTS = [
    _light([0.0, 0.0, 1.0], 0.4, frame="camera"),
    _light([1.0, 1.0, -1.2], 0.6),
    _light([-1.0, -1.0, -1.2], 0.6),
]


def camera_info(params: CameraParams) -> tuple[CameraInfo, CameraIntrinsics]:
    """Drake ``CameraInfo`` and our :class:`CameraIntrinsics` of ``params`` (the same numbers).

    Drake's ``CameraInfo(width, height, fov_y)`` would force ``fx = fy``; the paper's camera has
    71 x 49 deg over 752 x 480 px, i.e. ``fx = 376 / tan(35.5 deg) = 527.9`` px and ``fy = 240 /
    tan(24.5 deg) = 526.4`` px, so both focal lengths come from their own FOV and the principal
    point is the image centre ``((w - 1) / 2, (h - 1) / 2)`` (:meth:`CameraIntrinsics.from_fov`).
    """
    params.validate("camera")
    intrinsics = params.intrinsics()
    info = CameraInfo(
        width=intrinsics.width,
        height=intrinsics.height,
        focal_x=intrinsics.fx,
        focal_y=intrinsics.fy,
        center_x=intrinsics.cx,
        center_y=intrinsics.cy,
    )
    return info, intrinsics


#: The vehicle model's frame of the camera (x right, y down, z forward).
CAMERA_FRAME = "camera_optical"


def AddCameraRenderer(scene_graph: SceneGraph, renderer: str = "vtk") -> str:
    """Adds the camera's render engine with :data:`LIGHTS` and a black background to
    ``scene_graph`` (once per kind) and returns its name (:data:`RENDERER_NAMES`).

    ``renderer``: "vtk" (Drake's headless ``RenderEngineVtk``) or "gl"
    (:class:`hapticnav.render.engine.GlRenderEngine`; raises ``UnsupportedGeometryError``
    naming the first perception geometry it cannot draw).
    """
    if renderer not in RENDERER_NAMES:
        raise ConfigError(
            f"camera.renderer: got {renderer!r}; allowed: one of {list(RENDERER_NAMES)}"
        )
    name = RENDERER_NAMES[renderer]
    if scene_graph.HasRenderer(name):
        return name
    if renderer == "gl":
        from hapticnav.render.engine import AddGlRenderer, GlRenderEngine

        engine = GlRenderEngine(lights=LIGHTS, clear_rgb=(0.0, 0.0, 0.0))
        AddGlRenderer(scene_graph, name, engine)
    else:
        if scene_graph.HasRenderer(RENDERER_NAMES["gl"]):
            raise ConfigError(
                "camera.renderer: got 'vtk' in a scene whose perception geometry the gl "
                "renderer has taken; allowed: one renderer kind per scene graph"
            )
        scene_graph.AddRenderer(
            name,
            MakeRenderEngineVtk(
                RenderEngineVtkParams(lights=LIGHTS, default_clear_color=[0.0, 0.0, 0.0])
            ),
        )
    return name


def AddCamera(
    builder: DiagramBuilder,
    *,
    plant: MultibodyPlant,
    scene_graph: SceneGraph,
    body: RigidBody,
    X_BC: RigidTransform,
    params: CameraParams,
    name: str = "camera",
    hide_body: bool = True,
) -> tuple[Diagram, CameraIntrinsics]:
    """Adds the ``camera`` subsystem (see the module docstring) and connects its query input.

    Args:
        builder: the builder that holds ``plant`` and ``scene_graph``.
        plant: the (finalised or not) plant; ``body`` must be registered with ``scene_graph``.
        scene_graph: the scene graph; the render engine of ``params.renderer`` is added
            (:func:`AddCameraRenderer`) if it has none of that name. The gl engine takes the
            scene's perception geometry over, so it must be the only renderer.
        body: the vehicle body B the camera is fixed to.
        X_BC: pose of the camera frame C (x right, y down, z forward) in B; for the Pelican
            model ``X_BC = RigidTransform(RollPitchYaw(-pi/2, 0, -pi/2), [0.15, 0, 0])``
            (the model's ``camera_optical`` frame).
        params: rate, size, field of view, depth on/off, clipping (validated here).
        name: the subsystem's name.
        hide_body: remove the perception role from ``body``'s own visual geometry, so the
            camera does not see the vehicle (with the Pelican model the camera sits inside the
            forward arm, whose end face would fill the image centre, and the front rotor disc
            would cross the top). Illustration (Meshcat) is unaffected.

    Returns:
        ``(camera, intrinsics)``: the camera Diagram (ports ``geometry_query``,
        ``color_image`` and, with depth, ``depth_image_32f``) and the pinhole intrinsics that
        describe its images exactly.

    Raises:
        ConfigError: on a bad ``params`` field (among them the gl renderer with
            ``render_delay_s > 0``).
        UnsupportedGeometryError: with the gl renderer, naming a perception geometry it cannot
            draw.
    """
    info, intrinsics = camera_info(params)
    if hide_body:
        inspector = scene_graph.model_inspector()
        for geometry_id in plant.GetVisualGeometriesForBody(body):
            if inspector.GetPerceptionProperties(geometry_id) is not None:
                scene_graph.RemoveRole(plant.get_source_id(), geometry_id, Role.kPerception)
    renderer = AddCameraRenderer(scene_graph, params.renderer)
    core = RenderCameraCore(
        renderer, info, ClippingRange(params.clip_near_m, params.clip_far_m), RigidTransform()
    )
    color = ColorRenderCamera(core, show_window=False)
    depth = DepthRenderCamera(core, DepthRange(params.depth_min_m, params.depth_max_m))
    parent_id = plant.GetBodyFrameIdOrThrow(body.index())
    period = 1.0 / params.rate_hz
    if params.render_delay_s > 0.0:
        camera = builder.AddSystem(
            RgbdSensorAsync(
                scene_graph,
                parent_id,
                X_BC,
                params.rate_hz,
                0.0,
                params.render_delay_s,
                color,
                depth if params.depth else None,
            )
        )
        camera.set_name(name)
        builder.Connect(scene_graph.get_query_output_port(), camera.get_input_port())
        return camera, intrinsics

    inner = DiagramBuilder()
    sensor = inner.AddSystem(RgbdSensor(parent_id, X_BC, color, depth))
    sensor.set_name("rgbd_sensor")
    inner.ExportInput(sensor.query_object_input_port(), "geometry_query")
    color_hold = inner.AddSystem(
        ZeroOrderHold(period, AbstractValue.Make(ImageRgba8U(intrinsics.width, intrinsics.height)))
    )
    color_hold.set_name("color_hold")
    inner.Connect(sensor.color_image_output_port(), color_hold.get_input_port())
    inner.ExportOutput(color_hold.get_output_port(), "color_image")
    if params.depth:
        depth_hold = inner.AddSystem(
            ZeroOrderHold(
                period, AbstractValue.Make(ImageDepth32F(intrinsics.width, intrinsics.height))
            )
        )
        depth_hold.set_name("depth_hold")
        inner.Connect(sensor.depth_image_32F_output_port(), depth_hold.get_input_port())
        inner.ExportOutput(depth_hold.get_output_port(), "depth_image_32f")
    camera = builder.AddSystem(inner.Build())
    camera.set_name(name)
    builder.Connect(scene_graph.get_query_output_port(), camera.GetInputPort("geometry_query"))
    return camera, intrinsics


def AddVehicleCamera(
    builder: DiagramBuilder, quad, params: CameraParams
) -> tuple[Diagram, CameraIntrinsics, RigidTransform]:
    """The ``camera`` subsystem (:func:`AddCamera`) on the vehicle's :data:`CAMERA_FRAME`
    frame, or the one ``builder`` already has (the visual odometry and the perception share
    it).

    Args:
        quad: the vehicle's handles (``hapticnav.systems.quadrotor.AddQuadrotorPlant``).
        params: the camera (``scenario.camera``).

    Returns:
        ``(camera, intrinsics, X_BC)``: as :func:`AddCamera`, and the camera frame's pose in
        the vehicle body.
    """
    frame = quad.plant.GetFrameByName(CAMERA_FRAME, quad.model_instance)
    X_BC = frame.GetFixedPoseInBodyFrame()
    if builder.HasSubsystemNamed("camera"):
        return builder.GetMutableSubsystemByName("camera"), params.intrinsics(), X_BC
    camera, intrinsics = AddCamera(
        builder,
        plant=quad.plant,
        scene_graph=quad.scene_graph,
        body=quad.body,
        X_BC=X_BC,
        params=params,
    )
    return camera, intrinsics, X_BC
