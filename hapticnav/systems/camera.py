"""The ``camera``: the vehicle's forward monocular camera (Drake ``RgbdSensor`` and holds, or
:class:`BackgroundGlCamera`).

Paper, "Camera Model" / "Experiments": 752 x 480 px, 71 x 49 deg field of view, up to 87 fps.
The render engine is ``params.renderer``:

- ``"vtk"``: Drake's ``RenderEngineVtk`` (headless, Mesa EGL on the CPU), the reference;
- ``"gl"``: :class:`hapticnav.render.engine.GlRenderEngine`, a lean OpenGL 3.3 engine behind
  the same Drake ``RenderEngine`` interface (boxes and cylinders, diffuse colours and
  textures, the same directional lights and anti-aliasing), cheaper per frame.

Both give the perception the same images to within the tolerances of
``tests/render/test_gl_engine.py``; ``benchmarks/bench_render.py`` measures both next to a
minimal OpenGL program drawing the same room (the floor of the render cost).

Each image is of the scene at a capture instant ``t_k = k / rate_hz`` (the pre-update state at
``t_k``, as every discrete sampler reads) and is output from ``t_k + params.render_delay_s``
on, until the next one. :func:`AddCamera` adds one subsystem named ``camera``:

- with the gl renderer and ``render_delay_s > 0``: a :class:`BackgroundGlCamera`, which renders
  in a process of its own while the simulation goes on (the same images, pixel for pixel);
- otherwise a small Diagram holding

  - ``rgbd_sensor``: a continuous Drake ``RgbdSensor`` on the vehicle body at ``X_BC`` (the
    Drake camera convention: x right, y down, z forward along the optical axis);
  - ``color_hold``: a ``ZeroOrderHold`` of the colour image at ``params.rate_hz`` (offset 0),
    so that one image is rendered per period, at ``t_k``, in the simulation's thread;
  - ``color_delay`` (only when ``render_delay_s > 0``): a second hold, offset by the delay,
    that outputs the image of ``t_k`` from ``t_k + render_delay_s`` on;
  - ``depth_hold`` and ``depth_delay`` (only when ``params.depth``): the same for the float32
    depth image.

Why not ``RgbdSensorDiscrete``: it always holds (and so renders) the depth images too, which
costs render time the perception does not use. Why not Drake's ``RgbdSensorAsync`` for VTK
(it renders on a C++ worker thread): with VTK on EGL it is not reliable here; in some rooms
VTK cannot make its context current on the worker thread ("Unable to eglMakeCurrent") and
every frame comes out empty. So VTK always renders in the simulation's thread, and a delay
only delays its output.

Exported ports of ``camera``:

- input ``geometry_query``: connect ``scene_graph.get_query_output_port()`` (done here).
- output ``color_image``: ``ImageRgba8U`` (width x height), the image captured at the last
  capture instant ``t_k <= t - render_delay_s``; before the first one a black image.
- output ``depth_image_32f``: ``ImageDepth32F`` (only with ``params.depth``), m.
- output ``image_time`` (the background camera only): the capture time of ``color_image``, s
  (NaN before the first).

Lighting: Drake's default VTK light is a single headlight, which leaves the floor and any face
seen at a grazing angle nearly black. :data:`LIGHTS` is a dim headlight plus two world
directional lights falling obliquely from above from two opposite horizontal diagonals, so
every wall, the floor and every side face of an obstacle is lit from at least one of them.

Timing contract for consumers (the ``perception`` system): an image read at time ``t`` was
captured at ``floor((t - render_delay_s) * rate_hz) / rate_hz``; a consumer updating at the
instants the image changes reads the *previous* image (pre-update values), so it must read the
image slightly after them and take the pose it sampled *at* the capture instant (see
``hapticnav.systems.perception``).
"""

from __future__ import annotations

import math
import weakref

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    ClippingRange,
    ColorRenderCamera,
    DepthRange,
    DepthRenderCamera,
    LightParameter,
    MakeRenderEngineVtk,
    QueryObject,
    RenderCameraCore,
    RenderEngineVtkParams,
    Rgba,
    Role,
    SceneGraph,
)
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import RigidBody
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ZeroOrderHold
from pydrake.systems.sensors import (
    CameraInfo,
    ImageDepth32F,
    ImageRgba8U,
    RgbdSensor,
)

from hapticnav.common.errors import ConfigError
from hapticnav.perception.camera_model import CameraIntrinsics, CameraParams
from hapticnav.systems.held import HeldByReference

#: Name of the render engine registered in SceneGraph for the camera, by ``params.renderer``.
RENDERER_NAMES = {"vtk": "camera_vtk", "gl": "camera_gl"}
#: The VTK engine's name (the reference renderer).
RENDERER_NAME = RENDERER_NAMES["vtk"]
#: The gl engine of each scene graph that has one (the background camera copies it).
_GL_ENGINES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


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
#: costs render time, hence three.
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


def AddCameraRenderer(
    scene_graph: SceneGraph, renderer: str = "vtk", *, antialiasing: bool = True
) -> str:
    """Adds the camera's render engine with :data:`LIGHTS` and a black background to
    ``scene_graph`` (once per kind) and returns its name (:data:`RENDERER_NAMES`).

    ``renderer``: "vtk" (Drake's headless ``RenderEngineVtk``) or "gl"
    (:class:`hapticnav.render.engine.GlRenderEngine`; raises ``UnsupportedGeometryError``
    naming the first perception geometry it cannot draw).

    ``antialiasing``: the gl engine's anti-aliasing pass (``CameraParams.antialiasing``; VTK
    always applies its own); the cameras of one scene graph share its engine, so a second
    camera that asks for the other setting is refused (``ConfigError``).
    """
    if renderer not in RENDERER_NAMES:
        raise ConfigError(
            f"camera.renderer: got {renderer!r}; allowed: one of {list(RENDERER_NAMES)}"
        )
    name = RENDERER_NAMES[renderer]
    if scene_graph.HasRenderer(name):
        engine = _GL_ENGINES.get(scene_graph)
        if renderer == "gl" and engine is not None and engine.antialiasing != antialiasing:
            raise ConfigError(
                f"camera.antialiasing: got {antialiasing!r} for a scene whose gl renderer draws "
                f"with antialiasing {engine.antialiasing!r}; allowed: the same setting for "
                "every camera of a scene graph (they share its engine)"
            )
        return name
    if renderer == "gl":
        from hapticnav.render.engine import AddGlRenderer, GlRenderEngine

        engine = GlRenderEngine(
            lights=LIGHTS, clear_rgb=(0.0, 0.0, 0.0), antialiasing=bool(antialiasing)
        )
        AddGlRenderer(scene_graph, name, engine)
        _GL_ENGINES[scene_graph] = engine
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
        params: rate, size, field of view, depth on/off, clipping (validated).
        name: the subsystem's name.
        hide_body: remove the perception role from ``body``'s own visual geometry, so the
            camera does not see the vehicle (with the Pelican model the camera sits inside the
            forward arm, whose end face would fill the image centre, and the front rotor disc
            would cross the top). Illustration (Meshcat) is unaffected.

    Returns:
        ``(camera, intrinsics)``: the camera (ports ``geometry_query``, ``color_image`` and,
        with depth, ``depth_image_32f``; see the module) and the pinhole intrinsics that
        describe its images exactly.

    Raises:
        ConfigError: on a bad ``params`` field.
        UnsupportedGeometryError: with the gl renderer, naming a perception geometry it cannot
            draw.
    """
    info, intrinsics = camera_info(params)
    if hide_body:
        inspector = scene_graph.model_inspector()
        for geometry_id in plant.GetVisualGeometriesForBody(body):
            if inspector.GetPerceptionProperties(geometry_id) is not None:
                scene_graph.RemoveRole(plant.get_source_id(), geometry_id, Role.kPerception)
    renderer = AddCameraRenderer(scene_graph, params.renderer, antialiasing=params.antialiasing)
    core = RenderCameraCore(
        renderer, info, ClippingRange(params.clip_near_m, params.clip_far_m), RigidTransform()
    )
    color = ColorRenderCamera(core, show_window=False)
    depth = DepthRenderCamera(core, DepthRange(params.depth_min_m, params.depth_max_m))
    parent_id = plant.GetBodyFrameIdOrThrow(body.index())
    period = 1.0 / params.rate_hz
    if params.render_delay_s > 0.0 and params.renderer == "gl":
        camera = builder.AddSystem(
            BackgroundGlCamera(_GL_ENGINES[scene_graph], parent_id, X_BC, core, params, intrinsics)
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
    inner.ExportOutput(
        _delayed(inner, color_hold, "color", params.render_delay_s, period), "color_image"
    )
    if params.depth:
        depth_hold = inner.AddSystem(
            ZeroOrderHold(
                period, AbstractValue.Make(ImageDepth32F(intrinsics.width, intrinsics.height))
            )
        )
        depth_hold.set_name("depth_hold")
        inner.Connect(sensor.depth_image_32F_output_port(), depth_hold.get_input_port())
        inner.ExportOutput(
            _delayed(inner, depth_hold, "depth", params.render_delay_s, period), "depth_image_32f"
        )
    camera = builder.AddSystem(inner.Build())
    camera.set_name(name)
    builder.Connect(scene_graph.get_query_output_port(), camera.GetInputPort("geometry_query"))
    return camera, intrinsics


def _delayed(builder, hold, kind: str, delay: float, period: float):
    """``hold``'s output, or (``delay`` > 0) a second hold ``{kind}_delay`` that samples it
    ``delay`` after each capture: the image of ``t_k`` from ``t_k + delay`` on."""
    if delay <= 0.0:
        return hold.get_output_port()
    later = builder.AddSystem(ZeroOrderHold(period, hold.get_output_port().Allocate(), delay))
    later.set_name(f"{kind}_delay")
    builder.Connect(hold.get_output_port(), later.get_input_port())
    return later.get_output_port()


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


class _RenderJobs(HeldByReference):
    """The background camera's capture in flight, held *by reference* in its abstract state
    (as ``hapticnav.systems.perception``'s pipeline: pydrake deep-copies Python state values
    at each unrestricted update)."""

    def __init__(self):
        self.pending = None  # the capture time of the frame the worker is drawing, or None

    def take(self, worker):
        """The pending frame's capture time once ``worker`` is done with it (its images then
        in ``worker.color`` / ``worker.depth``; re-raising its error), or None when there is
        none."""
        t, self.pending = self.pending, None
        if t is not None:
            worker.wait()
        return t


class BackgroundGlCamera(LeafSystem):
    """The camera with the gl renderer in a worker process (``camera.render_delay_s`` > 0).

    .. pydrake_system::

        name: camera
        input_ports:
        - geometry_query
        output_ports:
        - color_image
        - depth_image_32f
        - image_time

    At each capture instant ``t_k = k / rate_hz`` an unrestricted update reads the camera's pose
    ``X_WC = X_WB X_BC`` (and the pose of any moving perception geometry) from
    ``geometry_query`` -- the poses the synchronous camera's hold renders from, which is an
    unrestricted update too (at an instant that is also a plant step, both read the state before
    that step) -- and hands them to a :class:`hapticnav.render.worker.RenderWorker`, a process
    with a GL context of its own that draws what the scene's engine draws (its
    ``scene_description``); the simulation goes on meanwhile. At
    ``t_k + render_delay_s`` an unrestricted update takes the image (waiting for it if it is
    not done) and puts it on ``color_image``; ``image_time`` is then ``t_k``. So the images are
    the synchronous camera's, each output ``render_delay_s`` later. Before the first one the
    image is black and ``image_time`` NaN. ``depth_image_32f`` exists only with
    ``params.depth``. The port names are those of Drake's ``RgbdSensorAsync``, which does the
    same on a C++ thread (unreliable with VTK here, see the module).

    One simulation at a time per system (its render in flight is held by reference, as the
    perception's pipeline is); each ``Simulator.Initialize`` drops a capture in flight.

    Args:
        engine: the scene graph's ``GlRenderEngine`` (described for the render worker).
        parent_id: the frame id of the body the camera is fixed to.
        X_BC: the camera's pose in that body.
        core: the camera's ``RenderCameraCore`` (intrinsics, clipping).
        params: the camera (``render_delay_s`` > 0; validated by the caller).
        intrinsics: the images' size.
    """

    def __init__(self, engine, parent_id, X_BC: RigidTransform, core, params, intrinsics):
        super().__init__()
        from hapticnav.render.engine import pinhole_view

        if not params.render_delay_s > 0.0:
            raise ConfigError(
                f"camera.render_delay_s: got {params.render_delay_s!r}; allowed: > 0 for the "
                "background camera"
            )
        self._parent_id = parent_id
        self._X_BC = RigidTransform(X_BC)
        self._width, self._height = intrinsics.width, intrinsics.height
        self._depth = bool(params.depth)
        self._engine = engine
        self._view = pinhole_view(core)
        self._depth_range = (params.depth_min_m, params.depth_max_m) if self._depth else None
        self._worker = None  # started at the first initialisation (see _initialize)
        self.DeclareAbstractInputPort("geometry_query", AbstractValue.Make(QueryObject()))
        self._jobs = self.DeclareAbstractState(AbstractValue.Make(_RenderJobs()))
        self._color = self.DeclareAbstractState(
            AbstractValue.Make(ImageRgba8U(self._width, self._height))
        )
        self.DeclareStateOutputPort("color_image", self._color)
        if self._depth:
            self._depth_state = self.DeclareAbstractState(
                AbstractValue.Make(ImageDepth32F(self._width, self._height))
            )
            self.DeclareStateOutputPort("depth_image_32f", self._depth_state)
        # The capture time of the image on color_image (NaN before the first).
        self._image_time = self.DeclareDiscreteState([math.nan])
        self.DeclareStateOutputPort("image_time", self._image_time)
        period = 1.0 / params.rate_hz
        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
        # An unrestricted update, as the synchronous camera's hold samples its image: at a
        # capture instant that is also one of the plant's steps, both see the state before it.
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._capture)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, params.render_delay_s, self._deliver)

    def worker(self):
        """The render worker (started at the first call; one per system, so one simulation
        at a time)."""
        if self._worker is None:
            from hapticnav.render.worker import RenderWorker

            scene = self._engine.scene_description()
            self._worker = RenderWorker(scene, self._view, self._depth_range)
            # Also ended if this system is collected; stop_workers ends it and drops it (the
            # finalizer would hold it, and its shared memory, as long as the system lives).
            self._stop = weakref.finalize(self, self._worker.close)
            # (key, GeometryId) of the moving geometries, whose poses go with each frame.
            ids = {int(gid.get_value()): gid for gid in self._engine.dynamic_geometry_ids()}
            self._dynamic = [(key, ids[key]) for key in self._worker.dynamic_keys]
        return self._worker

    def wait_for_workers(self, context=None) -> None:
        """Waits until the render worker has built its renderer (a run calls it after
        ``Simulator.Initialize``, so that a paced session's clock starts with it ready)."""
        self.worker().wait_ready()

    def stop_workers(self, context=None) -> None:
        """Ends the render worker process (a later ``Simulator.Initialize`` starts another);
        ``context`` is unused (one worker per system). A run calls it when it ends."""
        worker, self._worker = self._worker, None
        if worker is not None:
            self._stop()  # worker.close(), and the finalizer lets go of it

    def _initialize(self, context, state):
        worker = self.worker()
        jobs = context.get_abstract_state(int(self._jobs)).get_value()
        if jobs.pending is not None:
            try:
                jobs.take(worker)
            except Exception:  # the previous simulation's render; it is not delivered
                pass
        state.get_mutable_abstract_state(int(self._jobs)).set_value(_RenderJobs())

    def _capture(self, context, state):
        query = self.get_input_port().Eval(context)
        # Composed as RgbdSensor composes it (RigidTransform products, the same rounding), so
        # that the images are its images to the last bit.
        X_WC = (query.GetPoseInWorld(self._parent_id) @ self._X_BC).GetAsMatrix4()
        worker = self.worker()
        poses = [(key, query.GetPoseInWorld(gid).GetAsMatrix4()) for key, gid in self._dynamic]
        jobs = context.get_abstract_state(int(self._jobs)).get_value()
        if jobs.pending is not None:  # not delivered (a forced update): superseded
            jobs.take(worker)
        worker.submit(X_WC, poses)
        jobs.pending = context.get_time()

    def _deliver(self, context, state):
        jobs = state.get_mutable_abstract_state(int(self._jobs)).get_value()
        worker = self.worker()
        t = jobs.take(worker)
        if t is None:
            return
        image = state.get_mutable_abstract_state(int(self._color)).get_mutable_value()
        np.copyto(image.mutable_data, worker.color)
        if self._depth:
            depth = state.get_mutable_abstract_state(int(self._depth_state)).get_mutable_value()
            np.copyto(depth.mutable_data, worker.depth)
        state.get_mutable_discrete_state(self._image_time).SetAtIndex(0, t)
