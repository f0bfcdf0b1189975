"""The ``perception`` block: the Drake wrapper of :class:`hapticnav.perception.PerceptionPipeline`.

The algorithms (keyframes, LK + USAC matching, triangulation, occupancy map, target) live in
:mod:`hapticnav.perception` with no Drake import; this LeafSystem only feeds them posed
grayscale images at the camera's rate and publishes the map and the target estimate.
"""

from __future__ import annotations

import time

import cv2
import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageRgba8U

from hapticnav.common.run_schema import PERCEPTION_DIAGNOSTICS_LABELS, TARGET_ESTIMATE_LABELS
from hapticnav.perception.camera_model import CameraIntrinsics
from hapticnav.perception.occupancy import CubeState, OccupancyMap
from hapticnav.perception.params import PerceptionParams
from hapticnav.perception.pipeline import FrameDiagnostics, PerceptionPipeline
from hapticnav.perception.worker import PipelineWorker
from hapticnav.systems.held import HeldByReference

# Layout of the discrete "capture" state: [t, qw, qx, qy, qz, x, y, z, sigma_p, sigma_th,
# valid].
_CAPTURE_SIZE = 11


class _PipelineHolder(HeldByReference):
    """Holds the mutable pipeline *by reference* in the abstract state.

    pydrake deep-copies a Python abstract state value twice per unrestricted update (into the
    scratch state and back; measured here) and the pipeline holds up to 60 keyframe images, so
    a real copy would cost milliseconds per frame. The holder's ``__deepcopy__`` returns itself:
    the pipeline is updated in place. Each ``Simulator.Initialize`` installs a fresh holder (an
    initialization event), so simulations do not share a map; clones of one initialised
    context do share it.
    """

    def __init__(self, pipeline: PerceptionPipeline | PipelineWorker | None = None):
        self.pipeline = pipeline
        # A frame being processed by the worker process (``publish_delay_s`` > 0): its
        # PendingFrame, whose result is ``(diagnostics, capture time, wall ms, CPU ms)``.
        self.pending = None

    def wait(self):
        """The pending frame's result (None if there is none); the pipeline is idle after."""
        pending, self.pending = self.pending, None
        return None if pending is None else pending.result()


def _as_rigid_transform(X, name: str) -> RigidTransform:
    if isinstance(X, RigidTransform):
        return X
    array = np.asarray(X, dtype=float)
    if array.shape != (4, 4) or not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be a RigidTransform or a finite 4x4 matrix; got {X!r}")
    R = array[:3, :3]
    if np.max(np.abs(R.T @ R - np.eye(3))) > 1e-6 or abs(np.linalg.det(R) - 1.0) > 1e-6:
        raise ValueError(f"{name} must be a rigid transform (orthonormal R, det 1)")
    return RigidTransform(array)


class Perception(LeafSystem):
    """Obstacle map and target estimate from the camera images and the vehicle's pose.

    .. pydrake_system::

        name: perception
        input_ports:
        - color_image
        - vehicle_state
        - pose_sigma (optional)
        output_ports:
        - map
        - target_estimate
        - diagnostics

    - ``color_image`` (abstract ``ImageRgba8U``, width x height of ``intrinsics``): the
      ``camera``'s held image (``hapticnav.systems.camera.AddCamera``), converted to gray with
      ``cv2.cvtColor``.
    - ``vehicle_state`` (13): ``[q_WB (w, x, y, z), p_WB, w_WB, v_WB]`` — the layout of the
      plant's state output for the vehicle and of the ``low_level_controller``'s input; only
      the pose is used. The builder connects the odometry's estimate (or the plant's state
      with ``odometry.pose_source: ground_truth``).
      The camera pose is ``X_WC = X_WB X_BC`` with the constant ``X_BC`` given here.
    - ``pose_sigma`` (2, optional): ``[position std m, attitude std rad]`` of that pose (the
      ``odometry``'s ``pose_sigma``), sampled with it; each keyframe pair's points are weighed
      by its two poses' (``perception.triangulation.pose_uncertainty``). Unconnected: the
      pose is exact (the plant's state, ``odometry.pose_source: ground_truth`` or
      ``odometry.feedback: truth``).
    - ``map`` (abstract ``OccupancyMap``): a read-only snapshot of the pipeline's map
      (``OccupancyMap.snapshot``), renewed when it changes (same ``version`` number as the
      pipeline's map; consumers cache on it).
    - ``target_estimate`` (5): ``[x, y, z, valid, n_rays]``; position in W, m (zeros while
      ``valid`` is 0), the number of observation rays in the estimate.
    - ``diagnostics`` (``run_schema.PERCEPTION_DIAGNOSTICS_LABELS``): per-frame counts and times
      of the last processed frame, and the map's cube counts per state.

    Timing (image and pose synchronised, paper: "synchronized with the odometry"). The camera
    holds an image rendered from the scene at each sample instant ``t_k = offset + k / rate``.
    Discrete samplers in Drake read pre-update values, so a block updating *at* ``t_k`` would
    read the image of ``t_(k-1)`` with the pose of ``t_k`` (33 ms of motion at 30 Hz). Here:

    1. at ``t_k`` an unrestricted update samples ``vehicle_state`` into the ``capture`` state —
       the same pre-update state the camera's hold (an unrestricted update too) renders from at
       ``t_k``. Not a discrete update: at an instant that is also one of the plant's steps, a
       discrete update reads the plant's state *after* that step (Drake's discrete
       ``MultibodyPlant`` with sampled output ports), 1 ms later than the image, on every
       third frame at 30 Hz against the plant's 1 kHz;
    2. at ``t_k + processing_delay_s`` an unrestricted update reads the image (now the one
       captured at ``t_k``), pairs it with the sampled pose, and runs the pipeline with
       ``time_s = t_k``. The outputs change at ``t_k + processing_delay_s``.

    3. with ``publish_delay_s`` > 0 the pipeline runs in a worker process of its own instead
       (:class:`hapticnav.perception.worker.PipelineWorker`), from ``t_k +
       processing_delay_s`` on, while the simulation goes on; its outputs change at ``t_k +
       processing_delay_s + publish_delay_s`` (the simulation waits there for a frame not
       done yet). The results are those of the synchronous step to the bit, published later:
       the perception overlaps the control loop. A process, not a thread: a thread would
       hold the interpreter lock for the pipeline's Python parts, and the control loop's
       Python callbacks would wait for it (see the worker module).

    ``rate_hz`` and ``capture_offset_s`` must be the camera's (the builder passes
    ``scenario.camera.rate_hz``). With the background camera (``camera.render_delay_s``
    > 0: the image of ``t_k`` is output from ``t_k + render_delay_s`` on) the processing delay
    must be longer than the render delay; the builder passes ``render_delay_s + 1 ms``.

    The pipeline's state (keyframes, map, rays) is abstract state held by reference (see
    ``_PipelineHolder``) and is fresh after each ``Simulator.Initialize`` (in background mode
    a new worker process; the previous one stops when its holder is dropped); :meth:`pipeline`
    returns it.

    Args:
        intrinsics: the camera's pinhole intrinsics (the ``AddCamera`` return value).
        X_BC: pose of the camera frame in the vehicle body frame (RigidTransform or 4x4).
        params: the pipeline's parameters (scenario ``perception``; validated).
        rate_hz: the camera rate, Hz (paper: 30 Hz processed, up to 87 fps).
        target_image: uint8 grayscale image of the target to search for, or None (no
            target search). Give it even when the room has no target: the detector then
            reports none.
        target_size_m: (width, height) m of the physical target, or None: with it each
            detection also gives the target's range (see ``PerceptionPipeline``).
        room_size_m: the room's inner size [x, y, z] m, or None: points on its walls and
            ceiling are not mapped (``occupancy.wall_margin_m``, see ``PerceptionPipeline``).
        capture_offset_s: the camera's first sample time, s.
        processing_delay_s: time from capture to the pipeline update, s, in
            (0, 1 / rate_hz); the map and estimate appear this long after the capture.
        publish_delay_s: 0 (the default): the pipeline runs in the simulation's thread at
            ``t_k + processing_delay_s``. > 0: it runs in a worker process from then on and
            the outputs change this much later (``processing_delay_s + publish_delay_s <
            1 / rate_hz``); ``diagnostics.ms_total`` and ``cpu_ms_total`` are then the
            worker's own times (its CPU time counting OpenCV's threads).
    """

    def __init__(
        self,
        *,
        intrinsics: CameraIntrinsics,
        X_BC,
        params: PerceptionParams | None = None,
        rate_hz: float = 30.0,
        target_image: np.ndarray | None = None,
        target_size_m=None,
        room_size_m=None,
        capture_offset_s: float = 0.0,
        processing_delay_s: float = 1e-3,
        publish_delay_s: float = 0.0,
    ):
        super().__init__()
        if not isinstance(intrinsics, CameraIntrinsics):
            raise ValueError(f"intrinsics must be CameraIntrinsics; got {type(intrinsics)}")
        params = params if params is not None else PerceptionParams()
        if not isinstance(params, PerceptionParams):
            raise ValueError(f"params must be PerceptionParams; got {type(params)}")
        if not (np.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz must be a finite number > 0; got {rate_hz!r}")
        period = 1.0 / float(rate_hz)
        if not (np.isfinite(capture_offset_s) and capture_offset_s >= 0):
            raise ValueError(f"capture_offset_s must be >= 0; got {capture_offset_s!r}")
        if not (0.0 < processing_delay_s < period):
            raise ValueError(
                f"processing_delay_s must be in (0, {period}) s (one camera period); "
                f"got {processing_delay_s!r}"
            )
        if not (
            np.isfinite(publish_delay_s) and 0.0 <= publish_delay_s < period - processing_delay_s
        ):
            raise ValueError(
                f"publish_delay_s must be in [0, {period - processing_delay_s}) s (the rest of "
                f"the camera period after processing_delay_s); got {publish_delay_s!r}"
            )
        if target_image is not None:
            target_image = np.asarray(target_image)
            if target_image.dtype != np.uint8 or target_image.ndim != 2:
                raise ValueError(
                    "target_image must be a uint8 grayscale image (H, W); got dtype "
                    f"{target_image.dtype}, shape {target_image.shape}"
                )
        self.set_name("perception")
        self._intrinsics = intrinsics
        self._params = params
        self._target_image = target_image
        self._target_size_m = None if target_size_m is None else list(target_size_m)
        self._room_size_m = None if room_size_m is None else list(room_size_m)
        self._X_BC = _as_rigid_transform(X_BC, "X_BC")
        self._period = period
        self._publish_delay = float(publish_delay_s)

        self._image = self.DeclareAbstractInputPort(
            "color_image", AbstractValue.Make(ImageRgba8U(intrinsics.width, intrinsics.height))
        )
        self._state = self.DeclareVectorInputPort("vehicle_state", 13)
        self._pose_sigma = self.DeclareVectorInputPort("pose_sigma", 2)

        self._capture = self.DeclareDiscreteState(_CAPTURE_SIZE)
        self._estimate = self.DeclareDiscreteState(len(TARGET_ESTIMATE_LABELS))
        self._diagnostics = self.DeclareDiscreteState(len(PERCEPTION_DIAGNOSTICS_LABELS))
        self._holder = self.DeclareAbstractState(AbstractValue.Make(_PipelineHolder()))
        self._map = self.DeclareAbstractState(AbstractValue.Make(OccupancyMap(params.occupancy)))

        self.DeclareStateOutputPort("map", self._map)
        self.DeclareStateOutputPort("target_estimate", self._estimate)
        self.DeclareStateOutputPort("diagnostics", self._diagnostics)

        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
        # An unrestricted update, as the camera's capture is (see the class docstring).
        self.DeclarePeriodicUnrestrictedUpdateEvent(
            period_sec=period, offset_sec=capture_offset_s, update=self._sample_pose_at_capture
        )
        if self._publish_delay > 0.0:
            self.DeclarePeriodicUnrestrictedUpdateEvent(
                period_sec=period,
                offset_sec=capture_offset_s + processing_delay_s,
                update=self._start,
            )
            self.DeclarePeriodicUnrestrictedUpdateEvent(
                period_sec=period,
                offset_sec=capture_offset_s + processing_delay_s + self._publish_delay,
                update=self._finish,
            )
        else:
            self.DeclarePeriodicUnrestrictedUpdateEvent(
                period_sec=period,
                offset_sec=capture_offset_s + processing_delay_s,
                update=self._process,
            )
        # The same two steps on demand (CalcForcedDiscreteVariableUpdate samples the pose,
        # CalcForcedUnrestrictedUpdate processes the image), e.g. in tests.
        self.DeclareForcedDiscreteUpdateEvent(self._sample_pose)
        self.DeclareForcedUnrestrictedUpdateEvent(self._process)

    # ------------------------------------------------------------------ accessors
    @property
    def X_BC(self) -> RigidTransform:
        """The camera's pose in the body frame."""
        return self._X_BC

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """The camera intrinsics the pipeline uses."""
        return self._intrinsics

    def pipeline(self, context) -> PerceptionPipeline | PipelineWorker | None:
        """The pipeline of this system's ``context`` (None before the first update). In
        background mode (``publish_delay_s`` > 0) its worker: the map, target estimate and
        ray count of the last frame the worker answered; a frame still in flight is waited
        for (not published)."""
        holder = context.get_abstract_state(self._holder).get_value()
        if holder.pending is not None:
            holder.pending.result()
        return holder.pipeline

    def wait_for_workers(self, context) -> None:
        """Waits until the worker process of this system's ``context`` has built its pipeline
        (background mode; a run calls it after ``Simulator.Initialize``)."""
        pipeline = context.get_abstract_state(self._holder).get_value().pipeline
        if isinstance(pipeline, PipelineWorker):
            pipeline.wait_ready()

    def stop_workers(self, context) -> None:
        """Ends the worker process of this system's ``context`` (background mode; a frame in
        flight is dropped, unpublished; a later ``Simulator.Initialize`` starts another). A run
        calls it when it ends."""
        holder = context.get_abstract_state(self._holder).get_value()
        holder.pending = None
        if isinstance(holder.pipeline, PipelineWorker):
            holder.pipeline.close()

    def _new_pipeline(self) -> PerceptionPipeline | PipelineWorker:
        kind = PipelineWorker if self._publish_delay > 0.0 else PerceptionPipeline
        return kind(
            self._intrinsics,
            self._params,
            self._target_image,
            self._target_size_m,
            room_size_m=self._room_size_m,
        )

    # ------------------------------------------------------------------ events
    def _initialize(self, context, state):
        holder = _PipelineHolder(self._new_pipeline())
        state.get_mutable_abstract_state(self._holder).set_value(holder)
        state.get_mutable_abstract_state(self._map).set_value(holder.pipeline.map.snapshot())

    def _capture_now(self, context) -> np.ndarray:
        x = self._state.Eval(context)
        capture = np.empty(_CAPTURE_SIZE)
        capture[0] = context.get_time()
        capture[1:8] = x[:7]
        capture[8:10] = self._pose_sigma.Eval(context) if self._pose_sigma.HasValue(context) else 0
        capture[10] = 1.0
        return capture

    def _sample_pose_at_capture(self, context, state):
        state.get_mutable_discrete_state(self._capture).set_value(self._capture_now(context))

    def _sample_pose(self, context, discrete_state):  # the forced (on demand) sample
        discrete_state.set_value(self._capture, self._capture_now(context))

    def X_WC_from_state(self, vehicle_state) -> np.ndarray:
        """Camera pose 4x4 ``X_WB X_BC`` from a 13-vector (or 7-vector) ``[q_WB, p_WB, ...]``."""
        x = np.asarray(vehicle_state, dtype=float)
        q = x[:4] / np.linalg.norm(x[:4])
        X_WB = RigidTransform(Quaternion(q), x[4:7])
        return (X_WB @ self._X_BC).GetAsMatrix4()

    def _frame(self, context, state):
        """``(pipeline holder, capture time, gray image, X_WC, pose sigma)`` of the frame
        captured last, or None before the first capture."""
        capture = context.get_discrete_state(self._capture).get_value()
        if capture[10] < 0.5:
            return None  # no image captured yet
        holder = state.get_mutable_abstract_state(self._holder).get_value()
        if holder.pipeline is None:  # a context that was not initialised by a Simulator
            holder = _PipelineHolder(self._new_pipeline())
            state.get_mutable_abstract_state(self._holder).set_value(holder)
        image = self._image.Eval(context)
        rgba = image.data
        if rgba.shape[0] != self._intrinsics.height or rgba.shape[1] != self._intrinsics.width:
            raise ValueError(
                f"color_image must be {self._intrinsics.width} x {self._intrinsics.height} px "
                f"(the intrinsics); got {rgba.shape[1]} x {rgba.shape[0]}"
            )
        gray = cv2.cvtColor(rgba, cv2.COLOR_RGBA2GRAY)
        sigma = (float(capture[8]), float(capture[9]))
        return holder, float(capture[0]), gray, self.X_WC_from_state(capture[1:8]), sigma

    @staticmethod
    def _run(pipeline, t: float, gray, X_WC, pose_sigma):
        start, start_cpu = time.perf_counter(), time.process_time()
        diag = pipeline.process(t, gray, X_WC, pose_sigma)
        return diag, t, 1e3 * (time.perf_counter() - start), 1e3 * (time.process_time() - start_cpu)

    def _process(self, context, state):
        start, start_cpu = time.perf_counter(), time.process_time()
        frame = self._frame(context, state)
        if frame is None:
            return
        holder, t, gray, X_WC, sigma = frame
        holder.wait()  # a frame in flight (a forced update in background mode): done, unpublished
        diag, *_ = self._run(holder.pipeline, t, gray, X_WC, sigma)
        # The whole update: gray conversion + pipeline + map copy.
        self._publish(context, state, holder.pipeline, diag, t, start, start_cpu)

    def _start(self, context, state):
        frame = self._frame(context, state)
        if frame is None:
            return
        holder, t, gray, X_WC, sigma = frame
        previous = holder.wait()  # normally published already, at this frame's _finish
        if previous is not None:
            self._publish_result(context, state, holder.pipeline, previous)
        holder.pending = holder.pipeline.submit(t, gray, X_WC, sigma)

    def _finish(self, context, state):
        holder = state.get_mutable_abstract_state(self._holder).get_value()
        result = holder.wait()
        if result is not None:
            self._publish_result(context, state, holder.pipeline, result)

    def _publish_result(self, context, state, pipeline, result):
        diag, t, ms_total, cpu_ms = result
        self._publish(context, state, pipeline, diag, t, ms_total=ms_total, cpu_ms=cpu_ms)

    def _publish(
        self, context, state, pipeline, diag, t, start=None, start_cpu=None, *, ms_total=None,
        cpu_ms=None,
    ):  # fmt: skip
        """Writes the map (when it changed), the target estimate and the diagnostics of the
        frame of ``t``; times from ``start`` / ``start_cpu`` up to now, or given."""
        map_state = state.get_mutable_abstract_state(self._map)
        if map_state.get_value().version != pipeline.map.version:
            # A worker's map arrives as a snapshot already: not copied again.
            occupancy = pipeline.map
            map_state.set_value(occupancy if occupancy.read_only else occupancy.snapshot())

        estimate = np.zeros(len(TARGET_ESTIMATE_LABELS))
        if pipeline.target_estimate is not None:
            estimate[:3] = pipeline.target_estimate
            estimate[3] = 1.0
        estimate[4] = pipeline.n_target_rays
        state.get_mutable_discrete_state(self._estimate).set_value(estimate)
        previous = context.get_discrete_state(self._diagnostics).get_value()
        if ms_total is None:
            ms_total = 1e3 * (time.perf_counter() - start)
            cpu_ms = 1e3 * (time.process_time() - start_cpu)
        state.get_mutable_discrete_state(self._diagnostics).set_value(
            self._diagnostics_vector(
                diag,
                pipeline.map,
                t,
                previous[PERCEPTION_DIAGNOSTICS_LABELS.index("frames")] + 1,
                ms_total,
                cpu_ms,
            )
        )

    @staticmethod
    def _diagnostics_vector(
        diag: FrameDiagnostics, occupancy: OccupancyMap, pose_time_s, frames, ms_total, cpu_ms
    ) -> np.ndarray:
        counts = occupancy.counts()
        values = {
            "image_time_s": diag.time_s,
            "pose_time_s": pose_time_s,
            "n_corners": diag.n_corners,
            "n_pairs_tried": diag.n_pairs_tried,
            "n_tracked": diag.n_tracked,
            "n_ransac_inliers": diag.n_ransac_inliers,
            "n_inliers": diag.n_inliers,
            "n_points": diag.n_points,
            "n_counted": diag.n_counted,
            "n_carved": diag.n_carved,
            "n_mesh_triangles": diag.n_mesh_triangles,
            "map_updated": float(diag.map_updated),
            "baseline_m": 0.0 if np.isnan(diag.baseline_m) else diag.baseline_m,
            "target_detected": float(diag.target_detected),
            "target_inliers": diag.target_inliers,
            "n_occupied": counts[CubeState.OCCUPIED],
            "n_obstacle": counts[CubeState.OBSTACLE],
            "n_ignored": counts[CubeState.IGNORED],
            "n_target": counts[CubeState.TARGET],
            # The whole update (in background: the pipeline's own time).
            "ms_total": ms_total,
            "ms_corners": diag.ms_corners,
            "ms_matching": diag.ms_matching,
            "ms_target": diag.ms_target,
            "frames": frames,
            # The same in process CPU time (all threads: OpenCV uses several, and it also
            # counts the background render's when camera.render_delay_s > 0): unlike the wall
            # time it barely grows when other processes load the machine.
            "cpu_ms_total": cpu_ms,
            # The target detector ran on this frame; on a window, not the full frame.
            "target_searched": float(diag.target_searched),
            "target_roi": float(diag.target_roi),
            # Points refused for their poses' uncertainty alone; the newest keyframe's pose
            # standard deviations.
            "n_pose_refused": diag.n_pose_refused,
            "pose_sigma_position_m": diag.pose_sigma_position_m,
            "pose_sigma_attitude_rad": diag.pose_sigma_attitude_rad,
        }
        return np.array([float(values[label]) for label in PERCEPTION_DIAGNOSTICS_LABELS])
