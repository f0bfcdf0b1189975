import numpy as np
import pytest

from hapticnav.common.errors import ConfigError
from hapticnav.teleop.forcefield import ForceField, VisionForceParams, sigmoid

PARAMS = VisionForceParams(
    repulsive_gain_N=10.0,
    attractive_gain_N=2.0,
    threshold_distance_m=1.0,
    repulsive_shape=[2.0, 5.0, 3.0],
    safety_distance_m=0.5,
    attraction_split_distance_m=1.5,
    near_attractive_shape=[1.0, -10.0, -8.0],
    far_attractive_shape=[3.0, 2.0, 4.0],
)


def test_sigmoid_values():
    # k / (1 + a1 exp(a2 d - a3)) at d = 0.6: exp(3 - 3) = 1 -> 10 / 3.
    assert sigmoid(0.6, 10.0, (2.0, 5.0, 3.0)) == pytest.approx(10.0 / 3.0, rel=1e-14)
    assert 0.0 <= sigmoid(1e6, 1.0, (1.0, 5.0, 0.0)) < 1e-300  # no overflow


def test_single_obstacle_and_mean_over_n():
    ff = ForceField(PARAMS)
    F, F_rep, F_att, n = ff([0.6, 0, 0], [[0, 0, 0]])
    assert n == 1
    np.testing.assert_allclose(F_rep, [10.0 / 3.0, 0, 0], rtol=1e-14)
    np.testing.assert_array_equal(F, F_rep)
    # Two cubes: one at 0.6 m along +x, one at 0.8 m along +y; a third beyond d_t.
    cubes = np.array([[0, 0, 0], [0.6, -0.8, 0], [0.6, 3.0, 0]])
    F_rep, n = ff.repulsive([0.6, 0, 0], cubes)
    f1 = 10.0 / (1 + 2 * np.exp(5 * 0.6 - 3))
    f2 = 10.0 / (1 + 2 * np.exp(5 * 0.8 - 3))
    assert n == 2
    np.testing.assert_allclose(F_rep, [f1 / 2, f2 / 2, 0], rtol=1e-14)
    # No obstacle within d_t: zero, n = 0.
    F_rep, n = ff.repulsive([5.0, 0, 0], cubes)
    assert n == 0 and np.all(F_rep == 0.0)


def test_attraction_branches():
    ff = ForceField(PARAMS)
    target = np.array([1.0, 2.0, 0.0])
    # Inside the safety distance: nothing.
    assert np.all(ff.attractive(target + [0.3, 0, 0], target) == 0.0)
    # Near branch at 1.0 m along +x: -k_a r_hat / (1 + exp(-10 + 8)), towards the target.
    f = ff.attractive(target + [1.0, 0, 0], target)
    np.testing.assert_allclose(f, [-2.0 / (1 + np.exp(-2.0)), 0, 0], rtol=1e-14)
    # Far branch at 2 m along -y: -k_a r_hat / (1 + 3 exp(4 - 4)) = +y * 0.5.
    f = ff.attractive(target + [0, -2.0, 0], target)
    np.testing.assert_allclose(f, [0, 0.5, 0], rtol=1e-14)
    assert np.all(ff.attractive([0, 0, 0], None) == 0.0)


def test_vectorised_matches_loop():
    ff = ForceField(VisionForceParams())
    rng = np.random.default_rng(0)
    cubes = rng.uniform(-2, 2, (5000, 3))
    p = np.array([0.1, -0.2, 0.3])
    F_rep, n = ff.repulsive(p, cubes)
    total, count = np.zeros(3), 0
    for c in cubes:
        r = p - c
        d = np.linalg.norm(r)
        if d < ff.d_t:
            count += 1
            total += ff.k_r / (1 + ff.a[0] * np.exp(ff.a[1] * d - ff.a[2])) * r / d
    assert n == count
    np.testing.assert_allclose(F_rep, total / count, rtol=1e-12)


def test_wall_mean_does_not_grow_with_extent():
    ff = ForceField(VisionForceParams())
    g = np.arange(-1.5, 1.5, 0.1) + 0.05
    small = np.array([[0.05, y, z] for y in g for z in g])
    g = np.arange(-4.0, 4.0, 0.1) + 0.05
    large = np.array([[0.05, y, z] for y in g for z in g])
    p = [0.55, 0.0, 0.0]
    np.testing.assert_allclose(ff.repulsive(p, small)[0], ff.repulsive(p, large)[0], atol=1e-12)


def test_validation():
    with pytest.raises(ConfigError, match=r"vision_force\.attraction_split_distance_m"):
        VisionForceParams(attraction_split_distance_m=0.4).validate("vision_force")
    with pytest.raises(ConfigError, match=r"vision_force\.repulsive_shape\[0\]"):
        VisionForceParams(repulsive_shape=[0.0, 1.0, 1.0]).validate("vision_force")
