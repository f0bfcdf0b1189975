"""The visual-inertial scale correction: a VO map whose scale is 8 % short, fused into the EKF
and measured against the IMU, is rescaled until its poses are metric (the position error stops
growing with the distance from the start); a metric map is never corrected; a drift faster
than the corrections can follow still trips the VO's monitor."""

import math

import numpy as np
import pytest
from test_ekf import RATE, imu_sample
from test_scale_drift import _acceleration, _ekf_at_start, _position

from hapticnav.common.errors import ConfigError
from hapticnav.common.rotation import quat_from_rotvec
from hapticnav.health.checks import VisualOdometryCheck
from hapticnav.health.params import HealthParams
from hapticnav.odometry.params import VisualOdometryParams
from hapticnav.odometry.scale_correction import ScaleCorrector, rescale_point
from hapticnav.odometry.scale_drift import ScaleDriftEstimator


def _closed_loop(
    map_scale_of_t, correct=True, duration_s=14.0, seed=3, persistent=math.inf, threshold=None
):
    """IMU at 500 Hz into the EKF; VO poses at 30 Hz: the truth scaled about the start (the
    gauge) by the map's scale (``map_scale_of_t``, the drift of the map itself) times the
    corrections applied so far (``MonocularVO.rescale`` about the gauge scales every later
    pose so), 3 mm noise; the estimator, the corrector and the VO monitor as wired in the
    diagram. Returns (times, VO position errors m, corrector, the monitor's first cause)."""
    rng = np.random.default_rng(seed)
    ekf = _ekf_at_start()
    health = HealthParams()
    estimator = ScaleDriftEstimator(health.vo_scale_window_s, health.vo_scale_min_excitation_m)
    p = VisualOdometryParams()
    corrector = ScaleCorrector(
        threshold=p.scale_correction_threshold if threshold is None else threshold,
        min_excitation_m=p.scale_correction_min_excitation_m,
        gain=p.scale_correction_gain,
        ramp_s=p.scale_correction_ramp_s,
        holdoff_s=health.vo_scale_window_s,
        rate_hz=30.0,
        persistent_threshold=persistent,
        window_s=health.vo_scale_window_s,
    )
    check = VisualOdometryCheck(health)
    gauge = _position(0.0)
    last = (-1.0, 0.0)
    times, errors, cause = [], [], None
    for k in range(1, int(duration_s * RATE) + 1):
        t = k / RATE
        f, w = imu_sample(np.eye(3), _acceleration(t), np.zeros(3), np.zeros(3), np.zeros(3), rng)
        ekf.predict(t, f, w)
        if k % round(RATE / 30) == 0:
            if correct:
                corrector.step(t, *last)
            scale = map_scale_of_t(t) * corrector.accumulated
            p_vo = gauge + scale * (_position(t) - gauge) + rng.normal(0, 0.003, 3)
            ekf.correct_pose(t, p_vo, quat_from_rotvec(rng.normal(0, 0.002, 3)), 0.01, 0.01)
            estimator.add(t, p_vo, ekf.imu_displacement_at(t))
            s, excitation = estimator.estimate()
            last = (s if math.isfinite(s) else -1.0, excitation)
            times.append(t)
            errors.append(np.linalg.norm(p_vo - _position(t)))
        if k % round(RATE / 20) == 0 and cause is None:
            found = check.update(t, 3.0, 1.0, last)
            if found:
                cause = (t, found)
    return np.array(times), np.array(errors), corrector, cause


def test_a_map_8_percent_short_is_rescaled_until_its_poses_are_metric():
    times, errors, corrector, cause = _closed_loop(lambda t: 0.92)
    assert cause is None
    assert 1 <= corrector.n_corrections <= 3
    first = corrector.corrections[0]
    # What the IMU measured: short (the fit reads the error larger, 0.88: the EKF learnt part
    # of it as an accelerometer bias; the gain, 0.5, allows for that).
    assert 0.8 < first.scale < 0.97 and first.factor > 1.0
    # The map's scale is now metric within the threshold, and so are its poses: the error
    # (8 % of up to 0.5 m from the start: up to 4 cm) a third of what it stays without.
    total = 0.92 * corrector.accumulated
    assert abs(total - 1.0) < VisualOdometryParams().scale_correction_threshold
    times0, errors0, corrector0, _ = _closed_loop(lambda t: 0.92, correct=False)
    assert corrector0.n_corrections == 0
    end = times > corrector.corrections[-1].time_s + 1.5
    assert errors0[end].max() > 0.035
    assert np.median(errors[end]) < 0.35 * np.median(errors0[end])
    assert errors[end].max() < 0.025


def test_a_metric_map_is_not_corrected():
    _, errors, corrector, cause = _closed_loop(lambda t: 1.0, duration_s=16.0)
    assert cause is None
    assert corrector.n_corrections == 0 and corrector.accumulated == 1.0
    assert errors.max() < 0.015


def test_a_drift_faster_than_the_corrections_still_trips_the_monitor():
    """5 % a second: more than the correction's hold-off (a window, 4 s) lets it follow."""
    times, _, corrector, cause = _closed_loop(
        lambda t: 1.0 + 0.05 * max(0.0, t - 6.0), duration_s=16.0
    )
    assert corrector.n_corrections >= 1
    assert cause is not None and "scale drift" in cause[1]


def test_a_correction_is_confirmed_then_a_ramp_and_then_waits_a_window():
    corrector = ScaleCorrector(
        threshold=0.03, min_excitation_m=0.05, gain=1.0, ramp_s=0.5, holdoff_s=4.0, rate_hz=10
    )
    assert corrector.step(0.0, -1.0, 0.1) == 1.0  # undefined
    assert corrector.step(0.1, 1.02, 0.1) == 1.0  # within the threshold
    assert corrector.step(0.2, 0.8, 0.04) == 1.0  # too little excitation
    # Beyond the threshold, on one side, for CONFIRM_S (0.5 s): then the median's correction.
    readings = [0.78, 0.8, 0.82, 0.8, 0.79]
    assert [corrector.step(0.3 + 0.1 * k, r, 0.1) for k, r in enumerate(readings)] == [1.0] * 5
    factors = [corrector.step(0.8 + 0.1 * k, 0.8, 0.1) for k in range(5)]
    assert len(set(np.round(factors, 12))) == 1 and factors[0] > 1.0  # five equal steps
    assert math.prod(factors) == pytest.approx(1.0 / 0.8)
    assert corrector.accumulated == pytest.approx(1.0 / 0.8)
    assert corrector.corrections[0].time_s == pytest.approx(0.8)
    # The hold-off: the estimator's window still holds poses at the old scale.
    assert all(corrector.step(1.3 + 0.1 * k, 0.8, 0.1) == 1.0 for k in range(40))
    assert corrector.n_corrections == 1
    # A reading that changes side starts the confirmation again.
    assert corrector.step(5.3, 1.1, 0.1) == 1.0 and corrector.step(5.6, 0.9, 0.1) == 1.0
    assert all(corrector.step(5.7 + 0.1 * k, 0.9, 0.1) == 1.0 for k in range(4))
    assert corrector.step(6.1, 0.9, 0.1) != 1.0
    assert corrector.n_corrections == 2
    assert corrector.corrections[1].factor == pytest.approx(1.0 / 0.9)
    # A new map: nothing under way, a window's wait.
    corrector.restart(7.0)
    assert not corrector.correcting
    assert all(corrector.step(7.0 + 0.1 * k, 0.8, 0.1) == 1.0 for k in range(40))


@pytest.mark.parametrize(
    "field, value",
    [
        ("scale_correction", "yes"),
        ("scale_correction_threshold", 0.0),
        ("scale_correction_threshold", 1.0),
        ("scale_correction_gain", 0.0),
        ("scale_correction_gain", 1.5),
        ("scale_correction_ramp_s", -1.0),
        ("scale_correction_persistent_threshold", 0.0),
    ],
)
def test_bad_scale_correction_parameters_are_named(field, value):
    params = VisualOdometryParams(**{field: value})
    with pytest.raises(ConfigError, match=rf"odometry\.visual_odometry\.{field}.*{value}"):
        params.validate()


def test_the_map_is_scaled_about_its_gauge_unless_that_moves_the_pose_too_far():
    gauge, camera = np.zeros(3), np.array([4.0, 0.0, 0.0])
    # 2 % at 4 m: an 8 cm move of the pose, within 10 cm: about the gauge.
    assert np.array_equal(rescale_point(gauge, camera, 1.02, 0.1), gauge)
    # 5 % at 4 m would move it 20 cm: about the point that moves it 10 cm.
    q = rescale_point(gauge, camera, 1.05, 0.1)
    moved = q + 1.05 * (camera - q) - camera
    assert np.linalg.norm(moved) == pytest.approx(0.1)
    assert np.allclose(np.cross(q - gauge, camera - gauge), 0.0)  # on the way to the gauge
    assert np.allclose(rescale_point(gauge, camera, 0.95, 0.0), camera)  # 0: about the camera


def test_late_in_a_map_only_a_larger_error_is_corrected():
    corrector = ScaleCorrector(threshold=0.05, late_threshold=0.08, early_s=12.0, rate_hz=10)
    corrector.restart(0.0)  # a map started at 0 s (then a window's hold-off, 4 s)
    assert corrector.early(12.0) and not corrector.early(12.1)
    # 6 % early: corrected.
    assert any(corrector.step(4.0 + 0.1 * k, 0.94, 0.1) != 1.0 for k in range(8))
    corrector.restart(0.0)
    # 6 % late: not; 10 % late: corrected.
    assert all(corrector.step(13.0 + 0.1 * k, 0.94, 0.1) == 1.0 for k in range(20))
    assert any(corrector.step(15.0 + 0.1 * k, 0.90, 0.1) != 1.0 for k in range(8))
    assert corrector.n_corrections == 2


def test_a_persistent_error_below_the_thresholds_is_corrected_and_scatter_about_one_is_not():
    """3.5 % short on every reading: neither threshold (5 %, 8 %) sees it, the persistent rule
    does once the readings span a window (120 frames at 30 Hz over a 4 s window), by half its
    log error; readings scattered 3 % about 1, or 2 % off, are never corrected."""

    def corrector():
        c = ScaleCorrector(rate_hz=30.0, persistent_threshold=0.03, window_s=4.0)
        c.restart(0.0)  # then a window's hold-off
        return c

    c = corrector()
    factors = [c.step(4.0 + k / 30.0, 0.965, 0.05) for k in range(200)]
    first = next(k for k, f in enumerate(factors) if f != 1.0)
    assert first == 119  # the 120th reading completes a window
    assert c.n_corrections == 1 and c.corrections[0].rule == "persistent"
    assert c.corrections[0].factor == pytest.approx(0.965**-0.5)
    rng = np.random.default_rng(0)
    for readings in (1.0 + 0.03 * rng.standard_normal(1200), np.full(1200, 0.98)):
        c = corrector()
        assert all(c.step(4.0 + k / 30.0, r, 0.05) == 1.0 for k, r in enumerate(readings))
    # Undefined readings (too little excitation) do not count.
    c = corrector()
    assert all(c.step(4.0 + k / 30.0, 0.965, 0.01) == 1.0 for k in range(600))


def test_a_map_3_5_percent_short_is_corrected_by_the_persistent_rule():
    """In the closed loop (EKF, estimator, corrector; the fit reads this loop's error about
    twice as large, 7 %): with the confirmation's threshold at 8 %, a map 3.5 % short from its
    start keeps its error growing with the distance without the persistent rule, and is made
    nearer metric with it (by half its log error, as the gain asks: this loop reads it doubled);
    a metric map is left alone either way."""
    times, without, corrector, _ = _closed_loop(lambda t: 0.965, duration_s=20.0, threshold=0.08)
    assert corrector.n_corrections == 0
    times, with_rule, corrector, cause = _closed_loop(
        lambda t: 0.965, duration_s=20.0, persistent=0.03, threshold=0.08
    )
    assert cause is None
    assert corrector.n_corrections >= 1
    assert all(c.rule == "persistent" for c in corrector.corrections)
    assert 1.015 < corrector.accumulated < 1 / 0.965 + 0.01
    late = times > 16.0
    assert with_rule[late].max() < 0.7 * without[late].max()
    _, errors, corrector, _ = _closed_loop(lambda t: 1.0, duration_s=20.0, persistent=0.03)
    assert corrector.n_corrections == 0 and errors.max() < 0.015


def test_a_takeoff_scale_is_corrected_in_full_through_the_ramp_and_then_waits_a_window():
    # gain 0.5 applies to the windowed fit's readings, not to the take-off's frozen-bias fit.
    corrector = ScaleCorrector(gain=0.5, ramp_s=0.5, holdoff_s=4.0, rate_hz=10)
    assert not corrector.takeoff(0.0, math.nan) and not corrector.takeoff(0.0, -1.0)
    assert corrector.takeoff(1.0, 0.97)
    assert not corrector.takeoff(1.0, 0.97)  # one at a time
    factors = [corrector.step(1.0 + 0.1 * k, 1.0, 0.1) for k in range(5)]
    assert math.prod(factors) == pytest.approx(1.0 / 0.97)
    (correction,) = corrector.corrections
    assert (correction.rule, correction.scale) == ("takeoff", 0.97)
    assert correction.factor == pytest.approx(1.0 / 0.97)
    # Then the window's wait, as after any correction.
    assert all(corrector.step(1.5 + 0.1 * k, 0.8, 0.1) == 1.0 for k in range(35))
    # The initialisation's error measured, readings need the late threshold (8 %): 6 % is
    # left alone though the map is 5 s old.
    assert not corrector.early(5.0)
    assert all(corrector.step(5.0 + 0.1 * k, 0.94, 0.1) == 1.0 for k in range(20))
    assert corrector.n_corrections == 1
