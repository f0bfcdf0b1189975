"""The scale of a monocular VO's displacements against the IMU's, over a sliding window (plain
numpy, no Drake).

A monocular VO knows its translation up to a scale; ours takes it from the EKF at its
initialisation, and a VO whose map scale drifts afterwards reports displacements too long or
too short. The EKF fuses those poses, so its own position and velocity follow the drift: they
cannot reveal it. The accelerometer can: its acceleration, in W (with the filter's attitude,
which the scale does not affect), integrated twice is a metric displacement ``D(t)``
(:attr:`hapticnav.odometry.ekf.ErrorStateEkf.imu_position_W`) that the VO's positions ``p(t)``
must follow, up to a scale ``s`` (1 for a metric VO), the unknown velocity at the window's start
and a constant acceleration (an accelerometer bias the filter has not learnt, a tilt)::

    p(t) = s D(t) + c0 + c1 t + c2 t^2     (per axis; s shared)

Over the poses of the last ``window_s``, with every axis of ``p`` and ``D`` made orthogonal to
``[1, t, t^2]`` (the parts a constant velocity and acceleration explain), the least-squares
scale is ``s = sum(D' . p') / sum(D' . D')``: the ratio of the VO's translation to the IMU's
over the motion the IMU sees change. It is defined only when that motion is large enough
against the VO's noise: the RMS of ``D'`` (the *excitation*) must reach ``min_excitation_m``; a
hover or a straight glide at constant speed says nothing about the scale. (Visual-inertial
scale estimation in the manner of Nützi et al., "Fusion of IMU and vision for absolute scale
estimation in monocular SLAM", J. Intell. Robot. Syst. 2011, on a sliding window.)

A gap between two poses longer than ``max_gap_s`` (the VO lost, re-initialising: a new map,
possibly another scale) starts a new window.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from hapticnav.common.errors import check_interval, check_positive

#: The fewest poses a window needs for a scale (the fit has 10 unknowns over 3 axes).
MIN_POSES = 8


class ScaleDriftEstimator:
    """The VO-to-IMU scale over a sliding window (see the module docstring).

    Args:
        window_s: length of the window, s.
        min_excitation_m: the least RMS of the IMU displacement's non-polynomial part for the
            scale to be defined, m.
        max_gap_s: a longer gap between two poses starts a new window, s.
    """

    def __init__(self, window_s: float = 4.0, min_excitation_m: float = 0.03, max_gap_s=0.25):
        check_positive("window_s", window_s)
        check_positive("min_excitation_m", min_excitation_m)
        check_interval("max_gap_s", max_gap_s, above=0, inf=True)
        self.window_s = float(window_s)
        self.min_excitation_m = float(min_excitation_m)
        self.max_gap_s = float(max_gap_s)
        self._samples: deque[tuple[float, np.ndarray, np.ndarray]] = deque()

    def clear(self) -> None:
        """Forget every pose."""
        self._samples.clear()

    def __len__(self) -> int:
        return len(self._samples)

    def add(self, t_s: float, p_W, imu_displacement_W) -> None:
        """A pose source's position ``p_W`` (3, m) captured at ``t_s`` and the IMU's
        displacement at that time (3, m)."""
        samples = self._samples
        if samples and not (t_s - samples[-1][0] <= self.max_gap_s):
            samples.clear()  # a gap (or time going back): a new window
        samples.append(
            (float(t_s), np.asarray(p_W, float).reshape(3), np.asarray(imu_displacement_W, float))
        )
        while samples[0][0] < t_s - self.window_s:
            samples.popleft()

    def estimate(self) -> tuple[float, float]:
        """``(scale, excitation_m)``: the VO-to-IMU translation ratio over the window (NaN when
        the window has too few poses, spans less than half ``window_s`` or its excitation is
        under ``min_excitation_m``) and the excitation (RMS of the IMU displacement's
        non-polynomial part, m; 0 without a window)."""
        samples = self._samples
        n = len(samples)
        if n < MIN_POSES or samples[-1][0] - samples[0][0] < 0.5 * self.window_s:
            return math.nan, 0.0
        t = np.fromiter((s[0] for s in samples), float, n)
        p = np.array([s[1] for s in samples])
        d = np.array([s[2] for s in samples])
        tau = (t - t[0]) / (t[-1] - t[0])  # in [0, 1]: a well-conditioned basis
        basis, _ = np.linalg.qr(np.column_stack((np.ones(n), tau, tau * tau)))
        p -= basis @ (basis.T @ p)
        d -= basis @ (basis.T @ d)
        dd = float(np.einsum("ij,ij->", d, d))
        excitation = math.sqrt(dd / n)
        if not excitation >= self.min_excitation_m:
            return math.nan, excitation
        return float(np.einsum("ij,ij->", d, p)) / dd, excitation


class TakeoffScaleFit:
    """The map's scale over its first seconds of flight from rest, against the IMU.

    An inertial-only initialisation (Campos et al., "Inertial-only optimization for
    visual-inertial initialization", ICRA 2020), here with the start known: the vehicle rests
    at the map's first keyframe, where the EKF learnt the accelerometer's bias from the
    static frames. From the last static frame (:meth:`start`, time ``t0``: camera centre
    ``c0``, the EKF's velocity ``v0``) the IMU's acceleration in W with the bias *frozen* at
    its value then, integrated twice from ``v0``, is a metric displacement ``D(t)`` that the
    VO's camera positions ``c(t)`` follow up to the map's scale ``s`` and the bias' error
    ``db`` (constant over the fit)::

        c(t) - c0 = s (D(t) + (R(t) - R0) p_BC) - 0.5 (s db) (t - t0)^2

    (``p_BC`` the camera's position in the body: a rotation moves it). Over the poses of
    ``horizon_s`` (a take-off and the start of the first leg) the least squares give ``s``.
    The bias is frozen: the EKF fusing a map of the wrong scale learns part of that error as
    a bias change (the VO's accelerations are the map's), which an integral with the EKF's
    running bias would follow. Its running integral ``imu_p`` (with the running bias ``b``)
    is corrected by the double integral of ``R (b - b0)``, sampled per frame: ``b`` changes
    only at the EKF's pose corrections.

    The fit says nothing without a take-off: it is defined once the poses span ``horizon_s``
    and the IMU's displacement reached ``min_displacement_m``. The bias' random walk over the
    fit (EuRoC's ADIS16448 calibration: 3e-3 m/s^3/sqrt(Hz)) is what it cannot take out: about
    1 % on the vision-only experiment's seeds (docs/odometry.md, "The take-off's scale").

    Args:
        horizon_s: the fit's length from the last static frame, s.
        min_displacement_m: the least IMU displacement of the fit, m.
        p_BC: the camera's position in the body frame, m.
    """

    def __init__(self, horizon_s: float = 5.0, min_displacement_m: float = 0.3, p_BC=None):
        check_positive("horizon_s", horizon_s)
        check_positive("min_displacement_m", min_displacement_m)
        lever = np.zeros(3) if p_BC is None else np.asarray(p_BC, dtype=float).reshape(-1)
        if lever.shape != (3,) or not np.all(np.isfinite(lever)):
            raise ValueError(f"p_BC must be a finite 3-vector; got {p_BC!r}")
        self.horizon_s = float(horizon_s)
        self.min_displacement_m = float(min_displacement_m)
        self.p_BC = lever
        self.t0_s = math.nan
        self._N = np.zeros((4, 4))
        self._r = np.zeros(4)
        self._yy = 0.0
        self.n_poses = 0
        self.largest_displacement_m = 0.0
        self.last_s = math.nan

    @property
    def started(self) -> bool:
        return math.isfinite(self.t0_s)

    def start(self, t_s, c_W, v_W, R_WB, imu_v_W, imu_p_W, b_a_B) -> None:
        """The fit starts (again) at this static frame: camera centre ``c_W``, the EKF's
        velocity ``v_W`` and attitude ``R_WB``, its running IMU integral ``imu_v_W`` /
        ``imu_p_W`` and accelerometer bias ``b_a_B``."""
        self.t0_s = float(t_s)
        self._c0 = np.array(c_W, dtype=float).reshape(3)
        self._v0 = np.array(v_W, dtype=float).reshape(3)
        self._R0 = np.array(R_WB, dtype=float).reshape(3, 3)
        self._V0 = np.array(imu_v_W, dtype=float).reshape(3)
        self._P0 = np.array(imu_p_W, dtype=float).reshape(3)
        self._b0 = np.array(b_a_B, dtype=float).reshape(3)
        # The frozen bias' correction, integrated once and twice, and its last integrand.
        self._cv = np.zeros(3)
        self._cp = np.zeros(3)
        self._k = np.zeros(3)
        self._t = self.t0_s
        self._N[:] = 0.0
        self._r[:] = 0.0
        self._yy = 0.0
        self.n_poses = 0
        self.largest_displacement_m = 0.0
        self.last_s = self.t0_s

    def add(self, t_s, c_W, R_WB, imu_v_W, imu_p_W, b_a_B) -> None:
        """A posed frame after the start (same quantities as :meth:`start`, the EKF's)."""
        if not self.started or not t_s > self._t:
            return
        t = float(t_s)
        R = np.asarray(R_WB, dtype=float).reshape(3, 3)
        k = R @ (np.asarray(b_a_B, dtype=float).reshape(3) - self._b0)
        dt = t - self._t
        cv_new = self._cv + 0.5 * (self._k + k) * dt
        self._cp += 0.5 * (self._cv + cv_new) * dt
        self._cv, self._k, self._t = cv_new, k, t
        tau = t - self.t0_s
        D = (
            np.asarray(imu_p_W, dtype=float).reshape(3)
            - self._P0
            + (self._v0 - self._V0) * tau
            + self._cp
            + (R - self._R0) @ self.p_BC
        )
        y = np.asarray(c_W, dtype=float).reshape(3) - self._c0
        A = np.zeros((3, 4))
        A[:, 0] = D
        A[:, 1:] = np.eye(3) * (-0.5 * tau * tau)
        self._N += A.T @ A
        self._r += A.T @ y
        self._yy += float(y @ y)
        self.n_poses += 1
        self.largest_displacement_m = max(self.largest_displacement_m, float(np.linalg.norm(D)))
        self.last_s = t

    @property
    def ready(self) -> bool:
        """Whether the poses span ``horizon_s`` from the start."""
        return self.started and self.last_s - self.t0_s >= self.horizon_s

    def estimate(self) -> tuple[float, float]:
        """``(s, sigma)``: the map's scale against the IMU and its std from the residuals (the
        poses' errors are correlated: a lower bound), NaN while not :attr:`ready` or without a
        take-off (``min_displacement_m``)."""
        if not self.ready or self.largest_displacement_m < self.min_displacement_m:
            return math.nan, math.nan
        try:
            x = np.linalg.solve(self._N, self._r)
            cov = np.linalg.inv(self._N)
        except np.linalg.LinAlgError:
            return math.nan, math.nan
        rss = max(self._yy - 2.0 * float(x @ self._r) + float(x @ self._N @ x), 0.0)
        dof = max(3 * self.n_poses - 4, 1)
        return float(x[0]), math.sqrt(rss / dof * cov[0, 0])
