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
    X = np.column_stack(
        [rng.uniform(3, 6, n_pts), rng.uniform(-2, 2, n_pts), rng.uniform(0, 2.5, n_pts)]
    )
    ok, op, ou = [], [], []
    for k in range(n_kf):
        p_C = (X - c[k]) @ R[k]
        uv = p_C[:, :2] / p_C[:, 2:] * K[0, 0] + K[:2, 2]
        vis = (p_C[:, 2] > 0.1) & np.all((uv > 0) & (uv < [752, 480]), axis=1)
        idx = np.nonzero(vis)[0]
        ok += [k] * len(idx)
        op += list(idx)
        ou += list(uv[idx] + rng.normal(0, noise_px, (len(idx), 2)))
    return R, c, X, np.array(ok), np.array(op), np.array(ou)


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
