"""The EKF's prediction step against its textbook form (numpy on whole vectors and matrices).

:meth:`ErrorStateEkf._propagate` does its elementwise maths on Python floats and keeps numpy's
matrix products on the same operands; this checks it against the plain formulation of the
module docstring on random states, samples and steps, to the bit.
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
