"""The VO's scale against the IMU's: a VO stream whose scale drifts trips the VO's health
monitor with the cause named, though the EKF fuses that stream; a metric one does not."""

import math

import numpy as np
import pytest
from test_ekf import RATE, imu_sample

from hapticnav.common.rotation import quat_from_rotvec
from hapticnav.health.checks import VisualOdometryCheck
from hapticnav.health.params import HealthParams
from hapticnav.odometry.ekf import EkfNoise, ErrorStateEkf, NominalState
from hapticnav.odometry.scale_drift import ScaleDriftEstimator

OMEGA = np.array([2 * math.pi / 4, 2 * math.pi / 6, 2 * math.pi / 5])  # rad/s, per axis
AMPLITUDE = np.array([0.4, 0.3, 0.05])  # m: teleoperated legs back and forth
PHASE = np.array([0.0, 1.0, 0.0])


def _position(t):
    return np.array([0.0, 0.0, 1.2]) + AMPLITUDE * np.sin(OMEGA * t + PHASE)


def _velocity(t):
    return AMPLITUDE * OMEGA * np.cos(OMEGA * t + PHASE)


def _acceleration(t):
    return -AMPLITUDE * OMEGA**2 * np.sin(OMEGA * t + PHASE)


def _ekf_at_start():
    """The EKF at the true state of the flight's start, with small initial stds."""
    x0 = NominalState(_position(0.0), _velocity(0.0), np.array([1.0, 0, 0, 0]), np.zeros(3),
                      np.zeros(3))  # fmt: skip
    sigma0 = np.r_[np.full(3, 0.005), np.full(3, 0.05), np.full(3, 0.01), np.full(3, 0.05),
                   np.full(3, 0.005)]  # fmt: skip
    return ErrorStateEkf(t0_s=0.0, x0=x0, sigma0=sigma0, noise=EkfNoise())


def _flight(scale_of_t, duration_s=14.0, seed=2):
    """IMU at 500 Hz into the EKF, VO poses at 30 Hz (3 mm noise, scaled about the start by
    ``scale_of_t``) fused by it and fed to the estimator with the IMU's displacement; the
    VO monitor at 20 Hz. Returns (times of the estimates, scales, the monitor's first cause
    and its time)."""
    rng = np.random.default_rng(seed)
    ekf = _ekf_at_start()
    params = HealthParams()
    estimator = ScaleDriftEstimator(params.vo_scale_window_s, params.vo_scale_min_excitation_m)
    check = VisualOdometryCheck(params)
    anchor = _position(0.0)
    sp, sth = 0.01, math.radians(0.5)
    times, scales, cause = [], [], None
    last = (-1.0, 0.0)
    for k in range(1, int(duration_s * RATE) + 1):
        t = k / RATE
        f, w = imu_sample(np.eye(3), _acceleration(t), np.zeros(3), np.zeros(3), np.zeros(3), rng)
        ekf.predict(t, f, w)
        if k % round(RATE / 30) == 0:
            p_vo = anchor + scale_of_t(t) * (_position(t) - anchor) + rng.normal(0, 0.003, 3)
            ekf.correct_pose(t, p_vo, quat_from_rotvec(rng.normal(0, 0.002, 3)), sp, sth)
            estimator.add(t, p_vo, ekf.imu_displacement_at(t))
            scale, excitation = estimator.estimate()
            last = (scale if math.isfinite(scale) else -1.0, excitation)
            if math.isfinite(scale):
                times.append(t)
                scales.append(scale)
        if k % round(RATE / 20) == 0 and cause is None:
            found = check.update(t, 3.0, 1.0, last)
            if found:
                cause = (t, found)
    return np.array(times), np.array(scales), cause


def test_a_metric_vo_keeps_a_scale_of_one_and_does_not_trip_the_monitor():
    times, scales, cause = _flight(lambda t: 1.0)
    assert cause is None
    assert len(times) > 100  # observed most of the time (the legs' accelerations)
    assert np.all(np.abs(scales - 1.0) < 0.1)  # the filter's start-up in the first windows
    assert np.all(np.abs(scales[times > 3.0] - 1.0) < 0.05)


def test_a_vo_whose_scale_drifts_is_named_though_the_ekf_follows_it():
    def drift(t):
        return 1.0 + 0.05 * max(t - 3.0, 0.0)  # 5 % a second from 3 s on

    times, scales, cause = _flight(drift)
    # The displacements' ratio over the window: the scale half a window ago and its growth
    # (the map stretches as the vehicle moves), rising with it.
    late = times > 7.0
    lagged = np.array([drift(t - 2.0) for t in times[late]])
    assert np.all(scales[late] > lagged - 0.05) and np.all(scales[late] < lagged + 0.35)
    assert np.corrcoef(times[late], scales[late])[0, 1] > 0.9
    assert cause is not None
    t, message = cause
    assert "visual odometry: scale drift" in message and "x the IMU's" in message
    # The drift passes 12.5 % at 5.5 s; the fit (over 4 s) passes it about a second later, and
    # it must hold 1 s.
    assert 6.5 < t < 9.0


def test_the_estimate_needs_motion_and_restarts_after_a_gap():
    estimator = ScaleDriftEstimator(window_s=2.0, min_excitation_m=0.02)
    for k in range(90):  # a glide at constant speed: no scale in it
        t = k / 30
        estimator.add(t, [0.2 * t, 0.0, 2.0], [0.1 * t, 0.0, 1.0])
    scale, excitation = estimator.estimate()
    assert math.isnan(scale) and excitation < 1e-9
    for k in range(90, 150):  # the legs: defined, twice the IMU's (a VO at scale 2)
        t = k / 30
        estimator.add(t, 2 * _position(t), _position(t))
    assert estimator.estimate()[0] == pytest.approx(2.0, rel=1e-9)
    estimator.add(10.0, [0.0, 0.0, 1.0], [0.0, 0.0, 0.0])  # after a gap: a new window
    assert len(estimator) == 1 and math.isnan(estimator.estimate()[0])
    with pytest.raises(ValueError, match="window_s"):
        ScaleDriftEstimator(window_s=0.0)
