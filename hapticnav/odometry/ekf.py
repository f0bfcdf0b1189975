"""Error-state EKF fusing an IMU with a (delayed) visual pose (plain numpy, no Drake).

Nominal state: position ``p_WB`` (m), velocity ``v_WB`` (m/s, in W), attitude ``q_WB``
([w, x, y, z], body to world), accelerometer bias ``b_a`` (m/s^2, B) and gyroscope bias ``b_g``
(rad/s, B). The error state (15) is ``[dp, dv, dth, db_a, db_g]`` with the attitude error a
local (body-frame) rotation vector: ``R_true = R exp([dth]x)`` (Solà, "Quaternion kinematics
for the error-state Kalman filter", 2017, sections 5 and 7).

Prediction (each IMU sample, measured specific force ``f_m`` and rate ``w_m`` in B)::

    a_W = R_mid (f_m - b_a) + g    p += v dt + a_W dt^2 / 2     v += a_W dt
    q = q ⊗ Exp((w_m - b_g) dt)    P = F P F^T + Q

with ``R_mid`` the attitude half-way through the step. The nominal state is propagated at
every sample, the covariance when it is needed (:attr:`ErrorStateEkf.P`): the same products
on the same operands in the same order, so the same numbers to the bit.

The sample used over ``[t_(k-1), t_k]`` is the mean of the samples at both ends (trapezoid).
``Q`` follows from the IMU's noise densities and bias random walks.

Correction by a pose ``(p_m, q_m)`` with stds ``sigma_p`` (m), ``sigma_th`` (rad): residual
``[p_m - p, Log(R^T R_m)]``, Joseph-form update, error injection and the reset Jacobian. A
measurement whose squared Mahalanobis distance exceeds ``outlier_chi2`` is rejected, unless
``max_consecutive_rejections`` were rejected in a row. Then the filter, not the measurements,
is taken to be wrong (an unmodelled IMU bias step drifts the estimate while the covariance
stays small, and the gate goes on rejecting the good poses): the covariance is scaled by
``chi2 / 6`` before that measurement is applied, so that its residual has the squared
Mahalanobis distance a consistent filter expects (the 6 degrees of freedom of a pose), and
the update corrects the estimate (and, through the scaled correlations, the biases) instead
of nudging it. Without the scaling the forced update barely moves an estimate that thinks
itself precise, and the gate rejects again: under the fault matrix's IMU bias step the
estimate stayed 2-3 cm and up to 1.1 degrees off for 2 s while its sigma claimed 0.5 mm.

The pose's actual uncertainty (:meth:`ErrorStateEkf.pose_sigma`, what a consumer of the pose
such as the perception weighs it by). The covariance is the filter's belief, and under an
unmodelled fault it stays small while the estimate drifts. The innovations say so: for each
pose (accepted or gated out) the squared residual of each axis of its position and of its
attitude is averaged over the last :data:`INNOVATION_WINDOW_POSES` poses (an exponential mean),
beside the variance the filter predicted for it (``H P H^T + R``). A consistent filter's two
means agree; the excess of the observed over the predicted variance is the part of the
estimate's error the covariance does not hold (Mehra, "On the identification of variances and
adaptive Kalman filtering", IEEE TAC 1970). It counts only where it is significant (beyond
:data:`INNOVATION_EXCESS_SIGMAS` standard deviations of the mean of a consistent filter's
squared residuals), so a consistent filter's pose sigma is its covariance's.

Latency: the image is taken before its pose is known. Every prediction is stored in a buffer
(time, IMU sample, state, covariance or what its step needs) of ``history_s``; a pose captured
at ``t_c`` is applied to the state at ``t_c`` (propagated from the last buffered step before
it) and the buffered IMU samples after ``t_c`` are re-integrated up to now. Without latency
compensation the pose is applied to the current state as if it had been captured now.

Bad input is refused and counted, never propagated: a non-finite IMU sample is replaced by the
last good one (time still advances); a pose with NaN, a non-unit quaternion, a non-positive std,
a capture time in the future or older than the buffer is rejected with a reason.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from hapticnav.common.rotation import (
    is_unit_quaternion,
    quat_from_rotvec,
    quat_multiply,
    quat_to_rotation,
    quat_to_rotvec,
    skew,
)

#: The rows of the error state a pose measures (dp, dtheta) and their 6 x 6 block of P.
_POSE_ROWS = np.r_[0:3, 6:9]
_POSE_BLOCK = np.ix_(_POSE_ROWS, _POSE_ROWS)
#: The flat indices of the diagonal of P's pose block.
_POSE_DIAGONAL = _POSE_ROWS * 16
#: Degrees of freedom of a pose residual: the mean of its squared Mahalanobis distance.
_POSE_DOF = 6

#: Poses the innovation statistics of :meth:`ErrorStateEkf.pose_sigma` average over (the
#: exponential mean's weight is ``2 / (N + 1)``: 0.2 s of the external tracker's poses at
#: 100 Hz, 0.67 s of the VO's at 30 Hz).
INNOVATION_WINDOW_POSES = 20
#: An excess of the observed over the predicted innovation variance counts beyond this many
#: standard deviations of a consistent filter's mean (three: an axis about one pose in 150 by
#: chance).
INNOVATION_EXCESS_SIGMAS = 3.0

#: Gravity in W, m/s^2 (Drake's default and ``hapticnav.control.flight``'s).
GRAVITY_W = np.array([0.0, 0.0, -9.81])

#: Reasons a pose correction can return (``PoseUpdate.status``).
ACCEPTED = "accepted"
REJECTED_INPUT = "rejected_input"
REJECTED_OUTLIER = "rejected_outlier"
REJECTED_TOO_OLD = "rejected_too_old"
REJECTED_FUTURE = "rejected_future"


@dataclass
class EkfNoise:
    """Continuous-time IMU noise of the filter's process model (see ``ImuParams``)."""

    accel_noise_density: float = 2.0e-3  # m/s^2/sqrt(Hz)
    accel_bias_random_walk: float = 3.0e-3  # m/s^3/sqrt(Hz)
    gyro_noise_density: float = 1.6968e-4  # rad/s/sqrt(Hz)
    gyro_bias_random_walk: float = 1.9393e-5  # rad/s^2/sqrt(Hz)


@dataclass
class NominalState:
    """The filter's nominal state (all in SI, see the module docstring)."""

    p: np.ndarray
    v: np.ndarray
    q: np.ndarray
    b_a: np.ndarray
    b_g: np.ndarray

    def copy(self) -> NominalState:
        return NominalState(
            self.p.copy(), self.v.copy(), self.q.copy(), self.b_a.copy(), self.b_g.copy()
        )

    @property
    def R(self) -> np.ndarray:
        """R_WB."""
        return quat_to_rotation(self.q)


@dataclass
class PoseUpdate:
    """Outcome of :meth:`ErrorStateEkf.correct_pose`."""

    status: str
    # Squared Mahalanobis distance of the residual (NaN when not computed).
    chi2: float = math.nan
    # Residual [dp (m), dth (rad)] at the capture time, before the update.
    residual: np.ndarray | None = None
    # Number of buffered IMU steps re-integrated after the update.
    n_repropagated: int = 0
    # The factor the covariance was scaled by before the update (1: not scaled; > 1: an
    # outlier accepted after ``max_consecutive_rejections``, see the module docstring).
    covariance_scale: float = 1.0

    @property
    def accepted(self) -> bool:
        return self.status == ACCEPTED


class _Step:
    """One buffered prediction: state and covariance at ``t`` and the IMU sample at ``t``.

    ``P`` is None until it is needed (:meth:`ErrorStateEkf._covariance_at`); ``step`` is what
    computes it from the previous buffered step's: the prediction's ``(q, f_c, w_c, dt)``
    (:meth:`ErrorStateEkf._propagate_covariance`).
    """

    __slots__ = ("t", "f", "w", "x", "P", "step")

    def __init__(self, t, f, w, x, P, step=None):
        self.t, self.f, self.w, self.x, self.P, self.step = t, f, w, x, P, step


class ErrorStateEkf:
    """The filter (see the module docstring).

    Args:
        t0_s: time of the initial state, s.
        x0: the initial nominal state.
        sigma0: initial stds (15,) of ``[dp, dv, dth, db_a, db_g]`` (m, m/s, rad, m/s^2, rad/s).
        noise: the IMU's noise model.
        history_s: length of the state/IMU buffer used for latency compensation, s.
        latency_compensation: re-propagate from the capture time (True) or not.
        outlier_chi2: squared-Mahalanobis gate of pose measurements (0 = no gate).
        max_consecutive_rejections: accept after this many outliers in a row, with the
            covariance scaled (see the module docstring).
        gravity_W: gravity in W, m/s^2.
    """

    def __init__(
        self,
        *,
        t0_s: float,
        x0: NominalState,
        sigma0,
        noise: EkfNoise | None = None,
        history_s: float = 0.5,
        latency_compensation: bool = True,
        outlier_chi2: float = 200.0,
        max_consecutive_rejections: int = 10,
        gravity_W=GRAVITY_W,
    ):
        sigma0 = np.asarray(sigma0, dtype=float).reshape(-1)
        if sigma0.shape != (15,) or not np.all(np.isfinite(sigma0)) or np.any(sigma0 <= 0):
            raise ValueError(f"sigma0 must be 15 finite stds > 0; got {sigma0.tolist()}")
        if not is_unit_quaternion(x0.q):
            raise ValueError(f"x0.q must be a unit quaternion [w, x, y, z]; got {x0.q!r}")
        for name in ("p", "v", "b_a", "b_g"):
            value = np.asarray(getattr(x0, name), dtype=float)
            if value.shape != (3,) or not np.all(np.isfinite(value)):
                raise ValueError(f"x0.{name} must be 3 finite numbers; got {value!r}")
        if not (history_s > 0 and math.isfinite(history_s)):
            raise ValueError(f"history_s must be > 0; got {history_s!r}")
        self.noise = noise if noise is not None else EkfNoise()
        self.history_s = float(history_s)
        self.latency_compensation = bool(latency_compensation)
        self.outlier_chi2 = float(outlier_chi2)
        self.max_consecutive_rejections = int(max_consecutive_rejections)
        self.g = np.asarray(gravity_W, dtype=float)
        self.t = float(t0_s)
        x0 = x0.copy()
        x0.q = x0.q / np.linalg.norm(x0.q)
        self.x = x0
        self._P0 = np.diag(sigma0**2)  # the covariance while the buffer is empty
        self._F = np.eye(15)  # the transition matrix, its constant entries set once
        self._F_dt = self._q_dt = None  # the step its dt entries (and Q dt) are set for
        n = self.noise
        self._q_rate = np.zeros(15)  # diagonal process noise per second
        self._q_rate[3:6] = n.accel_noise_density**2
        self._q_rate[6:9] = n.gyro_noise_density**2
        self._q_rate[9:12] = n.accel_bias_random_walk**2
        self._q_rate[12:15] = n.gyro_bias_random_walk**2
        self._f = None  # last good IMU sample (arrays, and as floats)
        self._w = None
        self._fl = self._wl = None
        self._g = tuple(self.g.tolist())
        self._a_W = np.empty(3)
        self._buffer: deque[_Step] = deque()
        self.n_predictions = 0
        self.n_bad_imu = 0
        self.n_accepted = 0
        self.n_rejected = 0
        self.consecutive_rejections = 0
        self.n_inflations = 0  # outliers accepted with the covariance scaled (module doc)
        self.last_accepted_capture_s = -math.inf
        # Exponential means over the poses of the squared residual per axis [dp, dth] (m^2,
        # rad^2) and of the variance the filter predicted for it; see pose_sigma.
        self.innovation_means = (np.zeros(6), np.zeros(6))
        self.n_innovations = 0
        # The IMU's acceleration in W integrated once (m/s) and twice (m) from the start, on
        # the IMU samples alone (no pose correction): what a pose source's displacements are
        # compared with (hapticnav.odometry.scale_drift).
        self.imu_velocity_W = [0.0, 0.0, 0.0]
        self.imu_position_W = [0.0, 0.0, 0.0]

    # ------------------------------------------------------------------ prediction
    def _propagate(self, x: NominalState, P: np.ndarray, f, w, dt: float):
        """One step of length ``dt`` with the (bias-uncorrected) sample ``f``, ``w`` (3 each:
        arrays or sequences of floats): :meth:`_propagate_nominal`, then
        :meth:`_propagate_covariance`."""
        if dt <= 0.0:
            return x, P
        xn, step = self._propagate_nominal(x, f, w, dt)
        return xn, self._propagate_covariance(P, step)

    def _propagate_nominal(self, x: NominalState, f, w, dt: float):
        """The nominal state after a step of length ``dt`` > 0, and what the covariance's step
        needs (``(q, f_c, w_c, dt)`` as floats, for :meth:`_propagate_covariance`); leaves the
        step's acceleration less gravity in ``self._a_W``.

        The elementwise maths is on Python floats (for 3-vectors numpy's per-call cost is most
        of the time); every matrix product is numpy's on the same operands as the textbook
        form (``R_mid @ f_c``, ``R @ [-f_c dt]x``, ``F @ P @ F.T``), so the result is the same
        to the bit (``tests/odometry/test_ekf_step.py``).
        """
        qw, qx, qy, qz = x.q.tolist()
        b_a, b_g = x.b_a.tolist(), x.b_g.tolist()
        f0, f1, f2 = _floats3(f)
        w0, w1, w2 = _floats3(w)
        fx, fy, fz = f0 - b_a[0], f1 - b_a[1], f2 - b_a[2]
        wx, wy, wz = w0 - b_g[0], w1 - b_g[1], w2 - b_g[2]
        # Specific force rotated with the mid-step attitude (second order in w dt).
        h = 0.5 * dt
        a = self._a_W
        np.matmul(
            _rotation(*_times_rotvec(qw, qx, qy, qz, h * wx, h * wy, h * wz)),
            (fx, fy, fz),
            out=a,
        )
        gx, gy, gz = self._g
        ax, ay, az = a.tolist()
        ax, ay, az = ax + gx, ay + gy, az + gz
        nw, nx, ny, nz = _times_rotvec(qw, qx, qy, qz, dt * wx, dt * wy, dt * wz)
        norm = math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
        px, py, pz = x.p.tolist()
        vx, vy, vz = x.v.tolist()
        xn = NominalState(
            np.array(
                (
                    px + vx * dt + 0.5 * ax * dt * dt,
                    py + vy * dt + 0.5 * ay * dt * dt,
                    pz + vz * dt + 0.5 * az * dt * dt,
                )
            ),
            np.array((vx + ax * dt, vy + ay * dt, vz + az * dt)),
            np.array((nw / norm, nx / norm, ny / norm, nz / norm)),
            x.b_a,
            x.b_g,
        )
        return xn, (qw, qx, qy, qz, fx, fy, fz, wx, wy, wz, dt)

    def _propagate_covariance(self, P: np.ndarray, step) -> np.ndarray:
        """``F P F^T + Q dt`` (symmetrised, a new array) for the step ``(q, f_c, w_c, dt)`` of
        :meth:`_propagate_nominal` (``F`` at the attitude before the step)."""
        qw, qx, qy, qz, fx, fy, fz, wx, wy, wz, dt = step
        F = self._F
        if dt != self._F_dt:  # (the entries that depend on dt alone: set when it changes)
            F[0, 3] = F[1, 4] = F[2, 5] = dt
            F[6, 12] = F[7, 13] = F[8, 14] = -dt
            self._F_dt, self._q_dt = dt, self._q_rate * dt
        rows = _rotation_rows(qw, qx, qy, qz)
        # -R [f_c]x dt = R [-f_c dt]x (numpy's product); -R dt elementwise on the floats.
        a, b, c = (np.array(rows) @ _skew(-fx * dt, -fy * dt, -fz * dt)).tolist()
        m = -dt
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rows
        F[3:6, 6:12] = (
            (*a, r00 * m, r01 * m, r02 * m),
            (*b, r10 * m, r11 * m, r12 * m),
            (*c, r20 * m, r21 * m, r22 * m),
        )
        # exp([w dt]x)^T, its entries as _rotation computes them.
        (e00, e01, e02), (e10, e11, e12), (e20, e21, e22) = _rotation_rows(
            *_times_rotvec(1.0, 0.0, 0.0, 0.0, dt * wx, dt * wy, dt * wz)
        )
        F[6:9, 6:9] = ((e00, e10, e20), (e01, e11, e21), (e02, e12, e22))
        Pn = F @ P @ F.T
        diagonal = Pn.reshape(-1)[::16]
        diagonal += self._q_dt
        Pn += Pn.T
        Pn *= 0.5
        return Pn

    # ------------------------------------------------------------------ covariance
    @property
    def P(self) -> np.ndarray:
        """The error-state covariance (15 x 15) at :attr:`t` (do not change it in place).

        The prediction propagates the nominal state at every IMU sample and the covariance
        only when it is needed (read here, a pose correction at a buffered step, a step leaving
        the buffer): the same products on the same operands in the same order, so the same
        numbers to the bit, without the covariance steps a correction's re-integration
        replaces before anything reads them.
        """
        if not self._buffer:
            return self._P0
        return self._covariance_at(len(self._buffer) - 1)

    @P.setter
    def P(self, value: np.ndarray) -> None:
        if self._buffer:
            self._buffer[-1].P = value
        else:
            self._P0 = value

    def _covariance_at(self, i: int) -> np.ndarray:
        """The covariance of buffered step ``i``, computing those of the steps before it that
        are not yet known (the buffer's first step's always is)."""
        buf = self._buffer
        j = i
        while buf[j].P is None:
            j -= 1
        P = buf[j].P
        for k in range(j + 1, i + 1):
            step = buf[k]
            P = step.P = self._step_covariance(P, step)
        return P

    def _step_covariance(self, P: np.ndarray, step: _Step) -> np.ndarray:
        """The covariance of buffered ``step`` from its predecessor's ``P`` (the same for a
        step of zero length)."""
        return P if step.step is None else self._propagate_covariance(P, step.step)

    def predict(self, t_s: float, f_B, w_B) -> bool:
        """Advances to ``t_s`` with the IMU sample taken at ``t_s``; False if it was refused.

        A refused sample (non-finite, wrong size) is replaced by the last good one.
        """
        f = np.array(f_B, dtype=float).reshape(-1)
        w = np.array(w_B, dtype=float).reshape(-1)
        good = f.shape == (3,) and w.shape == (3,)
        if good:
            fl, wl = f.tolist(), w.tolist()
            good = all(map(math.isfinite, fl)) and all(map(math.isfinite, wl))
        if not good:
            self.n_bad_imu += 1
            if self._f is None:
                f, w = -quat_to_rotation(self.x.q).T @ self.g + self.x.b_a, self.x.b_g.copy()
            else:
                f, w = self._f, self._w
            fl, wl = f.tolist(), w.tolist()
        if not math.isfinite(t_s) or t_s < self.t:
            self.n_bad_imu += 1
            return False
        if self._f is None:
            f_mid, w_mid = fl, wl
        else:
            (a0, a1, a2), (b0, b1, b2) = self._fl, self._wl
            f_mid = (0.5 * (a0 + fl[0]), 0.5 * (a1 + fl[1]), 0.5 * (a2 + fl[2]))
            w_mid = (0.5 * (b0 + wl[0]), 0.5 * (b1 + wl[1]), 0.5 * (b2 + wl[2]))
        dt = t_s - self.t
        step = None
        if dt > 0.0:
            self.x, step = self._propagate_nominal(self.x, f_mid, w_mid, dt)
        if dt > 0.0:
            # The IMU's own displacement: its acceleration in W (the step's, rotated with the
            # estimated attitude and bias) integrated twice.
            ax, ay, az = self._a_W.tolist()
            gx, gy, gz = self._g
            ax, ay, az = ax + gx, ay + gy, az + gz
            v, p = self.imu_velocity_W, self.imu_position_W
            h = 0.5 * dt * dt
            p[0] += v[0] * dt + ax * h
            p[1] += v[1] * dt + ay * h
            p[2] += v[2] * dt + az * h
            v[0] += ax * dt
            v[1] += ay * dt
            v[2] += az * dt
        self.t = float(t_s)
        # The stored sample is this method's own array (f, w are fresh copies of the input);
        # a buffered step shares the nominal state, which is replaced, never changed in place.
        if f is self._f:
            f, w = f.copy(), w.copy()
        self._f, self._w, self._fl, self._wl = f, w, fl, wl
        buf = self._buffer
        new = _Step(self.t, f, w, self.x, None, step)
        if not buf:  # the buffer's first step has a known covariance
            new.P = self._step_covariance(self._P0, new)
        buf.append(new)
        while buf[0].t < self.t - self.history_s:
            if buf[1].P is None:
                buf[1].P = self._step_covariance(buf[0].P, buf[1])
            buf.popleft()
        self.n_predictions += 1
        return bool(good)

    # ------------------------------------------------------------------ correction
    def _update(self, x: NominalState, P: np.ndarray, p_m, q_m, sigma_p, sigma_th):
        residual = np.empty(6)
        residual[0:3] = p_m - x.p
        residual[3:6] = quat_to_rotvec(quat_multiply(_conj(x.q), q_m))
        # H selects dp and dth.
        idx = _POSE_ROWS
        S = P[_POSE_BLOCK]
        R_meas = np.array((sigma_p**2,) * 3 + (sigma_th**2,) * 3)
        S.flat[::7] += R_meas
        S_inv = np.linalg.inv(S)
        chi2 = float(residual @ S_inv @ residual)
        PHt = P[:, idx]
        K = PHt @ S_inv
        dx = K @ residual
        IKH = np.eye(15)
        IKH[:, idx] -= K
        Pn = IKH @ P @ IKH.T + (K * R_meas) @ K.T
        xn = NominalState(
            x.p + dx[0:3],
            x.v + dx[3:6],
            quat_multiply(x.q, quat_from_rotvec(dx[6:9])),
            x.b_a + dx[9:12],
            x.b_g + dx[12:15],
        )
        xn.q /= np.linalg.norm(xn.q)
        G = np.eye(15)
        G[6:9, 6:9] -= skew(0.5 * dx[6:9])
        Pn = G @ Pn @ G.T
        Pn = 0.5 * (Pn + Pn.T)
        return xn, Pn, chi2, residual

    def correct_pose(
        self, t_capture_s: float, p_WB, q_WB, sigma_p_m: float, sigma_th_rad: float
    ) -> PoseUpdate:
        """Corrects with a pose captured at ``t_capture_s`` (see the module docstring)."""
        p_m = np.asarray(p_WB, dtype=float).reshape(-1)
        q_m = np.asarray(q_WB, dtype=float).reshape(-1)
        ok = (
            p_m.shape == (3,)
            and bool(np.all(np.isfinite(p_m)))
            and is_unit_quaternion(q_m)
            and math.isfinite(sigma_p_m)
            and math.isfinite(sigma_th_rad)
            and sigma_p_m > 0
            and sigma_th_rad > 0
            and math.isfinite(t_capture_s)
        )
        if not ok:
            self.n_rejected += 1
            return PoseUpdate(REJECTED_INPUT)
        q_m = q_m / np.linalg.norm(q_m)
        if t_capture_s > self.t + 1e-9:
            self.n_rejected += 1
            return PoseUpdate(REJECTED_FUTURE)
        if not self.latency_compensation or not self._buffer:
            return self._finish_update(self.x, self.P, p_m, q_m, sigma_p_m, sigma_th_rad, [])
        buf = self._buffer
        if t_capture_s < buf[0].t - 1e-9:
            self.n_rejected += 1
            return PoseUpdate(REJECTED_TOO_OLD)
        # Last buffered step at or before the capture.
        i = len(buf) - 1
        while i > 0 and buf[i].t > t_capture_s + 1e-9:
            i -= 1
        base = buf[i]
        later = [buf[j] for j in range(i + 1, len(buf))]
        x, P = base.x, self._covariance_at(i)
        if later and t_capture_s > base.t:  # (a capture at a buffered step needs no step)
            f_mid = base.f + (later[0].f - base.f) * 0.5 * (t_capture_s - base.t) / max(
                later[0].t - base.t, 1e-12
            )
            w_mid = base.w + (later[0].w - base.w) * 0.5 * (t_capture_s - base.t) / max(
                later[0].t - base.t, 1e-12
            )
            x, P = self._propagate(x, P, f_mid, w_mid, t_capture_s - base.t)
        return self._finish_update(
            x, P, p_m, q_m, sigma_p_m, sigma_th_rad, later, t_capture_s, base
        )

    def _record_innovation(self, P, residual, sigma_p, sigma_th) -> None:
        """Adds a pose's squared residual per axis, and the variance the filter predicted for
        it (``H P H^T + R``'s diagonal), to the exponential means of :meth:`pose_sigma`."""
        predicted = P.reshape(-1)[_POSE_DIAGONAL]
        predicted[:3] += sigma_p * sigma_p
        predicted[3:] += sigma_th * sigma_th
        self.n_innovations += 1
        # The first poses: the plain mean (no bias towards the zero start).
        w = max(2.0 / (INNOVATION_WINDOW_POSES + 1), 1.0 / self.n_innovations)
        observed, expected = self.innovation_means
        observed += w * (residual * residual - observed)
        expected += w * (predicted - expected)

    def pose_sigma(self) -> tuple[float, float]:
        """``(position std m, attitude std rad)`` of the estimate: the covariance's (the
        square root of the largest eigenvalue of its position and attitude blocks), with the
        largest significant excess of an axis' observed over its predicted innovation variance
        added (see the module docstring)."""
        P = self.P
        var_p = max(_largest_eigenvalue_sym3(P[0:3, 0:3].tolist()), 0.0)
        var_th = max(_largest_eigenvalue_sym3(P[6:9, 6:9].tolist()), 0.0)
        if self.n_innovations:
            observed, expected = self.innovation_means
            # The mean's own spread for a consistent filter, relative to the predicted s: an
            # axis' squared residual has variance 2 s^2, and an exponential mean of weight w
            # of such samples w / (2 - w) of it.
            w = max(2.0 / (INNOVATION_WINDOW_POSES + 1), 1.0 / self.n_innovations)
            limit = 1.0 + INNOVATION_EXCESS_SIGMAS * math.sqrt(2.0 * w / (2.0 - w))
            excess = [
                o - e if o > e * limit else 0.0
                for o, e in zip(observed.tolist(), expected.tolist(), strict=True)
            ]
            var_p += max(excess[0], excess[1], excess[2])
            var_th += max(excess[3], excess[4], excess[5])
        return math.sqrt(var_p), math.sqrt(var_th)

    def _finish_update(self, x, P, p_m, q_m, sigma_p, sigma_th, later, t_c=None, base=None):
        xn, Pn, chi2, residual = self._update(x, P, p_m, q_m, sigma_p, sigma_th)
        self._record_innovation(P, residual, sigma_p, sigma_th)
        scale = 1.0
        if self.outlier_chi2 > 0 and chi2 > self.outlier_chi2:
            if self.consecutive_rejections < self.max_consecutive_rejections:
                self.n_rejected += 1
                self.consecutive_rejections += 1
                return PoseUpdate(REJECTED_OUTLIER, chi2=chi2, residual=residual)
            # Accepted after a run of rejections: the filter is overconfident (module doc).
            scale = chi2 / _POSE_DOF
            xn, Pn, _, _ = self._update(x, P * scale, p_m, q_m, sigma_p, sigma_th)
            self.n_inflations += 1
        self.consecutive_rejections = 0
        self.n_accepted += 1
        self.last_accepted_capture_s = self.t if t_c is None else t_c
        if t_c is None:
            self.x, self.P = xn, Pn  # (the last buffered step's covariance, if any)
            if self._buffer:
                self._buffer[-1].x = xn
            return PoseUpdate(ACCEPTED, chi2=chi2, residual=residual, covariance_scale=scale)
        # Re-integrate the buffered samples after the capture time.
        x, P, t_prev = xn, Pn, t_c
        f_prev = base.f
        w_prev = base.w
        if later:
            if t_c > base.t:  # (a capture at a buffered step: its sample)
                frac = (t_c - base.t) / max(later[0].t - base.t, 1e-12)
                f_prev = base.f + frac * (later[0].f - base.f)
                w_prev = base.w + frac * (later[0].w - base.w)
        else:
            # The capture lies after the last IMU step (within 1e-9 s): nothing to replay.
            self.x, self.P = x, P  # (the last buffered step's)
            self._buffer[-1].x = x
            return PoseUpdate(ACCEPTED, chi2=chi2, residual=residual, covariance_scale=scale)
        # The nominal state of every later step; the covariance of the first (from the
        # corrected one at t_c), the others' when needed (P).
        for k, step in enumerate(later):
            dt = step.t - t_prev
            transition = None
            if dt > 0.0:
                f_mid, w_mid = 0.5 * (f_prev + step.f), 0.5 * (w_prev + step.w)
                x, transition = self._propagate_nominal(x, f_mid, w_mid, dt)
            step.x, step.step = x, transition
            step.P = None if k else self._step_covariance(P, step)
            t_prev, f_prev, w_prev = step.t, step.f, step.w
        self.x = x
        return PoseUpdate(
            ACCEPTED,
            chi2=chi2,
            residual=residual,
            n_repropagated=len(later),
            covariance_scale=scale,
        )

    # ------------------------------------------------------------------ outputs
    def imu_displacement_at(self, t_s: float) -> np.ndarray:
        """The IMU's twice-integrated acceleration in W (:attr:`imu_position_W`) at ``t_s``
        (at or a little before the filter's time: extrapolated back with
        :attr:`imu_velocity_W`), m."""
        v, p = self.imu_velocity_W, self.imu_position_W
        back = self.t - t_s
        return np.array((p[0] - v[0] * back, p[1] - v[1] * back, p[2] - v[2] * back))

    def state_at(self, t_s: float) -> NominalState | None:
        """The buffered nominal state at the last IMU step at or before ``t_s`` (or None)."""
        best = None
        for step in self._buffer:
            if step.t <= t_s + 1e-9:
                best = step
            else:
                break
        return None if best is None else best.x.copy()

    def angular_velocity_W(self) -> np.ndarray:
        """Bias-corrected angular velocity of B in W, expressed in W, rad/s."""
        if self._w is None:
            return np.zeros(3)
        return _rotation(*self.x.q.tolist()) @ (self._w - self.x.b_g)

    def vehicle_state(self) -> np.ndarray:
        """The estimate as the plant's 13-vector ``[q_wxyz, p_WB, w_WB_W, v_WB_W]``."""
        return self.write_vehicle_state(np.empty(13))

    def write_vehicle_state(self, out: np.ndarray) -> np.ndarray:
        """:meth:`vehicle_state` into ``out`` (13, or the first 13 of a longer vector)."""
        x = self.x
        out[0:4] = x.q
        out[4:7] = x.p
        if self._w is None:
            out[7:10] = 0.0
        else:
            (w0, w1, w2), (b0, b1, b2) = self._wl, x.b_g.tolist()
            out[7:10] = _rotation(*x.q.tolist()) @ (w0 - b0, w1 - b1, w2 - b2)
        out[10:13] = x.v
        return out

    def position_sigma_m(self) -> float:
        """Largest position std (sqrt of the largest eigenvalue of the position block), m."""
        return math.sqrt(max(_largest_eigenvalue_sym3(self.P[0:3, 0:3].tolist()), 0.0))


def _floats3(a) -> list[float]:
    """A 3-vector (array or sequence) as Python floats."""
    if type(a) is np.ndarray:
        return a.tolist()
    x, y, z = a
    return [float(x), float(y), float(z)]


def _conj(q) -> np.ndarray:
    return np.array([q[0], -q[1], -q[2], -q[3]])


def _rotation(w: float, x: float, y: float, z: float) -> np.ndarray:
    """R (3x3) of the quaternion ``(w, x, y, z)`` given as floats (normalised here)."""
    return np.array(_rotation_rows(w, x, y, z))


def _rotation_rows(w: float, x: float, y: float, z: float):
    """:func:`_rotation`'s rows as tuples of floats."""
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return (
        (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


def _skew(x: float, y: float, z: float) -> np.ndarray:
    """``[v]x`` of the vector given as floats."""
    return np.array(((0.0, -z, y), (z, 0.0, -x), (-y, x, 0.0)))


def _times_rotvec(aw, ax, ay, az, px, py, pz) -> tuple[float, float, float, float]:
    """``a ⊗ exp(phi)`` in floats: the quaternion ``a`` times that of the rotation vector."""
    angle = math.sqrt(px * px + py * py + pz * pz)
    if angle < 1e-12:
        bw, bx, by, bz = 1.0, 0.5 * px, 0.5 * py, 0.5 * pz
    else:
        s = math.sin(0.5 * angle) / angle
        bw, bx, by, bz = math.cos(0.5 * angle), s * px, s * py, s * pz
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def _largest_eigenvalue_sym3(A) -> float:
    """The largest eigenvalue of a symmetric 3 x 3 matrix (nested lists), in closed form
    (the trigonometric solution of the characteristic cubic)."""
    (a, b, c), (_, d, e), (_, _, f) = A
    off = b * b + c * c + e * e
    q = (a + d + f) / 3.0
    if off <= 1e-300:
        return max(a, d, f)
    p2 = (a - q) ** 2 + (d - q) ** 2 + (f - q) ** 2 + 2.0 * off
    p = math.sqrt(p2 / 6.0)
    # det((A - q I) / p) / 2, clipped to [-1, 1] against rounding.
    a_, d_, f_ = (a - q) / p, (d - q) / p, (f - q) / p
    b_, c_, e_ = b / p, c / p, e / p
    r = 0.5 * (a_ * (d_ * f_ - e_ * e_) - b_ * (b_ * f_ - e_ * c_) + c_ * (b_ * e_ - d_ * c_))
    phi = math.acos(min(max(r, -1.0), 1.0)) / 3.0
    return q + 2.0 * p * math.cos(phi)
