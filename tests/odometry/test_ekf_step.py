"""The EKF's prediction step against its textbook form (numpy on whole vectors and matrices).

:meth:`ErrorStateEkf._propagate` does its elementwise maths on Python floats and keeps numpy's
matrix products on the same operands; this checks it against the plain formulation of the
module docstring on random states, samples and steps, to the bit; and the covariance the
filter computes only when it is needed against that of a filter read after every call (a
per-sample propagation), to the bit.
"""

import math

import numpy as np
import pytest

from hapticnav.common.rotation import quat_from_rotvec, quat_multiply, quat_to_rotation
from hapticnav.odometry.ekf import EkfNoise, ErrorStateEkf, NominalState


def _reference_step(x: NominalState, P, f, w, dt, noise: EkfNoise, g):
    """a_W = R_mid (f - b_a) + g, p += v dt + a_W dt^2 / 2, v += a_W dt, q = q Exp(w_c dt),
    P = F P F^T + Q dt (symmetrised)."""
    f_c, w_c = f - x.b_a, w - x.b_g
    R = quat_to_rotation(x.q)
    R_mid = quat_to_rotation(quat_multiply(x.q, quat_from_rotvec(0.5 * dt * w_c)))
    a_W = R_mid @ f_c + g
    q = quat_multiply(x.q, quat_from_rotvec(dt * w_c))
    q = q / math.sqrt(float(q @ q))
    xn = NominalState(x.p + x.v * dt + 0.5 * a_W * dt * dt, x.v + a_W * dt, q, x.b_a, x.b_g)
    fx, fy, fz = -f_c * dt
    F = np.eye(15)
    F[0:3, 3:6] = dt * np.eye(3)
    F[3:6, 6:9] = R @ np.array([[0.0, -fz, fy], [fz, 0.0, -fx], [-fy, fx, 0.0]])
    F[3:6, 9:12] = R * -dt
    F[6:9, 6:9] = quat_to_rotation(quat_from_rotvec(dt * w_c)).T
    F[6:9, 12:15] = -dt * np.eye(3)
    q_rate = np.repeat(
        [
            0.0,
            noise.accel_noise_density**2,
            noise.gyro_noise_density**2,
            noise.accel_bias_random_walk**2,
            noise.gyro_bias_random_walk**2,
        ],
        3,
    )
    Pn = F @ P @ F.T
    Pn.flat[::16] += q_rate * dt
    return xn, 0.5 * (Pn + Pn.T)


def _random_state(rng) -> tuple[NominalState, np.ndarray]:
    q = rng.standard_normal(4)
    x = NominalState(
        rng.standard_normal(3),
        rng.standard_normal(3),
        q / np.linalg.norm(q),
        0.05 * rng.standard_normal(3),
        0.01 * rng.standard_normal(3),
    )
    A = rng.standard_normal((15, 15)) * 0.1
    return x, A @ A.T + 1e-6 * np.eye(15)


@pytest.mark.parametrize("seed", range(3))
def test_prediction_step_matches_the_textbook_form(seed):
    rng = np.random.default_rng(seed)
    x0, P0 = _random_state(rng)
    ekf = ErrorStateEkf(t0_s=0.0, x0=x0, sigma0=np.ones(15))
    for _ in range(200):
        x, P = _random_state(rng)
        f = rng.standard_normal(3) * 3.0 + [0.0, 0.0, 9.81]
        w = rng.standard_normal(3)
        dt = float(rng.uniform(1e-4, 0.02))
        got_x, got_P = ekf._propagate(x, P, f, w, dt)
        want_x, want_P = _reference_step(x, P, f, w, dt, ekf.noise, ekf.g)
        for name in ("p", "v", "q", "b_a", "b_g"):
            np.testing.assert_array_equal(getattr(got_x, name), getattr(want_x, name), name)
        np.testing.assert_array_equal(got_P, want_P)
        # Samples given as sequences of floats step the same way.
        list_x, list_P = ekf._propagate(x, P, f.tolist(), tuple(w.tolist()), dt)
        np.testing.assert_array_equal(list_x.p, got_x.p)
        np.testing.assert_array_equal(list_P, got_P)


def test_prediction_leaves_the_given_state_and_buffered_steps_unchanged():
    """The filter shares a nominal state between its estimate and its buffer (no copies): the
    step must build new arrays, never change the old ones."""
    rng = np.random.default_rng(7)
    x0, _ = _random_state(rng)
    ekf = ErrorStateEkf(t0_s=0.0, x0=x0, sigma0=np.full(15, 0.1))
    ekf.predict(0.002, [0.0, 0.0, 9.81], [0.0, 0.0, 0.1])
    first = ekf._buffer[-1]
    kept = first.x.copy(), first.P.copy()
    f = np.array([0.1, 0.0, 9.81])
    for k in range(2, 20):
        ekf.predict(0.002 * k, f, [0.01, 0.02, 0.1])
        f[0] += 1.0  # the caller's array changes after each call: the filter kept its own
    for name in ("p", "v", "q", "b_a", "b_g"):
        np.testing.assert_array_equal(getattr(first.x, name), getattr(kept[0], name))
    np.testing.assert_array_equal(first.P, kept[1])
    np.testing.assert_array_equal(ekf._buffer[1].f, [0.1, 0.0, 9.81])


def _drive(ekf: ErrorStateEkf, rng, *, read_every_step: bool, history_s: float):
    """400 IMU steps at 500 Hz with delayed, noisy poses (some offset far enough to be gated
    out, and a run of them that is then accepted with the covariance scaled), a repeated
    sample time, and the covariance read after every call (``read_every_step``: what a filter
    propagating it at every sample holds) or only now and then. Returns what was read."""
    seen = []
    for k in range(1, 401):
        t = 0.002 * k
        f = np.array([0.3, -0.2, 9.81]) + 0.5 * rng.standard_normal(3)
        w = np.array([0.1, 0.05, -0.2]) + 0.2 * rng.standard_normal(3)
        ekf.predict(t, f, w)
        if k % 97 == 0:
            ekf.predict(t, f, w)  # a second sample at the same instant: a zero-length step
        if read_every_step:
            seen.append(ekf.P)
        if k % 5 == 3:
            t_c = t - 0.002 * int(rng.integers(0, int(history_s / 0.002) + 2))
            offset = 0.5 if 200 <= k < 280 else 0.0
            p_m = ekf.x.p + offset + 1e-3 * rng.standard_normal(3)
            ekf.correct_pose(t_c, p_m, ekf.x.q, 1e-3, 1e-3)
            if read_every_step:
                seen.append(ekf.P)
        if k % 50 == 0:
            seen.append((t, ekf.P, ekf.pose_sigma(), ekf.position_sigma_m()))
    return seen


@pytest.mark.parametrize("history_s", [0.02, 0.5])
def test_the_covariance_computed_when_read_is_the_per_sample_one_to_the_bit(history_s):
    """The prediction leaves the covariance's step until something needs it (a read, a pose
    at a buffered step, a step leaving the buffer); a filter read after every call computes
    it at every sample, as the textbook filter does. Both hold the same numbers to the bit, at
    every read and in every buffered step, whatever the latency and the gate did (with
    ``history_s`` 0.02 s the buffer drops steps whose covariance nobody read, and poses
    arrive too old)."""
    rng = np.random.default_rng(3)
    x0, _ = _random_state(rng)
    x0.b_a[:] = x0.b_g[:] = 0.0
    made = [
        ErrorStateEkf(t0_s=0.0, x0=x0, sigma0=np.full(15, 0.05), history_s=history_s)
        for _ in range(2)
    ]
    every = _drive(made[0], np.random.default_rng(4), read_every_step=True, history_s=history_s)
    lazy = _drive(made[1], np.random.default_rng(4), read_every_step=False, history_s=history_s)
    eager, lazy_filter = made
    # The poses were accepted, gated out, and accepted with the covariance scaled.
    assert lazy_filter.n_accepted >= 5 and lazy_filter.n_rejected >= 5
    assert lazy_filter.n_inflations >= 1
    checkpoints = [row for row in every if type(row) is tuple]
    assert len(checkpoints) == len(lazy) == 8
    for (t, P, pose_sigma, sigma_p), (t2, P2, pose_sigma2, sigma_p2) in zip(
        checkpoints, lazy, strict=True
    ):
        assert t == t2 and pose_sigma == pose_sigma2 and sigma_p == sigma_p2
        np.testing.assert_array_equal(P, P2)
    for name in ("p", "v", "q", "b_a", "b_g"):
        np.testing.assert_array_equal(getattr(eager.x, name), getattr(lazy_filter.x, name))
    assert len(eager._buffer) == len(lazy_filter._buffer)
    for i in range(len(lazy_filter._buffer)):
        np.testing.assert_array_equal(
            eager._covariance_at(i), lazy_filter._covariance_at(i), f"buffered step {i}"
        )
