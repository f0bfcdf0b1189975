import numpy as np
import pytest

from hapticnav.common.errors import ConfigError
from hapticnav.teleop.haptic import HapticDeviceModel, HapticDeviceParams, MasterLaw, MasterParams


def test_device_step_hand_computed():
    params = HapticDeviceParams(handle_mass_kg=0.2, damping_N_s_per_m=2.0, rate_hz=1000.0)
    model = HapticDeviceModel(params)
    p, v = np.array([0.01, 0, 0]), np.array([0.1, 0, 0])
    p1, v1 = np.zeros(3), np.zeros(3)
    model.step(p, v, np.array([1.0, 0, 0]), np.array([0.5, 0, 0]), True, p1, v1)
    h, m, b = 1e-3, 0.2, 2.0
    v_expected = ((m - h * b / 2) * 0.1 + h * 1.5) / (m + h * b / 2)
    np.testing.assert_allclose(v1, [v_expected, 0, 0], rtol=1e-14)
    np.testing.assert_allclose(p1, [0.01 + h * v_expected, 0, 0], rtol=1e-14)
    # Feedback not displayed: only f_h acts.
    model.step(p, v, np.array([1.0, 0, 0]), np.array([0.5, 0, 0]), False, p1, v1)
    assert v1[0] == pytest.approx(((m - h * b / 2) * 0.1 + h * 1.0) / (m + h * b / 2), rel=1e-14)


def test_device_force_limit_and_workspace_clamp():
    model = HapticDeviceModel(HapticDeviceParams())
    p1, v1 = np.zeros(3), np.zeros(3)
    model.step(np.zeros(3), np.zeros(3), np.zeros(3), np.array([30.0, 40.0, 0]), True, p1, v1)
    np.testing.assert_allclose(model.f_displayed, [7.2, 9.6, 0.0], rtol=1e-14)  # |f| = 12 N
    # At the wall, moving outward: clamped to R, outward velocity removed, tangential kept.
    p = np.array([0.08, 0, 0])
    v = np.array([0.5, 0.2, 0])
    model.step(p, v, np.zeros(3), np.zeros(3), True, p1, v1)
    assert np.linalg.norm(p1) == pytest.approx(0.08, rel=1e-14)
    assert float(v1 @ (p1 / 0.08)) == pytest.approx(0.0, abs=1e-15)
    assert v1[1] > 0.19


def test_device_energy_balance_exact_with_wall():
    model = HapticDeviceModel(HapticDeviceParams())
    rng = np.random.default_rng(0)
    p, v = np.zeros(3), np.zeros(3)
    p1, v1 = np.zeros(3), np.zeros(3)
    for _ in range(3000):
        f_h = rng.normal(0.0, 5.0, 3)
        f_f = rng.normal(0.0, 5.0, 3)
        ke0 = 0.5 * model.mass * v @ v
        p_op, p_fb, p_diss = model.step(p, v, f_h, f_f, True, p1, v1)
        ke1 = 0.5 * model.mass * v1 @ v1
        assert ke1 - ke0 == pytest.approx(model.h * (p_op + p_fb - p_diss), abs=1e-15)
        assert p_diss >= 0.0
        assert np.linalg.norm(p1) <= 0.08 * (1 + 1e-15)
        p, v = p1.copy(), v1.copy()


def test_master_law():
    law = MasterLaw(MasterParams(max_speed_m_per_s=1.0, max_position_m=0.08))
    assert law.alpha == pytest.approx(12.5)
    out = np.zeros(3)
    np.testing.assert_allclose(law.velocity_command([0.04, 0, -0.02], True, out), [0.5, 0, -0.25])
    assert np.all(law.velocity_command([0.04, 0, 0], False, out) == 0.0)
    # f_f = k_f (v_v / alpha - p_m): slave at half the commanded speed.
    f = law.feedback_force(np.array([0.04, 0, 0]), np.array([0.25, 0, 0]), out)
    np.testing.assert_allclose(f, [150.0 * (0.02 - 0.04), 0, 0], rtol=1e-14)
    f = law.feedback_force(np.array([0.08, 0.08, 0]), np.zeros(3), out)
    assert np.linalg.norm(f) == pytest.approx(12.0, rel=1e-14)


def test_master_metering():
    law = MasterLaw(MasterParams(rate_hz=1000.0, energy_budget_power_W=0.5))
    # Operator moves the handle against the feedback: -f . v = 3 N * 0.1 m/s = 0.3 W.
    assert law.metered_energy([-3.0, 0, 0], [0.1, 0, 0], False) == pytest.approx(0.3e-3)
    # Feedback pushing the handle along its motion: nothing metered.
    assert law.metered_energy([3.0, 0, 0], [0.1, 0, 0], False) == 0.0
    assert law.metered_energy([3.0, 0, 0], [0.1, 0, 0], True) == pytest.approx(0.5e-3)


def test_validation():
    with pytest.raises(ConfigError, match=r"haptic_device\.initial_position_m"):
        HapticDeviceParams(initial_position_m=[0.1, 0, 0]).validate("haptic_device")
    with pytest.raises(ConfigError, match=r"master\.max_position_m: got 0.0"):
        MasterParams(max_position_m=0.0).validate("master")
