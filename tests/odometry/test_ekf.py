"""The error-state EKF on synthetic IMU data with known ground truth."""

import math

import numpy as np
import pytest

from hapticnav.common.rotation import (
    quat_from_rotvec,
    quat_multiply,
    quat_to_rotation,
    rotation_angle_rad,
)
from hapticnav.odometry.ekf import (
    ACCEPTED,
    GRAVITY_W,
    REJECTED_FUTURE,
    REJECTED_INPUT,
    EkfNoise,
    ErrorStateEkf,
    NominalState,
)

RATE = 500.0
NOISE = EkfNoise()


def make_ekf(p0=(0, 0, 1), v0=(0, 0, 0), q0=(1, 0, 0, 0), **kw):
    x0 = NominalState(
        np.array(p0, float), np.array(v0, float), np.array(q0, float), np.zeros(3), np.zeros(3)
    )
    sigma0 = np.r_[
        np.full(3, 0.01), np.full(3, 0.05), np.full(3, 0.01), np.full(3, 0.2), np.full(3, 0.02)
    ]
    return ErrorStateEkf(t0_s=0.0, x0=x0, sigma0=sigma0, noise=NOISE, **kw)


def imu_sample(R, a_W, w_B, b_a, b_g, rng):
    f = R.T @ (a_W - GRAVITY_W) + b_a
    w = np.asarray(w_B) + b_g
    if rng is not None:
        f = f + rng.normal(0, NOISE.accel_noise_density * math.sqrt(RATE), 3)
        w = w + rng.normal(0, NOISE.gyro_noise_density * math.sqrt(RATE), 3)
    return f, w


def test_static_vehicle_with_biased_imu_converges_and_estimates_the_bias():
    rng = np.random.default_rng(1)
    b_a = np.array([0.08, -0.05, 0.12])
    b_g = np.array([0.004, -0.003, 0.002])
    ekf = make_ekf()
    R = np.eye(3)
    sp, sth = 0.002, math.radians(0.2)
    for k in range(1, int(20 * RATE) + 1):
        t = k / RATE
        f, w = imu_sample(R, np.zeros(3), np.zeros(3), b_a, b_g, rng)
        ekf.predict(t, f, w)
        if k % 17 == 0:  # ~30 Hz poses
            q_m = quat_from_rotvec(rng.normal(0, sth, 3))
            p_m = np.array([0, 0, 1.0]) + rng.normal(0, sp, 3)
            assert ekf.correct_pose(t, p_m, q_m, sp, sth).status == ACCEPTED
    assert np.linalg.norm(ekf.x.b_g - b_g) < 3e-4
    assert abs(ekf.x.b_a[2] - b_a[2]) < 5e-3
    assert np.linalg.norm(ekf.x.b_a - b_a) < 0.02
    assert np.linalg.norm(ekf.x.p - [0, 0, 1]) < 3e-3
    assert np.linalg.norm(ekf.x.v) < 5e-3
    # The estimated bias lies within ~3 sigma of the filter's own covariance.
    sig = np.sqrt(np.diag(ekf.P))
    assert np.all(np.abs(ekf.x.b_g - b_g) < 4 * sig[12:15] + 1e-5)


def truth(t, a, w, v0, p0, q0):
    p = p0 + v0 * t + 0.5 * a * t * t
    v = v0 + a * t
    q = quat_multiply(q0, quat_from_rotvec(np.asarray(w) * t))
    return p, v, q


def test_constant_acceleration_motion_is_tracked_by_imu_only():
    a = np.array([0.5, -0.3, 0.2])
    w_B = np.array([0.05, -0.02, 0.3])
    p0, v0, q0 = np.array([0.0, 0.0, 1.0]), np.array([0.2, 0.1, 0.0]), np.array([1.0, 0, 0, 0])
    ekf = make_ekf(p0, v0, q0)
    for k in range(1, int(5 * RATE) + 1):
        t = k / RATE
        _, _, q = truth(t, a, w_B, v0, p0, q0)
        f, w = imu_sample(quat_to_rotation(q), a, w_B, 0, 0, None)
        ekf.predict(t, f, w)
    p, v, q = truth(5.0, a, w_B, v0, p0, q0)
    # Noise-free IMU: only the integration error is left (trapezoid at 500 Hz).
    assert np.linalg.norm(ekf.x.p - p) < 2e-3
    assert np.linalg.norm(ekf.x.v - v) < 1e-3
    assert rotation_angle_rad(ekf.x.R, quat_to_rotation(q)) < 1e-4


def test_constant_acceleration_with_noise_and_poses_stays_within_3_sigma():
    rng = np.random.default_rng(2)
    a = np.array([0.3, 0.2, -0.1])
    w_B = np.array([0.0, 0.0, 0.2])
    p0, v0, q0 = np.array([0.0, 0.0, 1.0]), np.zeros(3), np.array([1.0, 0, 0, 0])
    b_a, b_g = np.array([0.05, 0.02, -0.04]), np.array([0.001, 0.002, -0.001])
    ekf = make_ekf(p0, v0, q0)
    sp, sth = 0.005, math.radians(0.3)
    errors = []
    for k in range(1, int(10 * RATE) + 1):
        t = k / RATE
        p, v, q = truth(t, a, w_B, v0, p0, q0)
        f, w = imu_sample(quat_to_rotation(q), a, w_B, b_a, b_g, rng)
        ekf.predict(t, f, w)
        if k % 17 == 0:
            q_m = quat_multiply(q, quat_from_rotvec(rng.normal(0, sth, 3)))
            ekf.correct_pose(t, p + rng.normal(0, sp, 3), q_m, sp, sth)
        if k > RATE:
            errors.append(np.linalg.norm(ekf.x.p - p) / max(ekf.position_sigma_m(), 1e-9))
        P = ekf.P
        assert np.allclose(P, P.T, atol=1e-15)
    # Covariance stays positive definite, and the errors are consistent with it.
    assert np.linalg.eigvalsh(ekf.P).min() > 0
    errors = np.array(errors)
    assert np.percentile(errors, 99) < 4.0
    p, v, q = truth(10.0, a, w_B, v0, p0, q0)
    assert np.linalg.norm(ekf.x.p - p) < 0.01
    assert np.linalg.norm(ekf.x.v - v) < 0.02


@pytest.mark.parametrize("latency_steps", [40])
def test_latency_compensation_beats_its_absence(latency_steps):
    """Poses delayed by 80 ms during an accelerated, rotating flight: re-propagation wins."""
    rng = np.random.default_rng(3)

    def a_of(t):
        return np.array([0.8 * math.sin(1.5 * t), 0.6 * math.cos(1.1 * t), 0.3 * math.sin(t)])

    def v_of(t):
        return np.array(
            [
                0.8 / 1.5 * (1 - math.cos(1.5 * t)),
                0.6 / 1.1 * math.sin(1.1 * t),
                0.3 * (1 - math.cos(t)),
            ]
        )

    def p_of(t):
        return np.array(
            [
                0.8 / 1.5 * (t - math.sin(1.5 * t) / 1.5),
                0.6 / 1.1**2 * (1 - math.cos(1.1 * t)),
                1.0 + 0.3 * (t - math.sin(t)),
            ]
        )

    w_B = np.array([0.0, 0.0, 0.4])
    results = {}
    for compensate in (True, False):
        ekf = make_ekf(p_of(0), v_of(0), latency_compensation=compensate)
        pending = []
        errs = []
        sp, sth = 0.002, math.radians(0.2)
        for k in range(1, int(8 * RATE) + 1):
            t = k / RATE
            q = quat_from_rotvec(w_B * t)
            f, w = imu_sample(quat_to_rotation(q), a_of(t), w_B, 0, 0, rng)
            ekf.predict(t, f, w)
            if k % 17 == 0:
                pending.append((k + latency_steps, t, p_of(t) + rng.normal(0, sp, 3), q))
            while pending and pending[0][0] == k:
                _, t_c, p_m, q_m = pending.pop(0)
                ekf.correct_pose(t_c, p_m, q_m, sp, sth)
            if t > 2.0:
                errs.append(np.linalg.norm(ekf.x.p - p_of(t)))
        results[compensate] = float(np.sqrt(np.mean(np.square(errs))))
    assert results[True] < 0.5 * results[False], results
    assert results[True] < 0.005


def test_bad_imu_and_pose_input_is_refused_and_never_propagated():
    ekf = make_ekf()
    f0 = -GRAVITY_W
    for k in range(1, 51):
        ekf.predict(k / RATE, f0, np.zeros(3))
    x_before = ekf.x.copy()
    assert ekf.predict(51 / RATE, [np.nan, 0, 9.81], [0, 0, 0]) is False
    assert ekf.predict(52 / RATE, [0, 0, 9.81], [np.inf, 0, 0]) is False
    assert ekf.n_bad_imu == 2
    assert np.all(np.isfinite(ekf.P)) and np.all(np.isfinite(ekf.x.p))
    # The held last good sample kept the vehicle where it was.
    assert np.linalg.norm(ekf.x.p - x_before.p) < 1e-6
    t = ekf.t
    for bad in (
        ([np.nan, 0, 1], [1, 0, 0, 0], 0.01, 0.01),
        ([0, 0, 1], [2.0, 0, 0, 0], 0.01, 0.01),  # not a unit quaternion
        ([0, 0, 1], [1, 0, 0, np.nan], 0.01, 0.01),
        ([0, 0, 1], [1, 0, 0, 0], -0.01, 0.01),
        ([0, 0, 1], [1, 0, 0, 0], 0.01, 0.0),
    ):
        assert ekf.correct_pose(t, *bad).status == REJECTED_INPUT
    assert ekf.correct_pose(t + 1.0, [0, 0, 1], [1, 0, 0, 0], 0.01, 0.01).status == REJECTED_FUTURE
    assert ekf.n_accepted == 0 and ekf.n_rejected == 6
    assert np.linalg.norm(ekf.x.p - x_before.p) < 1e-6
    with pytest.raises(ValueError, match="unit quaternion"):
        make_ekf(q0=(1, 1, 0, 0))


def test_position_sigma_is_the_largest_eigenvalue_of_the_position_block():
    """The closed-form eigenvalue behind ``position_sigma_m`` against numpy's eigvalsh, over
    random covariances of 10 decades of scale and diagonal (decoupled) ones."""
    from hapticnav.odometry.ekf import _largest_eigenvalue_sym3

    rng = np.random.default_rng(7)
    for i in range(2000):
        M = rng.normal(size=(3, 3)) * 10 ** rng.uniform(-8, 2)
        A = M @ M.T if i % 4 else np.diag(np.abs(rng.normal(size=3)))
        expected = np.linalg.eigvalsh(A).max()
        assert _largest_eigenvalue_sym3(A.tolist()) == pytest.approx(expected, rel=1e-12)


def _bias_step_steps(seconds: float, **ekf_kwargs):
    """A hovering vehicle whose IMU gets a bias step (0.5 m/s^2 on x, 0.02 rad/s on z, the
    fault matrix's) over [4, 5) s, with 100 Hz poses of the truth: yields, at each IMU step,
    ``(t, the filter, the pose update of this step or None)``."""
    rng = np.random.default_rng(3)
    ekf = make_ekf(**ekf_kwargs)
    b_a, b_g = np.array([0.5, 0.0, 0.0]), np.array([0.0, 0.0, 0.02])
    for k in range(1, int(seconds * RATE) + 1):
        t = k / RATE
        on = 4.0 <= t < 5.0
        f, w = imu_sample(np.eye(3), np.zeros(3), np.zeros(3), b_a * on, b_g * on, rng)
        ekf.predict(t, f, w)
        update = None
        if k % 5 == 0:
            q_m = quat_from_rotvec(rng.normal(0, BIAS_STEP_SIGMA_TH, 3))
            p_m = np.array([0.0, 0.0, 1.0]) + rng.normal(0, BIAS_STEP_SIGMA_P, 3)
            update = ekf.correct_pose(t, p_m, q_m, BIAS_STEP_SIGMA_P, BIAS_STEP_SIGMA_TH)
        yield t, ekf, update


#: The pose noise of :func:`_bias_step_steps`'s tracker: position m, attitude rad.
BIAS_STEP_SIGMA_P, BIAS_STEP_SIGMA_TH = 0.001, math.radians(0.1)


def _errors(ekf) -> tuple[float, float]:
    """The filter's position (m) and attitude (rad) error against the hover at [0, 0, 1]."""
    return (
        float(np.linalg.norm(ekf.x.p - [0.0, 0.0, 1.0])),
        rotation_angle_rad(quat_to_rotation(ekf.x.q), np.eye(3)),
    )


def _bias_step_run(**ekf_kwargs):
    """:func:`_bias_step_steps` over 8 s: (times, position errors m, attitude errors rad, the
    filter, the pose updates)."""
    times, p_err, th_err, updates = [], [], [], []
    for t, ekf, update in _bias_step_steps(8.0, **ekf_kwargs):
        if update is not None:
            updates.append((t, update))
        times.append(t)
        p, th = _errors(ekf)
        p_err.append(p)
        th_err.append(th)
    return np.array(times), np.array(p_err), np.array(th_err), ekf, updates


def test_a_filter_that_rejects_its_poses_in_a_row_scales_its_covariance_and_reacquires():
    t, p_err, th_err, ekf, updates = _bias_step_run()
    # Before the step: consistent, nothing scaled.
    assert all(u.covariance_scale == 1.0 for tu, u in updates if tu < 4.0)
    assert p_err[t < 4.0].max() < 2e-3
    # The unmodelled step drifts the estimate until the gate has rejected 10 poses in a row;
    # the 11th is accepted with the covariance scaled by chi2 / 6 (a pose's expected chi2),
    # and the estimate is back within a few mm while the bias is still on (it learns it).
    scaled = [(tu, u) for tu, u in updates if u.covariance_scale > 1.0]
    assert scaled and ekf.n_inflations == len(scaled)
    assert all(u.accepted and u.covariance_scale == pytest.approx(u.chi2 / 6.0) for _, u in scaled)
    first = scaled[0][0]
    assert 4.0 < first < 5.0
    after = (t > first + 0.05) & (t < 5.0)
    assert p_err[after].max() < 0.006
    assert ekf.n_rejected <= 15 and ekf.n_inflations == 1
    # Over the step and the 3 s after it: at most 3 cm and 0.6 degrees off (the drift before
    # the gate trips); from 1 s after the step ends, within 1 cm and 0.3 degrees.
    assert p_err[t >= 4.0].max() < 0.03
    assert math.degrees(th_err[t >= 4.0].max()) < 0.6
    late = (t > 6.0) & (t < 8.0)
    assert p_err[late].max() < 0.01 and math.degrees(th_err[late].max()) < 0.3


def test_without_the_scaling_the_filter_stays_off_while_it_rejects_good_poses():
    """What the scaling mends: the same run with the forced update applied to the filter's own
    (overconfident) covariance, here by never forcing it, rejects every pose for seconds."""
    t, p_err, _, ekf, _ = _bias_step_run(max_consecutive_rejections=10**9)
    assert ekf.n_inflations == 0
    assert ekf.n_rejected > 200  # of the 400 poses of the step and the 3 s after it
    assert p_err[(t > 5.0) & (t < 6.0)].max() > 0.03


def test_a_burst_of_offset_poses_is_followed_then_left_within_a_tenth_of_a_second():
    """A pose source that jumps 5 cm for 0.5 s and back (a marker swap, a VO jump): after 10
    rejections the filter takes the offset poses (the gate cannot tell a lasting offset from a
    drift of its own), and when the poses return it is back within 0.1 s the same way. Without
    the scaling it followed the offset as well, but then stayed ~7 cm off for 0.5 s more."""
    rng = np.random.default_rng(3)
    ekf = make_ekf()
    sp, sth = 0.001, math.radians(0.1)
    times, p_err = [], []
    for k in range(1, int(6 * RATE) + 1):
        t = k / RATE
        f, w = imu_sample(np.eye(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), rng)
        ekf.predict(t, f, w)
        if k % 5 == 0:
            offset = np.array([0.05, 0.0, 0.0]) if 3.0 <= t < 3.5 else np.zeros(3)
            p_m = np.array([0.0, 0.0, 1.0]) + offset + rng.normal(0, sp, 3)
            ekf.correct_pose(t, p_m, quat_from_rotvec(rng.normal(0, sth, 3)), sp, sth)
        times.append(t)
        p_err.append(np.linalg.norm(ekf.x.p - [0.0, 0.0, 1.0]))
    t, p_err = np.array(times), np.array(p_err)
    assert ekf.n_inflations == 2 and ekf.n_rejected <= 25
    assert np.abs(p_err[(t > 3.15) & (t < 3.5)] - 0.05).max() < 0.01  # on the offset poses
    assert p_err[(t > 3.65) & (t < 6.0)].max() < 0.01  # back on the true ones


def test_pose_sigma_is_the_covariance_s_while_consistent_and_follows_an_unmodelled_fault():
    """``pose_sigma``: the covariance's standard deviations while the innovations agree with
    it; under the fault matrix's IMU bias step, which the covariance does not model (it claims
    0.3 mm and 0.01 degrees while the estimate is centimetres and tenths of a degree off), it
    grows with the actual error, from the innovations."""
    from hapticnav.odometry.ekf import _largest_eigenvalue_sym3

    sp, sth = BIAS_STEP_SIGMA_P, BIAS_STEP_SIGMA_TH
    rows = []
    for t, ekf, _ in _bias_step_steps(7.0):
        P = ekf.P.tolist()
        covariance = [
            math.sqrt(_largest_eigenvalue_sym3([row[a : a + 3] for row in P[a : a + 3]]))
            for a in (0, 6)
        ]
        rows.append((t, *covariance, *ekf.pose_sigma(), *_errors(ekf)))
    t, cov_p, cov_th, sigma_p, sigma_th, err_p, err_th = np.array(rows).T
    before = (t > 1.0) & (t < 4.0)
    # Before the step: the covariance's, but at the rare chance excess of the innovations
    # (at most about the poses' own noise).
    assert np.mean(sigma_p[before] == cov_p[before]) > 0.95
    assert np.mean(sigma_th[before] == cov_th[before]) > 0.95
    assert sigma_p[before].max() < sp and sigma_th[before].max() < 1.5 * sth
    # The fault and 1.5 s after it (the filter learns the step, then unlearns it): the
    # covariance is an order of magnitude under the error, the pose sigma about the error.
    fault = (t > 4.2) & (t < 6.5)
    assert np.median(cov_p[fault] / err_p[fault]) < 0.15
    assert np.median(cov_th[fault] / err_th[fault]) < 0.15
    assert 0.6 < np.median(sigma_p[fault] / err_p[fault]) < 2.0
    assert 0.5 < np.median(sigma_th[fault] / err_th[fault]) < 2.0


def _hover_on_correlated_attitude_poses(attitude_floor_rad: float, seconds: float = 40.0):
    """A hover fused with 30 Hz poses whose attitude error is one slowly drifting map's (a
    first-order Gauss-Markov process per axis, 0.3 deg, correlation time 2 s), reported with
    ``attitude_floor_rad``: the filter's attitude error and its std (the covariance's largest
    attitude axis) at each pose after the first 10 s."""
    rng = np.random.default_rng(7)
    b_g = np.array([0.0015, -0.001, 0.0017])  # ~0.1 deg/s, learnt from the poses
    ekf = make_ekf()
    error_std, tau, dt_pose = math.radians(0.3), 2.0, 17 / RATE
    decay = math.exp(-dt_pose / tau)
    drift = rng.normal(0, error_std, 3)
    errors, stds = [], []
    for k in range(1, int(seconds * RATE) + 1):
        t = k / RATE
        f, w = imu_sample(np.eye(3), np.zeros(3), np.zeros(3), np.zeros(3), b_g, rng)
        ekf.predict(t, f, w)
        if k % 17:
            continue
        drift = decay * drift + rng.normal(0, error_std * math.sqrt(1 - decay**2), 3)
        p_m = np.array([0, 0, 1.0]) + rng.normal(0, 0.002, 3)
        ekf.correct_pose(t, p_m, quat_from_rotvec(drift), 0.01, attitude_floor_rad)
        if t > 10.0:
            errors.append(rotation_angle_rad(quat_to_rotation(ekf.x.q), np.eye(3)))
            stds.append(math.sqrt(np.linalg.eigvalsh(ekf.P[6:9, 6:9])[-1]))
    return np.array(errors), np.array(stds)


def test_a_floor_above_a_correlated_attitude_error_keeps_the_filter_s_std_about_it():
    """The attitude errors of successive VO poses are one map's, correlated over seconds; the
    EKF takes them as independent. Reported with a floor of that error times about
    sqrt(2 x rate x correlation time) (3 deg here), the filter's attitude std holds its error;
    with a floor about the per-pose error (the VO's default, 0.5 deg) the std is a few
    hundredths of a degree while the error follows the map's drift."""
    from hapticnav.odometry.params import VisualOdometryParams

    default = math.radians(VisualOdometryParams().attitude_sigma_deg)
    errors, stds = _hover_on_correlated_attitude_poses(math.radians(3.0))
    tight_errors, tight_stds = _hover_on_correlated_attitude_poses(default)
    # Within 3 std's of the filter (three axes: the angle's 3-sigma is about 3.4 sigma).
    assert np.mean(errors < 3.4 * stds) > 0.95
    assert np.mean(tight_errors < 3.4 * tight_stds) < 0.5
    assert np.median(tight_stds) < math.radians(0.06)
    # The error is of the same size either way: the floor is about the std's honesty.
    assert np.sqrt(np.mean(errors**2)) < 1.5 * np.sqrt(np.mean(tight_errors**2))
