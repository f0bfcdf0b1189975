import numpy as np
import pytest

from hapticnav.common.errors import ConfigError
from hapticnav.teleop.tank import EnergyTank, PassivityParams
from hapticnav.teleop.virtual_slave import VirtualSlaveDynamics, VirtualSlaveParams


def _simulate(tank_params, n_steps, seed, force_scale=5.0, packets=0.0, D_c=0.0):
    """Slave + tank under random, strongly active port forces. Returns per-step records."""
    slave = VirtualSlaveDynamics(VirtualSlaveParams())
    tank = EnergyTank(tank_params, VirtualSlaveDynamics(VirtualSlaveParams()))
    rng = np.random.default_rng(seed)
    x, v, x1, v1 = np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3)
    T = tank_params.initial_energy_J
    rec = {k: [] for k in ("T", "ke", "net", "received", "dc", "s")}
    rec["T"].append(T)
    rec["ke"].append(0.0)
    for _ in range(n_steps):
        # Forces that follow the velocity (active, like negative damping) plus noise.
        v_star = 2.0 * v + rng.normal(0, 0.5, 3)
        F_c = 4.0 * v + rng.normal(0, force_scale, 3)
        F_V = rng.normal(0, force_scale, 3)
        E_r = packets * rng.uniform() * tank.h
        s = tank.decide(T, v, v_star, F_c, F_V, D_c, E_r).copy()
        T_raw, D, injected = tank.evaluate(T, v, v_star, F_c, F_V, s, D_c, E_r)
        T_next, spilled = tank.account(T_raw)
        # The slave integrates the same scaled forces.
        slave.step(x, v, slave.scaled_forces(v_star, F_c, F_V, s), x1, v1)
        np.testing.assert_array_equal(slave.powers, tank.dynamics.powers)
        rec["net"].append(D + D_c + E_r / tank.h - injected - spilled / tank.h)
        rec["received"].append(E_r)
        rec["dc"].append(D_c * tank.h)
        rec["s"].append(s)
        T = T_next
        x, v = x1.copy(), v1.copy()
        rec["T"].append(T)
        rec["ke"].append(slave.kinetic_energy(v))
    return {k: np.array(val) for k, val in rec.items()}, tank


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_floor_ledger_and_passivity(seed):
    params = PassivityParams(initial_energy_J=0.5, min_energy_J=0.01, max_energy_J=1.0)
    r, tank = _simulate(params, 4000, seed, packets=0.3, D_c=0.05)
    assert tank.scale_events > 100  # the floor was active
    assert r["T"].min() >= params.min_energy_J  # exactly, not approximately
    h = tank.h
    np.testing.assert_allclose(np.diff(r["T"]), h * r["net"], rtol=0, atol=1e-13)
    total = r["T"][-1] - r["T"][0]
    assert abs(total - h * r["net"].sum()) <= 1e-9 * max(abs(total), r["T"][0])
    supplied = r["ke"][0] + r["T"][0] + np.cumsum(np.r_[0.0, r["received"] + r["dc"]])
    assert np.all(r["ke"] + r["T"] <= supplied + 1e-12)
    assert np.all((r["s"] >= 0.0) & (r["s"] <= 1.0))


def test_disabled_passes_forces_and_keeps_the_ledger():
    params = PassivityParams(enabled=False, initial_energy_J=0.5, max_energy_J=1.0)
    r, tank = _simulate(params, 2000, 0)
    assert np.all(r["s"] == 1.0)
    assert r["T"].min() < params.min_energy_J  # nothing stops the drain (it diverges)
    np.testing.assert_allclose(np.diff(r["T"]), tank.h * r["net"], rtol=1e-12, atol=1e-13)


def test_cap_spills_and_hand_computed_fill():
    params = PassivityParams(initial_energy_J=1.0, max_energy_J=1.0)
    tank = EnergyTank(params, VirtualSlaveDynamics(VirtualSlaveParams()))
    v = np.array([1.0, 0, 0])  # coasting slave: only the damper acts
    z = np.zeros(3)
    s = tank.decide(1.0, v, z, z, z)
    assert np.all(s == 1.0)
    T_raw, D, injected = tank.evaluate(1.0, v, z, z, z, s, 0.0, 0.0)
    dyn = tank.dynamics
    v_mid = dyn.a_mid * 1.0
    assert D == pytest.approx(3.0 * v_mid**2, rel=1e-14)
    assert injected == 0.0
    T_next, spilled = tank.account(T_raw)
    assert T_next == 1.0 and spilled == pytest.approx(D * 1e-3, rel=1e-12)


def test_scaling_is_the_largest_feasible():
    params = PassivityParams(initial_energy_J=0.0105, min_energy_J=0.01)
    tank = EnergyTank(params, VirtualSlaveDynamics(VirtualSlaveParams()))
    v = np.array([0.5, 0, 0])
    F_V = np.array([20.0, 0, 0])  # pushes along v: injects ~10 W, the tank has 0.5 mJ
    z = np.zeros(3)
    s = tank.decide(0.0105, v, z, z, F_V).copy()
    assert s[0] == 1.0 and s[1] == 1.0 and 0.0 < s[2] < 1.0
    T_raw, _, _ = tank.evaluate(0.0105, v, z, z, F_V, s, 0.0, 0.0)
    assert 0.01 <= T_raw <= 0.01 + 1e-12  # lands on the floor
    s_more = s.copy()
    s_more[2] *= 1 + 1e-6
    assert tank.evaluate(0.0105, v, z, z, F_V, s_more, 0.0, 0.0)[0] < 0.01


def test_validation():
    PassivityParams(strategy="tdpa").validate("passivity")  # implemented (teleop/tdpa.py)
    with pytest.raises(ConfigError, match=r"passivity\.tdpa_window_s: got -1"):
        PassivityParams(strategy="tdpa", tdpa_window_s=-1.0).validate("passivity")
    with pytest.raises(ConfigError, match=r"passivity\.strategy: got 'x'"):
        PassivityParams(strategy="x").validate("passivity")
    with pytest.raises(ConfigError, match=r"passivity\.initial_energy_J"):
        PassivityParams(initial_energy_J=0.001).validate("passivity")
