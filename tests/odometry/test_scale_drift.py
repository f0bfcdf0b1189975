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
from hapticnav.odometry.scale_drift import ScaleDriftEstimator, TakeoffScaleFit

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


# ---------------------------------------------------------------- the take-off's scale
def _smooth_step(t, t0, duration, distance):
    """A minimum-jerk move of ``distance`` from ``t0`` over ``duration``: position, velocity
    and acceleration (scalars)."""
    u = np.clip((t - t0) / duration, 0.0, 1.0)
    p = distance * (10 * u**3 - 15 * u**4 + 6 * u**5)
    v = distance * (30 * u**2 - 60 * u**3 + 30 * u**4) / duration
    a = distance * (60 * u - 180 * u**2 + 120 * u**3) / duration**2
    inside = (t > t0) & (t < t0 + duration)
    return p, np.where(inside, v, 0.0), np.where(inside, a, 0.0)


def _takeoff_flight(t):
    """A climb of 1.15 m over 3 s from rest at t = 0, then a sideways leg of 0.6 m: (position
    relative to the start, velocity, acceleration), each (len(t), 3)."""
    z = _smooth_step(t, 0.0, 3.0, 1.15)
    y = _smooth_step(t, 3.5, 2.0, -0.6)
    zero = np.zeros_like(t)
    return tuple(np.column_stack((zero, y[i], z[i])) for i in range(3))


def _fly_takeoff_fit(scale, bias_error, running_bias_drift, noise_m, horizon_s=5.0, seed=0):
    """A TakeoffScaleFit fed as the VO system feeds it: the VO's camera positions scaled by
    ``scale`` about the start (plus white noise), the EKF's running IMU integral at 500 Hz
    with its running bias (the bias frozen at the start is off by ``bias_error``, and the
    running one drifts from it at ``running_bias_drift`` m/s^2 per s, as an EKF fusing a
    short map learns), level attitude; frames at 30 Hz from the start at rest."""
    rng = np.random.default_rng(seed)
    dt = 1.0 / 500.0
    t_imu = np.arange(0.0, 6.0 + dt / 2, dt)
    _, _, a_true = _takeoff_flight(t_imu)
    b_run = bias_error + np.outer(t_imu, running_bias_drift)  # the EKF's bias error per step
    a_meas = a_true + b_run  # the EKF's acceleration: the truth plus its bias error
    v_imu = np.vstack([np.zeros(3), np.cumsum(0.5 * (a_meas[1:] + a_meas[:-1]) * dt, axis=0)])
    p_imu = np.vstack([np.zeros(3), np.cumsum(0.5 * (v_imu[1:] + v_imu[:-1]) * dt, axis=0)])
    c0 = np.array([-3.35, 0.0, 0.1])
    fit = TakeoffScaleFit(horizon_s=horizon_s, p_BC=[0.15, 0.0, 0.0])
    b_true = np.array([0.03, -0.02, 0.05])  # the bias; the EKF's is this minus its error
    R = np.eye(3)
    for t in np.arange(0.0, 6.0, 1.0 / 30.0):
        i = int(round(t / dt))
        b_ekf = b_true - b_run[i]
        p_rel, _, _ = _takeoff_flight(np.array([t]))
        c = c0 + scale * p_rel[0] + noise_m * rng.standard_normal(3)
        if t == 0.0:
            fit.start(t, c0, np.zeros(3), R, v_imu[i], p_imu[i], b_ekf)
        else:
            fit.add(t, c, R, v_imu[i], p_imu[i], b_ekf)
    return fit


@pytest.mark.parametrize("scale", [0.97, 1.0, 1.03])
def test_the_takeoff_fit_measures_the_maps_scale_through_a_bias_error_and_its_drift(scale):
    # The frozen bias is 8 mm/s^2 off (0.5 s of static frames leave about that) and the
    # EKF's running bias drifts by 5 mm/s^2 per second as it fuses the map: the fit's
    # constant term takes the first, the frozen-bias correction the second.
    fit = _fly_takeoff_fit(scale, np.array([0.004, -0.003, 0.008]), np.array([0.0, 0.002, 0.005]),
                           noise_m=0.002)  # fmt: skip
    s, sigma = fit.estimate()
    assert s == pytest.approx(scale, rel=0.002)
    assert 0 < sigma < 0.002
    assert fit.largest_displacement_m > 1.0


def test_the_takeoff_fit_with_the_running_bias_would_read_the_drift():
    # The same flight fed a constant (frozen) bias but the running integral: the 5 mm/s^2/s
    # drift of the running bias is then a scale error of several per cent. The correction of
    # the running integral is what keeps the fit metric.
    dt = 1.0 / 500.0
    drift = np.array([0.0, 0.0, 0.005])
    fit = _fly_takeoff_fit(1.0, np.zeros(3), drift, noise_m=0.0)
    assert fit.estimate()[0] == pytest.approx(1.0, abs=1e-3)
    t_imu = np.arange(0.0, 6.0 + dt / 2, dt)
    _, _, a_true = _takeoff_flight(t_imu)
    a_meas = a_true + np.outer(t_imu, drift)
    v_imu = np.vstack([np.zeros(3), np.cumsum(0.5 * (a_meas[1:] + a_meas[:-1]) * dt, axis=0)])
    p_imu = np.vstack([np.zeros(3), np.cumsum(0.5 * (v_imu[1:] + v_imu[:-1]) * dt, axis=0)])
    blind = TakeoffScaleFit(horizon_s=5.0)
    c0 = np.zeros(3)
    for t in np.arange(0.0, 6.0, 1.0 / 30.0):
        i = int(round(t / dt))
        p_rel, _, _ = _takeoff_flight(np.array([t]))
        if t == 0.0:
            blind.start(t, c0, np.zeros(3), np.eye(3), v_imu[i], p_imu[i], np.zeros(3))
        else:
            blind.add(t, c0 + p_rel[0], np.eye(3), v_imu[i], p_imu[i], np.zeros(3))
    assert abs(blind.estimate()[0] - 1.0) > 0.01


def test_the_takeoff_fit_says_nothing_before_its_horizon_or_without_a_takeoff():
    fit = _fly_takeoff_fit(1.0, np.zeros(3), np.zeros(3), noise_m=0.001, horizon_s=7.0)
    assert not fit.ready and math.isnan(fit.estimate()[0])
    hover = TakeoffScaleFit(horizon_s=1.0)
    hover.start(0.0, np.zeros(3), np.zeros(3), np.eye(3), np.zeros(3), np.zeros(3), np.zeros(3))
    for t in np.arange(1 / 30, 2.0, 1 / 30):
        hover.add(t, np.full(3, 1e-4), np.eye(3), np.zeros(3), np.zeros(3), np.zeros(3))
    assert hover.ready and math.isnan(hover.estimate()[0])  # no take-off: no scale


def test_the_takeoff_fit_refuses_bad_arguments():
    with pytest.raises(ValueError, match="horizon_s"):
        TakeoffScaleFit(horizon_s=0.0)
    with pytest.raises(ValueError, match="p_BC"):
        TakeoffScaleFit(p_BC=[0.0, math.nan, 0.0])
