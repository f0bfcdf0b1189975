"""The ``visual_odometry`` pose source: the Drake wrapper of the monocular VO
(:class:`hapticnav.odometry.vo.MonocularVO`)."""

from __future__ import annotations

import math

import cv2
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageRgba8U

from hapticnav.common.rotation import quat_to_rotation, rotation_to_quat
from hapticnav.common.run_schema import VO_DIAGNOSTICS_LABELS
from hapticnav.odometry.params import VisualOdometryParams
from hapticnav.odometry.scale_correction import ScaleCorrector, rescale_point
from hapticnav.odometry.scale_drift import TakeoffScaleFit
from hapticnav.odometry.vo import STATUS_CODES, MonocularVO
from hapticnav.perception.camera_model import CameraIntrinsics, invert_pose
from hapticnav.systems.held import HeldByReference
from hapticnav.systems.odometry import POSE_MEASUREMENT_SIZE

#: A take-off scale fit beyond this |log s| is not applied (a 0.25 m initialisation from
#: the EKF is within a few per cent; the scale-drift monitor names larger errors).
TAKEOFF_MAX_LOG_SCALE = math.log(1.2)


class _VoHolder(HeldByReference):
    """The mutable VO, held by reference in the abstract state (a fresh one at each
    ``Simulator.Initialize``)."""

    def __init__(self, vo: MonocularVO | None = None, corrector: ScaleCorrector | None = None):
        self.vo = vo
        self.corrector = corrector
        self.seq = 0
        self.n_initialisations = 0
        self.about_W = None  # the point the running correction scales the map about
        # The take-off's scale fit (None: done, abandoned or off) and its result to apply.
        self.takeoff: TakeoffScaleFit | None = None
        self.takeoff_scale = math.nan
        self.takeoff_reading = math.nan  # the fit's scale, applied or refused (diagnostics)


class VisualOdometry(LeafSystem):
    """Monocular visual odometry on the camera images: a pose source of the ``odometry``.

    .. pydrake_system::

        name: visual_odometry
        input_ports:
        - color_image
        - vehicle_state_prior
        - scale_drift (optional)
        - imu_integral (optional)
        output_ports:
        - pose_measurement
        - diagnostics

    - ``color_image``: the ``camera``'s held ``ImageRgba8U`` (converted to gray).
    - ``vehicle_state_prior`` (13): the ``odometry``'s estimate (the EKF's IMU-propagated
      prediction): LK starting guesses and the map's projection, the first keyframe's pose,
      the metric scale at initialisation, and its velocity: no frame is claimed static while
      the IMU says the vehicle moves (:mod:`hapticnav.odometry.vo`).
    - ``scale_drift`` (2, optional): the ``odometry``'s ``[scale, excitation m]`` of this
      VO's translation against the IMU's (a held value: computed from the EKF's state, so no
      algebraic loop). With ``scale_correction``, when the scale is defined and off by more
      than ``scale_correction_threshold`` (``scale_correction_late_threshold`` later than
      ``scale_correction_gauge_s`` after the initialisation), the map is rescaled by
      ``scale ** -scale_correction_gain`` in a ramp (likewise when the readings since the
      map's start read a persistent error beyond ``scale_correction_persistent_threshold``),
      about its gauge (the newest
      initialisation's first keyframe), or nearer the camera where that would move the pose
      by more than ``scale_correction_max_shift_m`` (``scale_correction_late_max_shift_m``
      later), then not again for ``scale_window_s``
      (:mod:`hapticnav.odometry.scale_correction`). Unconnected, or with
      ``scale_correction`` false: the scale stays the initialisation's.
    - ``imu_integral`` (9, optional): the ``odometry``'s IMU integral ``[v, p]`` in W and the
      bias it is integrated with, sampled with the prior (its position extrapolated
      likewise). With ``takeoff_scale_s`` > 0 and ``scale_correction``, the first map's scale
      is fitted against it from the last static frame at rest for ``takeoff_scale_s``
      (:class:`hapticnav.odometry.scale_drift.TakeoffScaleFit`) and corrected once, in full,
      about the gauge (rule ``"takeoff"``); a loss or a new initialisation before the fit's
      end abandons it. With ``inertial_bundle_adjustment``, each keyframe keeps it, and
      their differences tie the keyframes' positions and velocities in the bundle adjustment
      (:class:`hapticnav.odometry.bundle_adjustment.InertialChain`). Unconnected: neither.
    - ``pose_measurement`` (:data:`hapticnav.common.run_schema.POSE_MEASUREMENT_LABELS`): the
      body pose ``X_WB = X_WC X_BC^-1`` with its capture time and its stds
      (:meth:`hapticnav.odometry.vo.VoFrameResult.measurement_sigmas`: the fit's, at least the
      fixed ``position_sigma_m`` / ``attitude_sigma_deg``; a static frame's ``static_*``);
      ``valid`` is 0 on frames without a pose (initialising, lost).
    - ``diagnostics`` (``run_schema.VO_DIAGNOSTICS_LABELS``): status, counts,
      (re)initialisations, losses, processing time, candidate points, the scale corrections
      started and the product of the factors applied to the map, the frames posed by plane
      tracking (status 7: :mod:`hapticnav.odometry.plane_tracking`), the take-off's scale fit
      (``takeoff_scale``: its reading once made, applied or refused; NaN before). A loss is
      never silent: ``n_lost`` counts it and the status is 5.

    Timing as the ``perception`` block: at each camera instant ``t_k`` the prior is sampled
    (the same pre-update state the camera renders from); at ``t_k + latency_s`` the image
    captured at ``t_k`` is processed and the pose released with capture time ``t_k`` (the EKF
    applies it at ``t_k``: latency compensation).

    Args:
        intrinsics: the camera's intrinsics.
        X_BC: 4x4 pose of the camera frame in the body frame.
        params: scenario ``odometry.visual_odometry``.
        rate_hz: the camera rate, Hz.
        capture_offset_s: the camera's first sample time, s.
        prior_period_s: update period of the prior's source (the EKF's IMU period), s; the
            prior's position is extrapolated over the time it has been held (0: no).
        scale_window_s: the window of the ``scale_drift`` fit
            (``health.vo_scale_window_s``): a correction's hold-off, s.
    """

    def __init__(
        self,
        *,
        intrinsics: CameraIntrinsics,
        X_BC,
        params: VisualOdometryParams | None = None,
        rate_hz: float = 30.0,
        capture_offset_s: float = 0.0,
        prior_period_s: float = 0.0,
        scale_window_s: float = 4.0,
    ):
        super().__init__()
        self._rate_hz = float(rate_hz)
        self._scale_window_s = float(scale_window_s)
        self._prior_period = float(prior_period_s)
        params = params if params is not None else VisualOdometryParams()
        period = 1.0 / float(rate_hz)
        if not 0.0 < params.latency_s < period:
            raise ValueError(
                f"odometry.visual_odometry.latency_s must be in (0, {period:.4f}) s (one camera "
                f"period); got {params.latency_s!r}"
            )
        self.set_name("visual_odometry")
        self._intrinsics = intrinsics
        self._params = params
        self._X_BC = np.asarray(X_BC, dtype=float)
        self._X_CB = invert_pose(self._X_BC)
        self._image = self.DeclareAbstractInputPort(
            "color_image", AbstractValue.Make(ImageRgba8U(intrinsics.width, intrinsics.height))
        )
        self._prior = self.DeclareVectorInputPort("vehicle_state_prior", 13)
        self._scale = self.DeclareVectorInputPort("scale_drift", 2)
        self._imu = self.DeclareVectorInputPort("imu_integral", 9)
        self._new_corrector()  # checks the arguments
        # [t, q (4), p (3), valid, v (3), imu integral (9), its valid]
        self._capture = self.DeclareDiscreteState(22)
        self._out = self.DeclareDiscreteState(POSE_MEASUREMENT_SIZE)
        diag0 = np.zeros(len(VO_DIAGNOSTICS_LABELS))
        diag0[VO_DIAGNOSTICS_LABELS.index("takeoff_scale")] = math.nan
        self._diag = self.DeclareDiscreteState(diag0)
        self._holder = self.DeclareAbstractState(AbstractValue.Make(_VoHolder()))
        self.DeclareStateOutputPort("pose_measurement", self._out)
        self.DeclareStateOutputPort("diagnostics", self._diag)
        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(period, capture_offset_s, self._sample_prior)
        self.DeclarePeriodicUnrestrictedUpdateEvent(
            period, capture_offset_s + params.latency_s, self._process
        )

    def vo(self, context) -> MonocularVO | None:
        """The VO of this system's ``context``."""
        return context.get_abstract_state(self._holder).get_value().vo

    def _new_corrector(self) -> ScaleCorrector | None:
        p = self._params
        if not p.scale_correction:
            return None
        return ScaleCorrector(
            threshold=p.scale_correction_threshold,
            late_threshold=p.scale_correction_late_threshold,
            early_s=p.scale_correction_gauge_s,
            min_excitation_m=p.scale_correction_min_excitation_m,
            gain=p.scale_correction_gain,
            ramp_s=p.scale_correction_ramp_s,
            holdoff_s=self._scale_window_s,
            rate_hz=self._rate_hz,
            persistent_threshold=p.scale_correction_persistent_threshold,
            window_s=self._scale_window_s,
        )

    def _new_holder(self) -> _VoHolder:
        vo = MonocularVO(self._intrinsics, self._params, body_origin_C=self._X_CB[:3, 3])
        holder = _VoHolder(vo, self._new_corrector())
        if holder.corrector is not None and self._params.takeoff_scale_s > 0:
            holder.takeoff = TakeoffScaleFit(self._params.takeoff_scale_s, p_BC=self._X_BC[:3, 3])
        return holder

    def corrector(self, context) -> ScaleCorrector | None:
        """The scale corrector of this system's ``context`` (None without the correction)."""
        return context.get_abstract_state(self._holder).get_value().corrector

    def _initialize(self, context, state):
        state.get_mutable_abstract_state(self._holder).set_value(self._new_holder())

    def _sample_prior(self, context, discrete_state):
        x = self._prior.Eval(context)
        t = context.get_time()
        capture = np.zeros(22)
        capture[0] = t
        capture[1:8] = x[:7]
        capture[9:12] = x[10:13]
        held = 0.0
        if self._prior_period > 0:
            # The EKF's estimate is held from its last update at floor(t / period) * period:
            # extrapolate the position with its velocity to the capture instant.
            held = t - math.floor(t / self._prior_period + 1e-9) * self._prior_period
            capture[5:8] += x[10:13] * held
        capture[8] = 1.0
        p = self._params
        wanted = p.inertial_bundle_adjustment or (p.scale_correction and p.takeoff_scale_s > 0)
        if wanted and self._imu.HasValue(context):
            m = self._imu.Eval(context)
            capture[12:21] = m
            capture[15:18] += m[:3] * held
            capture[21] = 1.0
        discrete_state.set_value(self._capture, capture)

    def _process(self, context, state):
        capture = context.get_discrete_state(self._capture).get_value()
        if capture[8] < 0.5:
            return
        holder = context.get_abstract_state(self._holder).get_value()
        if holder.vo is None:
            holder = self._new_holder()
            state.get_mutable_abstract_state(self._holder).set_value(holder)
        vo = holder.vo
        corrector = holder.corrector
        if corrector is not None:
            self._correct_scale(context, holder, float(capture[0]))
        gray = cv2.cvtColor(self._image.Eval(context).data, cv2.COLOR_RGBA2GRAY)
        q = capture[1:5] / np.linalg.norm(capture[1:5])
        X_WB = np.eye(4)
        X_WB[:3, :3] = quat_to_rotation(q)
        X_WB[:3, 3] = capture[5:8]
        imu = capture[12:21] if capture[21] > 0.5 else None
        imu_vo = imu[:6] if imu is not None and self._params.inertial_bundle_adjustment else None
        result = vo.process(float(capture[0]), gray, X_WB @ self._X_BC, capture[9:12], imu_vo)
        if holder.takeoff is not None:
            self._fit_takeoff(holder, capture, X_WB[:3, :3], imu, result)
        if result.X_WC is not None:
            X = result.X_WC @ self._X_CB
            holder.seq += 1
            out = np.empty(POSE_MEASUREMENT_SIZE)
            out[0] = capture[0]
            out[1:5] = rotation_to_quat(X[:3, :3])
            out[5:8] = X[:3, 3]
            out[8:10] = result.measurement_sigmas(self._params)
            out[10] = 1.0
            out[11] = holder.seq
            state.get_mutable_discrete_state(self._out).set_value(out)
        else:
            out = context.get_discrete_state(self._out).get_value().copy()
            out[10] = 0.0
            state.get_mutable_discrete_state(self._out).set_value(out)
        previous = context.get_discrete_state(self._diag).get_value()
        diag = np.array(
            [
                capture[0],
                STATUS_CODES[result.status],
                result.n_tracked,
                result.n_refound,
                result.n_inliers,
                result.reprojection_rms_px if math.isfinite(result.reprojection_rms_px) else -1,
                vo.n_landmarks,
                vo.n_keyframes,
                vo.n_initialisations,
                vo.n_lost,
                vo.n_relocalised,
                result.ms,
                len(vo.cand_kf),
                corrector.n_corrections if corrector is not None else 0,
                corrector.accumulated if corrector is not None else 1.0,
                vo.n_plane_frames,
                holder.takeoff_reading,
                previous[-1] + 1,
            ],
            dtype=float,
        )
        state.get_mutable_discrete_state(self._diag).set_value(diag)

    def _fit_takeoff(self, holder, capture, R_WB, imu, result) -> None:
        """The take-off's scale fit on this frame: (re)started at each static frame of the
        first map, fed each posed frame after them; at its horizon its scale is kept for
        :meth:`_correct_scale` and the fit ends. Abandoned without the IMU integral, on a
        loss or a new initialisation."""
        vo, fit = holder.vo, holder.takeoff
        if imu is None or vo.n_lost or vo.n_initialisations > 1:
            holder.takeoff = None
            return
        if result.X_WC is None:
            return
        t, c = float(capture[0]), result.X_WC[:3, 3]
        if result.static:
            fit.start(t, c, capture[9:12], R_WB, imu[0:3], imu[3:6], imu[6:9])
        elif fit.started:
            fit.add(t, c, R_WB, imu[0:3], imu[3:6], imu[6:9])
            if fit.ready:
                holder.takeoff_scale, _ = fit.estimate()
                holder.takeoff_reading = holder.takeoff_scale
                holder.takeoff = None

    def _correct_scale(self, context, holder, t: float) -> None:
        """Before this frame is tracked: the step of the scale correction (the map rescaled
        about its gauge), from the ``scale_drift`` held at this instant."""
        vo, corrector = holder.vo, holder.corrector
        if vo.n_initialisations != holder.n_initialisations:
            holder.n_initialisations = vo.n_initialisations
            corrector.restart(t)  # a new map: its scale is the EKF's again
            if vo.n_initialisations > 1:
                holder.takeoff_scale = math.nan  # the take-off's scale was the first map's
        if vo.state != "tracking" or not self._scale.HasValue(context):
            return
        gauge = vo.gauge_position_W
        if gauge is None:
            return
        scale, excitation = self._scale.Eval(context)
        n = corrector.n_corrections
        s = holder.takeoff_scale
        if math.isfinite(s) and s > 0 and abs(math.log(s)) <= TAKEOFF_MAX_LOG_SCALE:
            if corrector.takeoff(t, s):
                holder.takeoff_scale = math.nan
        elif math.isfinite(s):
            holder.takeoff_scale = math.nan  # beyond any take-off's error (or <= 0): not the scale
        factor = corrector.step(t, float(scale), float(excitation))
        if factor == 1.0:
            return
        if corrector.n_corrections != n or holder.about_W is None:  # a new correction
            camera = vo.prev_X_WC[:3, 3] if vo.prev_X_WC is not None else gauge
            total = corrector.corrections[-1].factor
            # A persistent error is the map's over all its readings, the take-off's the
            # initialisation's: about the gauge, as early.
            rule = corrector.corrections[-1].rule
            young = corrector.early(t) or rule in ("persistent", "takeoff")
            p = self._params
            limit = p.scale_correction_max_shift_m if young else p.scale_correction_late_max_shift_m
            holder.about_W = rescale_point(gauge, camera, total, limit)
        vo.rescale(factor, holder.about_W)
