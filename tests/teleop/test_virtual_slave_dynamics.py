import numpy as np
import pytest

from hapticnav.common.errors import ConfigError
from hapticnav.teleop.virtual_slave import VirtualSlaveDynamics, VirtualSlaveParams


def test_single_step_hand_computed():
    dyn = VirtualSlaveDynamics(VirtualSlaveParams(mass_kg=0.75, damping_N_s_per_m=3.0))
    v_star, F_c, F_V = np.array([1.0, 0, 0]), np.array([0, 0.5, 0]), np.array([0, 0, -0.2])
    forces = dyn.scaled_forces(v_star, F_c, F_V, np.array([1.0, 0.5, 1.0]))
    x1, v1 = np.zeros(3), np.zeros(3)
    v0 = np.array([0.2, 0, 0])
    D = dyn.step(np.zeros(3), v0, forces, x1, v1)
    h, m, b = 1e-3, 0.75, 3.0
    F_a = np.array([3.0, 0.25, -0.2])
    v_expected = ((m - h * b / 2) * v0 + h * F_a) / (m + h * b / 2)
    np.testing.assert_allclose(v1, v_expected, rtol=1e-13)
    np.testing.assert_allclose(x1, h * v_expected, rtol=1e-13)
    v_mid = 0.5 * (v0 + v_expected)
    assert D == pytest.approx(b * v_mid @ v_mid, rel=1e-13)
    np.testing.assert_allclose(dyn.powers, forces @ v_mid, rtol=1e-13)


def test_energy_balance_exact_and_convergence_to_v_star():
    dyn = VirtualSlaveDynamics(VirtualSlaveParams())
    rng = np.random.default_rng(1)
    x, v = np.zeros(3), np.zeros(3)
    x1, v1 = np.zeros(3), np.zeros(3)
    for _ in range(2000):
        forces = dyn.scaled_forces(rng.normal(0, 1, 3), rng.normal(0, 2, 3), rng.normal(0, 2, 3),
                                   rng.uniform(0, 1, 3))  # fmt: skip
        D = dyn.step(x, v, forces, x1, v1)
        dke = dyn.kinetic_energy(v1) - dyn.kinetic_energy(v)
        assert dke == pytest.approx(dyn.h * (dyn.powers.sum() - D), abs=1e-15)
        x, v = x1.copy(), v1.copy()
    # Only the master: v_v -> v* with time constant m_v / b_v = 0.25 s.
    v = np.zeros(3)
    v_star = np.array([0.5, -0.3, 0.1])
    for _ in range(3000):  # 3 s = 12 time constants
        dyn.step(x, v, dyn.scaled_forces(v_star, np.zeros(3), np.zeros(3), np.ones(3)), x1, v1)
        x, v = x1.copy(), v1.copy()
    np.testing.assert_allclose(v, v_star, rtol=1e-5)


def test_validation():
    with pytest.raises(ConfigError, match=r"virtual_slave\.mass_kg: got 0"):
        VirtualSlaveParams(mass_kg=0).validate("virtual_slave")
