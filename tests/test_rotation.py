"""The quaternion helpers do their scalar maths on Python floats: the same numbers, to the
bit, as the same formulas on numpy's float64 scalars (what they compute for any other input)."""

import math

import numpy as np

from hapticnav.common.rotation import (
    quat_from_rotvec,
    quat_multiply,
    quat_to_rotation,
    quat_to_rotvec,
    rotation_to_quat,
    skew,
)


def _scalars(v) -> list:
    """A float64 array as a list of numpy float64 scalars (the helpers' numpy-scalar path)."""
    return [np.float64(x) for x in np.asarray(v, float)]


def _rotvec_on_numpy(q) -> np.ndarray:
    """The rotation vector of ``q`` computed on a float64 array."""
    q = np.asarray(q, dtype=float)
    if q[0] < 0.0:
        q = -q
    n = math.sqrt(q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if n < 1e-12:
        return 2.0 * q[1:4]
    return q[1:4] * (2.0 * math.atan2(n, q[0]) / n)


def _same(a, b) -> bool:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return a.shape == b.shape and np.array_equal(a.view(np.int64), b.view(np.int64))


def test_float_paths_match_numpy_scalars_to_the_bit():
    rng = np.random.default_rng(7)
    for k in range(3000):
        scale = 10.0 ** rng.uniform(-14, 1) if k % 3 else 1e-13  # below the small-angle cut
        phi = rng.standard_normal(3) * scale
        a, b = rng.standard_normal(4), rng.standard_normal(4)
        a[0] = -abs(a[0]) if k % 2 else abs(a[0])
        assert _same(quat_from_rotvec(phi), quat_from_rotvec(_scalars(phi)))
        assert _same(quat_multiply(a, b), quat_multiply(_scalars(a), _scalars(b)))
        assert _same(quat_to_rotation(a), quat_to_rotation(_scalars(a)))
        assert _same(skew(phi), skew(_scalars(phi)))
        assert _same(quat_to_rotvec(a), _rotvec_on_numpy(a))
        small = np.r_[-1.0, 1e-14 * rng.standard_normal(3)]
        assert _same(quat_to_rotvec(small), _rotvec_on_numpy(small))


def test_helpers_round_trip():
    """exp and log invert each other, and the product composes rotations."""
    rng = np.random.default_rng(8)
    for _ in range(200):
        phi = rng.uniform(-1.0, 1.0, 3)
        psi = rng.uniform(-1.0, 1.0, 3)
        np.testing.assert_allclose(quat_to_rotvec(quat_from_rotvec(phi)), phi, atol=1e-12)
        product = quat_to_rotation(quat_multiply(quat_from_rotvec(phi), quat_from_rotvec(psi)))
        np.testing.assert_allclose(
            product,
            quat_to_rotation(quat_from_rotvec(phi)) @ quat_to_rotation(quat_from_rotvec(psi)),
            atol=1e-12,
        )
        q = rotation_to_quat(product)
        np.testing.assert_allclose(quat_to_rotation(q), product, atol=1e-12)
        assert np.allclose(skew(phi) @ psi, np.cross(phi, psi), atol=1e-15)
