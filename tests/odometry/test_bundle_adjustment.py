"""The windowed bundle adjustment (hapticnav/odometry/bundle_adjustment.py), on synthetic
scenes with known poses and points."""

import math

import numpy as np
import pytest

from hapticnav.common.rotation import rotation_exp
from hapticnav.odometry.bundle_adjustment import bundle_adjust, position_sigma_m

K = np.array([[526.9, 0.0, 376.0], [0.0, 526.9, 240.0], [0.0, 0.0, 1.0]])
# A camera looking along +x of W (z_C = x_W, x_C = -y_W, y_C = -z_W).
R_LOOK = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def scene(rng, n_kf=8, n_pts=400, noise_px=0.5):
    """Keyframes moving forward and sideways in front of points 3-6 m away, and their noisy
    observations: ``R (K,3,3), c (K,3), X (N,3), obs_kf, obs_pt, obs_uv``."""
    c = np.array([[0.15 * k, 0.05 * math.sin(k), 1.0 + 0.02 * k] for k in range(n_kf)])
    R = np.array([R_LOOK @ rotation_exp(rng.normal(0, 0.02, 3)) for _ in range(n_kf)])
    return (R, c, *_points_and_observations(rng, R, c, n_pts, noise_px))


def _points_and_observations(rng, R, c, n_pts, noise_px):
    """Points 3-6 m in front of the keyframes ``R, c`` and their noisy pixels in each that
    sees them: ``X (N,3), obs_kf, obs_pt, obs_uv``."""
    X = np.column_stack(
        [rng.uniform(3, 6, n_pts), rng.uniform(-2, 2, n_pts), rng.uniform(0, 2.5, n_pts)]
    )
    ok, op, ou = [], [], []
    for k in range(len(R)):
        p_C = (X - c[k]) @ R[k]
        uv = p_C[:, :2] / p_C[:, 2:] * K[0, 0] + K[:2, 2]
        vis = (p_C[:, 2] > 0.1) & np.all((uv > 0) & (uv < [752, 480]), axis=1)
        idx = np.nonzero(vis)[0]
        ok += [k] * len(idx)
        op += list(idx)
        ou += list(uv[idx] + rng.normal(0, noise_px, (len(idx), 2)))
    return X, np.array(ok), np.array(op), np.array(ou)


def perturbed(rng, R, c, X, fixed=2):
    Rp, cp = R.copy(), c.copy()
    for k in range(fixed, len(R)):
        Rp[k] = R[k] @ rotation_exp(rng.normal(0, 0.01, 3))
        cp[k] = c[k] + rng.normal(0, 0.03, 3)
    return Rp, cp, X + rng.normal(0, 0.05, X.shape)


def test_poses_and_points_converge_to_the_truth_within_the_reported_covariance():
    rng = np.random.default_rng(0)
    R, c, X, ok, op, ou = scene(rng)
    Rp, cp, Xp = perturbed(rng, R, c, X)
    free_kf = np.arange(len(R)) >= 2  # the first two hold the gauge (pose and scale)
    res = bundle_adjust(Rp, cp, Xp, ok, op, ou, free_kf, np.ones(len(X), bool), K, sigma_px=0.5)
    assert res.cost_final < 0.02 * res.cost_initial
    # The cost at the solution is the noise's: about two per observation (chi-square).
    assert res.cost_final < 1.2 * 2 * len(ok)
    np.testing.assert_array_equal(res.c_W[:2], c[:2])
    np.testing.assert_array_equal(res.R_WC[:2], R[:2])
    err = np.linalg.norm(res.c_W[2:] - c[2:], axis=1)
    sigma = np.array([position_sigma_m(C) for C in res.pose_covariance])
    assert np.all(err < 3.0 * sigma + 1e-4), (err, sigma)
    assert np.max(err) < 0.01
    assert np.median(np.linalg.norm(res.points_W - X, axis=1)) < 0.6 * np.median(
        np.linalg.norm(Xp - X, axis=1)
    )


def test_the_covariance_matches_the_scatter_over_noise_draws():
    """The free poses' covariance (the undamped reduced system) against the spread of the
    solutions over independent pixel noise: the last keyframe's position std within 30 %."""
    rng = np.random.default_rng(1)
    R, c, X, ok, op, _ = scene(rng, n_kf=5, n_pts=150)
    p_C = np.einsum("mji,mj->mi", R[ok], X[op] - c[ok])
    uv_true = p_C[:, :2] / p_C[:, 2:] * K[0, 0] + K[:2, 2]
    free_kf = np.arange(len(R)) >= 2
    ends, cov = [], None
    for _ in range(40):
        uv = uv_true + rng.normal(0, 1.0, uv_true.shape)
        res = bundle_adjust(R, c, X, ok, op, uv, free_kf, np.ones(len(X), bool), K, huber_px=50)
        ends.append(res.c_W[-1])
        cov = res.pose_covariance[-1]
    spread = np.std(np.array(ends), axis=0)
    predicted = np.sqrt(np.diag(cov)[3:])
    np.testing.assert_allclose(spread, predicted, rtol=0.3)


def test_only_free_keyframes_and_points_move():
    rng = np.random.default_rng(2)
    R, c, X, ok, op, ou = scene(rng)
    Rp, cp, Xp = perturbed(rng, R, c, X)
    free_kf = np.zeros(len(R), bool)
    free_kf[-3:] = True
    free_pt = np.zeros(len(X), bool)
    free_pt[: len(X) // 2] = True
    res = bundle_adjust(Rp, cp, Xp, ok, op, ou, free_kf, free_pt, K)
    np.testing.assert_array_equal(res.c_W[:-3], cp[:-3])
    np.testing.assert_array_equal(res.R_WC[:-3], Rp[:-3])
    np.testing.assert_array_equal(res.points_W[~free_pt], Xp[~free_pt])
    assert res.pose_covariance.shape == (3, 6, 6)
    assert np.any(res.c_W[-3:] != cp[-3:])


def test_the_huber_loss_keeps_a_wrong_match_from_pulling_the_poses():
    rng = np.random.default_rng(3)
    R, c, X, ok, op, ou = scene(rng)
    Rp, cp, Xp = perturbed(rng, R, c, X)
    bad = rng.choice(np.nonzero(ok == len(R) - 1)[0], 15, replace=False)
    ou = ou.copy()
    ou[bad] += 40.0
    free_kf = np.arange(len(R)) >= 2
    free_pt = np.ones(len(X), bool)
    robust = bundle_adjust(Rp, cp, Xp, ok, op, ou, free_kf, free_pt, K, huber_px=2.0)
    squared = bundle_adjust(Rp, cp, Xp, ok, op, ou, free_kf, free_pt, K, huber_px=1e6)
    e_robust = np.linalg.norm(robust.c_W[-1] - c[-1])
    e_squared = np.linalg.norm(squared.c_W[-1] - c[-1])
    assert e_robust < 0.5 * e_squared, (e_robust, e_squared)


def test_a_rotation_prior_holds_the_rotations_to_it_in_its_std():
    """The prior on the rotations (the gyro's attitude at each keyframe): a prior 0.3 deg
    off the truth with a std of 1e-4 rad holds the rotations there; with none they go back
    to the truth the pixels show."""
    from hapticnav.common.rotation import rotation_angle_rad

    rng = np.random.default_rng(4)
    R, c, X, ok, op, ou = scene(rng)
    Rp, cp, Xp = perturbed(rng, R, c, X)
    free_kf = np.arange(len(R)) >= 2
    free_pt = np.ones(len(X), bool)
    prior = np.array([Rk @ rotation_exp([0.0, 0.0, math.radians(0.3)]) for Rk in R])
    held = bundle_adjust(
        Rp,
        cp,
        Xp,
        ok,
        op,
        ou,
        free_kf,
        free_pt,
        K,
        R_WC_prior=prior,
        rotation_prior_sigma_rad=1e-4,
    )
    free = bundle_adjust(Rp, cp, Xp, ok, op, ou, free_kf, free_pt, K)
    to_prior = [math.degrees(rotation_angle_rad(held.R_WC[k], prior[k])) for k in range(2, 8)]
    to_truth = [math.degrees(rotation_angle_rad(free.R_WC[k], R[k])) for k in range(2, 8)]
    assert max(to_prior) < 0.02, to_prior
    assert max(to_truth) < 0.05, to_truth
    # The prior's cost is in the total: far from the pixels' optimum, it is larger.
    assert held.cost_final > free.cost_final


def test_bad_input_is_refused():
    rng = np.random.default_rng(5)
    R, c, X, ok, op, ou = scene(rng, n_kf=3, n_pts=50)
    free_kf = np.array([False, False, True])
    with pytest.raises(ValueError, match="one row per observation"):
        bundle_adjust(R, c, X, ok[:-1], op, ou, free_kf, np.ones(len(X), bool), K)
    with pytest.raises(ValueError, match="sigma_px"):
        bundle_adjust(R, c, X, ok, op, ou, free_kf, np.ones(len(X), bool), K, sigma_px=0)


# ------------------------------------------------------------------ inertial factors
#: The body origin in the camera frame of the inertial scenes, m.
BODY_ORIGIN_C = np.array([0.0, 0.05, -0.1])


def _body_motion(t):
    """An accelerating body path (position, velocity, W) at times ``t`` (N,): forward with a
    surge and a weave, so the IMU's accelerations change over the window."""
    w = 2.0
    p = np.column_stack(
        (0.4 * t + 0.15 * np.sin(w * t), 0.1 * np.sin(1.5 * t), 1.0 + 0.05 * np.sin(t))
    )
    v = np.column_stack((0.4 + 0.15 * w * np.cos(w * t), 0.15 * np.cos(1.5 * t), 0.05 * np.cos(t)))
    return p, v


def inertial_scene(rng, n_kf=12, dt=0.25, n_pts=300, noise_px=0.5, imu_noise=(2e-4, 1e-3)):
    """Keyframes on :func:`_body_motion` with their IMU chain (exact up to ``imu_noise``:
    stds of dp m and dv m/s, an accelerometer's white noise over ``dt``) and observations;
    ``(R, c, X, obs, chain_args, v_true)``."""
    t = dt * np.arange(n_kf)
    p, v = _body_motion(t)
    R = np.array([R_LOOK @ rotation_exp(rng.normal(0, 0.02, 3)) for _ in range(n_kf)])
    c = p - np.einsum("kij,j->ki", R, BODY_ORIGIN_C)
    X, ok, op, ou = _points_and_observations(rng, R, c, n_pts, noise_px)
    sp, sv = imu_noise
    dts = np.diff(t)
    chain = dict(
        nodes=np.arange(n_kf),
        dp_W=p[1:] - p[:-1] - v[:-1] * dts[:, None] + rng.normal(0, sp, (n_kf - 1, 3)),
        dv_W=v[1:] - v[:-1] + rng.normal(0, sv, (n_kf - 1, 3)),
        dt_s=dts,
        sigma_p_m=np.full(n_kf - 1, sp),
        sigma_v_m_per_s=np.full(n_kf - 1, sv),
        body_origin_C=BODY_ORIGIN_C,
        accel_offset_sigma=0.05,
    )
    return R, c, X, (ok, op, ou), chain, v


def test_the_inertial_chain_makes_a_map_of_the_wrong_scale_metric():
    """One keyframe fixed leaves the map's scale free to the images: a window started 10 %
    short stays so on its reprojections alone, and comes out metric (within 1 %) with the
    IMU's factors, its velocities within 2 cm/s of the truth."""
    from hapticnav.odometry.bundle_adjustment import InertialChain

    rng = np.random.default_rng(3)
    R, c, X, (ok, op, ou), chain, v_true = inertial_scene(rng)
    s = 0.9
    c_short, X_short = c[0] + s * (c - c[0]), c[0] + s * (X - c[0])
    free_kf = np.arange(len(R)) >= 1
    free_pt = np.ones(len(X), bool)
    args = (R, c_short, X_short, ok, op, ou, free_kf, free_pt, K)
    vision = bundle_adjust(*args, sigma_px=0.5, iterations=20)
    ic = InertialChain(v_W=s * v_true, **chain)
    both = bundle_adjust(*args, sigma_px=0.5, iterations=20, inertial=ic)

    def scale(c_W):
        return np.linalg.norm(c_W[-1] - c_W[0]) / np.linalg.norm(c[-1] - c[0])

    assert abs(scale(vision.c_W) - s) < 0.01
    assert abs(scale(both.c_W) - 1.0) < 0.01
    assert np.max(np.linalg.norm(both.c_W - c, axis=1)) < 0.01
    assert np.max(np.linalg.norm(both.v_W - v_true, axis=1)) < 0.02
    assert np.linalg.norm(both.accel_offset_W) < 0.05
    # The residuals are the noise's: chi-square about two per observation, six per interval.
    assert both.cost_final < 1.2 * (2 * len(ok) + 6 * (len(R) - 1) + 3)


def test_an_acceleration_offset_is_learnt_not_taken_for_scale():
    """The IMU's integration carries a constant error (a bias, a tilt: 0.03 m/s^2 here): the
    chain's shared offset (the acceleration the integration missed) takes it up and the map
    stays metric."""
    from hapticnav.odometry.bundle_adjustment import InertialChain

    rng = np.random.default_rng(4)
    R, c, X, (ok, op, ou), chain, v_true = inertial_scene(rng)
    a_err = np.array([0.03, -0.02, 0.0])
    dt = chain["dt_s"][:, None]
    chain["dp_W"] = chain["dp_W"] + 0.5 * a_err * dt**2
    chain["dv_W"] = chain["dv_W"] + a_err * dt
    free_kf = np.arange(len(R)) >= 1
    res = bundle_adjust(
        R,
        c,
        X,
        ok,
        op,
        ou,
        free_kf,
        np.ones(len(X), bool),
        K,
        sigma_px=0.5,
        iterations=20,
        inertial=InertialChain(v_W=v_true, **chain),
    )
    np.testing.assert_allclose(res.accel_offset_W, -a_err, atol=0.01)
    assert np.max(np.linalg.norm(res.c_W - c, axis=1)) < 0.01


def test_an_inertial_chain_of_bad_shape_is_refused():
    from hapticnav.odometry.bundle_adjustment import InertialChain

    rng = np.random.default_rng(5)
    *_, chain, v_true = inertial_scene(rng, n_kf=4)
    with pytest.raises(ValueError, match="v_W"):
        InertialChain(v_W=v_true[:2], **chain)
    chain["dt_s"] = -chain["dt_s"]
    with pytest.raises(ValueError, match="> 0"):
        InertialChain(v_W=v_true, **chain)
