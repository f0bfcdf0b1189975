"""The ``odometry`` block: the Drake wrapper of :class:`hapticnav.odometry.ekf.ErrorStateEkf`."""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from hapticnav.common.rotation import quat_from_rotvec
from hapticnav.common.run_schema import (
    ODOMETRY_DIAGNOSTICS_LABELS,
    POSE_MEASUREMENT_LABELS,
)
from hapticnav.odometry.ekf import EkfNoise, ErrorStateEkf, NominalState
from hapticnav.odometry.params import ImuParams, OdometryParams
from hapticnav.odometry.scale_drift import ScaleDriftEstimator
from hapticnav.systems.held import HeldByReference

#: Size of a pose measurement (layout: ``run_schema.POSE_MEASUREMENT_LABELS``).
POSE_MEASUREMENT_SIZE = len(POSE_MEASUREMENT_LABELS)


# Discrete state: the estimate (13, published by a state output port: no Python call when the
# controller reads it) and [sigma (15), valid (1), diagnostics (...), pose_sigma (2), scale_drift
# (2)]; sigma, the diagnostics' position std and pose_sigma stay the initial ones: their ports
# compute them from the filter when read (the filter's covariance is computed when needed).
_N_DIAG = len(ODOMETRY_DIAGNOSTICS_LABELS)
_DIAG = slice(29, 29 + _N_DIAG)
_POSE_SIGMA = slice(29 + _N_DIAG, 31 + _N_DIAG)
_SCALE = slice(31 + _N_DIAG, 33 + _N_DIAG)
_SIZE = 13 + 15 + 1 + _N_DIAG + 2 + 2
#: Where the diagnostics' position std is in the vector the update writes.
_SIGMA_POSITION = 29 + ODOMETRY_DIAGNOSTICS_LABELS.index("sigma_position_m")


class _EkfHolder(HeldByReference):
    """The mutable filter, held by reference in the abstract state (a fresh one at each
    ``Simulator.Initialize``)."""

    def __init__(self, ekf: ErrorStateEkf | None = None, scale=None):
        self.ekf = ekf
        self.scale = scale  # a ScaleDriftEstimator, or None
        self.last_seq = 0.0
        self.last_chi2 = math.nan
        self.last_scale = (-1.0, 0.0)


class Odometry(LeafSystem):
    """EKF fusing the IMU with a visual pose measurement (paper: the PTAM + IMU fusion).

    .. pydrake_system::

        name: odometry
        input_ports:
        - imu_measurement
        - pose_measurement
        output_ports:
        - vehicle_state_estimate
        - X_WB
        - v_WB
        - sigma
        - covariance
        - valid
        - diagnostics
        - pose_sigma
        - scale_drift
        - imu_integral

    - ``imu_measurement`` (6): ``[f_B, w_B]`` from ``imu``, sampled at ``imu.rate_hz`` at the
      IMU's instants (prediction).
    - ``pose_measurement`` (``run_schema.POSE_MEASUREMENT_LABELS``): a pose source's latest
      pose; a new one (sequence number changed, ``valid`` 1) is applied at the next IMU instant
      at its capture time (latency compensation, see :mod:`hapticnav.odometry.ekf`).
      Unconnected: IMU-only dead reckoning.
    - ``vehicle_state_estimate`` (13): ``[q_WB, p_WB, w_WB (W), v_WB (W)]``, the plant state's
      layout: it replaces the ground truth at the ``low_level_controller``, the vision force
      and the perception with one connection each.
    - ``X_WB`` (abstract ``RigidTransform``), ``v_WB`` (3, m/s).
    - ``sigma`` (15): stds of ``[p, v, th, b_a, b_g]``; ``covariance`` (225): the 15 x 15
      error-state covariance, row-major.
    - ``valid`` (1): 1 once a pose was accepted within ``max_correction_age_s``, else 0.
    - ``diagnostics`` (``run_schema.ODOMETRY_DIAGNOSTICS_LABELS``): counts of accepted /
      rejected poses and refused IMU samples, the last chi-square, the position std, the bias
      estimates.
    - ``pose_sigma`` (2): ``[position std m, attitude std rad]`` of the estimate as a consumer
      should weigh it: the covariance's, with the significant excess of the poses' observed
      innovations over the filter's prediction (:meth:`ErrorStateEkf.pose_sigma`); the
      ``perception`` weighs its keyframe pairs by it.
    - ``scale_drift`` (2): ``[scale, excitation m]``: with ``scale_window_s`` > 0, the ratio of
      the pose source's translation to the IMU's over the last ``scale_window_s``
      (:class:`hapticnav.odometry.scale_drift.ScaleDriftEstimator`; 1 for a metric source,
      -1 while the motion does not show it) and the motion's excitation; else ``[-1, 0]``.
      The ``visual_odometry`` reads it for its scale correction (held: computed from this
      block's discrete state alone, so no algebraic loop with the poses read here) and its
      health monitor names a drift of it.
    - ``imu_integral`` (9): ``[v (3), p (3), b_a (3)]``, the IMU's own acceleration in W (the
      filter's attitude and bias, gravity removed) integrated once and twice since the start,
      at the filter's time (:attr:`ErrorStateEkf.imu_velocity_W`,
      :attr:`ErrorStateEkf.imu_position_W`; the scale fit's), and the filter's accelerometer
      bias (body frame, m/s^2) it is integrated with. Its differences between two instants are
      the IMU's displacement and velocity change: the ``visual_odometry``'s inertial bundle
      adjustment and its take-off scale fit read it (computed from the filter when read).

    All outputs are discrete state updated at the IMU rate (held between updates).

    Args:
        params: scenario ``odometry``.
        imu: scenario ``imu`` (rate and the noise model of the filter).
        initial_position_m: the known start position of B in W, m.
        initial_yaw_rad: the known start yaw, rad.
        scale_window_s: the window of the pose source's scale against the IMU's, s (0: not
            computed; the builder sets ``health.vo_scale_window_s`` with the visual odometry).
        scale_min_excitation_m: the least excitation for a scale, m
            (``health.vo_scale_min_excitation_m``).
    """

    def __init__(
        self,
        *,
        params: OdometryParams,
        imu: ImuParams,
        initial_position_m,
        initial_yaw_rad: float = 0.0,
        scale_window_s: float = 0.0,
        scale_min_excitation_m: float = 0.03,
    ):
        super().__init__()
        if not (math.isfinite(scale_window_s) and scale_window_s >= 0):
            raise ValueError(f"scale_window_s must be a number >= 0; got {scale_window_s!r}")
        self._scale_window_s = float(scale_window_s)
        self._scale_min_excitation_m = float(scale_min_excitation_m)
        self._new_scale()  # checks the arguments
        self._params = params
        self._imu_params = imu
        self._p0 = np.asarray(initial_position_m, dtype=float).reshape(3)
        self._q0 = quat_from_rotvec([0.0, 0.0, float(initial_yaw_rad)])
        self._imu = self.DeclareVectorInputPort("imu_measurement", 6)
        self._pose = self.DeclareVectorInputPort("pose_measurement", POSE_MEASUREMENT_SIZE)
        self._holder = self.DeclareAbstractState(AbstractValue.Make(_EkfHolder()))
        initial = self._initial_vector()
        self._estimate = self.DeclareDiscreteState(initial[:13])
        self._x = self.DeclareDiscreteState(initial[13:])
        self.DeclareStateOutputPort("vehicle_state_estimate", self._estimate)
        self.DeclareAbstractOutputPort(
            "X_WB",
            lambda: AbstractValue.Make(RigidTransform()),
            self._calc_X_WB,
            {self.xd_ticket()},
        )
        self.DeclareVectorOutputPort("v_WB", 3, self._calc_v, {self.xd_ticket()})
        # sigma and diagnostics (its position std) from the filter's covariance when read.
        self.DeclareVectorOutputPort("sigma", 15, self._calc_sigma, {self.all_state_ticket()})
        self.DeclareVectorOutputPort(
            "covariance", 225, self._calc_covariance, {self.all_state_ticket()}
        )
        self.DeclareVectorOutputPort("valid", 1, self._calc_valid, {self.xd_ticket()})
        self.DeclareVectorOutputPort(
            "diagnostics", _N_DIAG, self._calc_diagnostics, {self.all_state_ticket()}
        )
        # Computed when read (the perception at the camera's rate, the logger), not at each
        # IMU step: from the filter held in the abstract state.
        self.DeclareVectorOutputPort(
            "pose_sigma", 2, self._calc_pose_sigma, {self.all_state_ticket()}
        )
        self.DeclareVectorOutputPort("scale_drift", 2, self._calc_scale, {self.xd_ticket()})
        self.DeclareVectorOutputPort(
            "imu_integral", 9, self._calc_imu_integral, {self.all_state_ticket()}
        )
        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
        # Unrestricted (not discrete, although the filter is changed in place): Drake applies
        # unrestricted updates before the discrete updates of the same instant, so the
        # controller and the vision force read this instant's estimate, not the last one.
        self.DeclarePeriodicUnrestrictedUpdateEvent(
            period_sec=1.0 / imu.rate_hz, offset_sec=0.0, update=self._update
        )
        self.DeclareForcedUnrestrictedUpdateEvent(self._update)
        self._out = self._initial_vector()  # (its sigma and position std stay the initial)

    # ------------------------------------------------------------------ helpers
    def _sigma0(self) -> np.ndarray:
        p = self._params
        return np.r_[
            np.full(3, p.initial_position_sigma_m),
            np.full(3, p.initial_velocity_sigma_m_per_s),
            np.full(3, math.radians(p.initial_attitude_sigma_deg)),
            np.full(3, p.initial_accel_bias_sigma_m_per_s2),
            np.full(3, p.initial_gyro_bias_sigma_rad_per_s),
        ]

    def _initial_vector(self) -> np.ndarray:
        x = np.zeros(_SIZE)
        x[0:4] = self._q0
        x[4:7] = self._p0
        x[13:28] = self._sigma0()
        x[_POSE_SIGMA] = x[13], x[19]
        x[_SIGMA_POSITION] = x[13]  # the initial covariance's largest position std
        x[_SCALE] = -1.0, 0.0
        return x

    def _new_scale(self) -> ScaleDriftEstimator | None:
        if self._scale_window_s == 0.0:
            return None
        return ScaleDriftEstimator(self._scale_window_s, self._scale_min_excitation_m)

    def new_filter(self, t0_s: float = 0.0) -> ErrorStateEkf:
        """A fresh filter at the known start pose (what each ``Simulator.Initialize`` installs)."""
        p, imu = self._params, self._imu_params
        return ErrorStateEkf(
            t0_s=t0_s,
            x0=NominalState(
                self._p0.copy(), np.zeros(3), self._q0.copy(), np.zeros(3), np.zeros(3)
            ),
            sigma0=self._sigma0(),
            noise=EkfNoise(
                accel_noise_density=imu.accel_noise_density,
                accel_bias_random_walk=imu.accel_bias_random_walk,
                gyro_noise_density=imu.gyro_noise_density,
                gyro_bias_random_walk=imu.gyro_bias_random_walk,
            ),
            history_s=p.history_s,
            latency_compensation=p.latency_compensation,
            outlier_chi2=p.outlier_chi2,
            max_consecutive_rejections=p.max_consecutive_rejections,
        )

    def ekf(self, context) -> ErrorStateEkf | None:
        """The filter of this system's ``context`` (None before initialisation)."""
        return context.get_abstract_state(self._holder).get_value().ekf

    # ------------------------------------------------------------------ events
    def _initialize(self, context, state):
        state.get_mutable_abstract_state(self._holder).set_value(
            _EkfHolder(self.new_filter(context.get_time()), self._new_scale())
        )
        initial = self._initial_vector()
        state.get_mutable_discrete_state(self._estimate).set_value(initial[:13])
        state.get_mutable_discrete_state(self._x).set_value(initial[13:])

    def _update(self, context, state):
        holder = context.get_abstract_state(self._holder).get_value()
        if holder.ekf is None:
            holder = _EkfHolder(self.new_filter(context.get_time()), self._new_scale())
            state.get_mutable_abstract_state(self._holder).set_value(holder)
        ekf = holder.ekf
        t = context.get_time()
        u = self._imu.Eval(context)
        if t > ekf.t:
            ekf.predict(t, u[:3], u[3:])
        if self._pose.HasValue(context):
            z = self._pose.Eval(context)
            if z[11] != holder.last_seq and z[10] > 0.5:
                holder.last_seq = float(z[11])
                result = ekf.correct_pose(float(z[0]), z[5:8], z[1:5], float(z[8]), float(z[9]))
                holder.last_chi2 = result.chi2
                if holder.scale is not None:
                    holder.scale.add(float(z[0]), z[5:8], ekf.imu_displacement_at(float(z[0])))
                    scale, excitation = holder.scale.estimate()
                    holder.last_scale = (scale if math.isfinite(scale) else -1.0, excitation)
        # One buffer for the whole state group (copied by set_value).
        # (sigma and the diagnostics' position std are left as they are: their ports compute
        # them from the filter's covariance when read, so the filter computes its covariance
        # only then, see ErrorStateEkf.P.)
        x = self._out
        ekf.write_vehicle_state(x)
        age = t - ekf.last_accepted_capture_s
        chi2 = holder.last_chi2
        x[28:_SIGMA_POSITION] = (
            1.0 if age <= self._params.max_correction_age_s else 0.0,
            ekf.n_accepted,
            ekf.n_rejected,
            ekf.n_bad_imu,
            chi2 if math.isfinite(chi2) else -1.0,
        )
        x[_SIGMA_POSITION + 1 : _DIAG.stop] = (
            *ekf.x.b_a.tolist(),
            *ekf.x.b_g.tolist(),
            ekf.last_accepted_capture_s if ekf.n_accepted else -1.0,
        )
        x[_SCALE] = holder.last_scale
        discrete = state.get_mutable_discrete_state()
        discrete.set_value(self._estimate, x[:13])
        discrete.set_value(self._x, x[13:])

    # ------------------------------------------------------------------ outputs
    def _xd(self, context) -> np.ndarray:
        """``[sigma (15), valid (1), diagnostics, pose_sigma (2), scale_drift (2)]``."""
        return context.get_discrete_state(self._x).get_value()

    def _calc_X_WB(self, context, output):
        x = context.get_discrete_state(self._estimate).get_value()
        output.set_value(RigidTransform(Quaternion(x[0:4] / np.linalg.norm(x[0:4])), x[4:7]))

    def _calc_v(self, context, output):
        output.set_value(context.get_discrete_state(self._estimate).get_value()[10:13])

    def _calc_sigma(self, context, output):
        ekf = self.ekf(context)
        if ekf is None:
            output.set_value(self._xd(context)[0:15])  # the initial
            return
        sigma = output.get_mutable_value()
        np.maximum(np.diagonal(ekf.P), 0.0, out=sigma)
        np.sqrt(sigma, out=sigma)

    def _calc_covariance(self, context, output):
        ekf = self.ekf(context)
        P = ekf.P if ekf is not None else np.diag(self._sigma0() ** 2)
        output.set_value(P.reshape(-1))

    def _calc_valid(self, context, output):
        output.set_value(self._xd(context)[15:16])

    def _calc_diagnostics(self, context, output):
        output.set_value(self._xd(context)[16 : 16 + _N_DIAG])
        ekf = self.ekf(context)
        if ekf is not None:
            output.SetAtIndex(_SIGMA_POSITION - 29, ekf.position_sigma_m())

    def _calc_pose_sigma(self, context, output):
        ekf = self.ekf(context)
        if ekf is None:
            output.set_value(self._xd(context)[16 + _N_DIAG : 18 + _N_DIAG])  # the initial
        else:
            output.set_value(ekf.pose_sigma())

    def _calc_imu_integral(self, context, output):
        ekf = self.ekf(context)
        if ekf is None:
            output.set_value(np.zeros(9))
            return
        output.set_value(np.r_[ekf.imu_velocity_W, ekf.imu_position_W, ekf.x.b_a])

    def _calc_scale(self, context, output):
        output.set_value(self._xd(context)[18 + _N_DIAG :])
