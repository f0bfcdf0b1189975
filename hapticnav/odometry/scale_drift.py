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
