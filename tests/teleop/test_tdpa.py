"""Time-domain passivity (windowed Hannaford-Ryu observer/controller) and the master-side tank."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from hapticnav.common.errors import ConfigError
from hapticnav.systems.passivity import MakePassivitySupervisor, PassivitySupervisor
from hapticnav.systems.passivity_tdpa import TimeDomainPassivitySupervisor
from hapticnav.systems.virtual_slave import VirtualSlave
from hapticnav.teleop.haptic import HapticDeviceModel, HapticDeviceParams
from hapticnav.teleop.master_tank import MasterTank
from hapticnav.teleop.tank import PassivityParams
from hapticnav.teleop.virtual_slave import VirtualSlaveParams

H = 1e-3


def _slave_with_tdpa(F_V, params, duration=3.0):
    """A slave pushed by a constant vision force (an active port), supervised by TDPA."""
    b = DiagramBuilder()
    sp = VirtualSlaveParams()
    slave = b.AddSystem(VirtualSlave(params=sp))
    sup = b.AddSystem(MakePassivitySupervisor(params=params, slave_params=sp))
    assert isinstance(sup, TimeDomainPassivitySupervisor)
    zero = b.AddSystem(ConstantVectorSource([0.0, 0.0, 0.0]))
    force = b.AddSystem(ConstantVectorSource(F_V))
    for dst in (slave, sup):
        b.Connect(zero.get_output_port(), dst.GetInputPort("v_star"))
        b.Connect(force.get_output_port(), dst.GetInputPort("F_V"))
    b.Connect(slave.GetOutputPort("v_v"), sup.GetInputPort("v_v"))
    b.Connect(sup.GetOutputPort("scaling"), slave.GetInputPort("scaling"))
    names = ["tank_energy", "scaling", "dissipated_power", "received_power", "injected_power",
             "spilled_power"]  # fmt: skip
    logs = {n: LogVectorOutput(sup.GetOutputPort(n), b, publish_period=H) for n in names}
    logs["ke"] = LogVectorOutput(slave.GetOutputPort("kinetic_energy"), b, publish_period=H)
    sim = Simulator(b.Build())
    sim.AdvanceTo(duration)
    root = sim.get_context()
    return {n: log.FindLog(root).data() for n, log in logs.items()}


def _ledger_closes(d):
    E = d["tank_energy"][0]
    net = d["dissipated_power"][0] + d["received_power"][0] - d["injected_power"][0]
    net -= d["spilled_power"][0]
    np.testing.assert_allclose(np.diff(E), H * net[1:], atol=1e-13, rtol=0)


def test_observer_stays_non_negative_and_ledger_closes():
    """A constant 5 N push: the PC keeps the windowed observed energy >= 0 whenever it acts,
    and the observer's ledger closes exactly (same identity as the tank's)."""
    params = PassivityParams(strategy="tdpa", initial_energy_J=0.2, tdpa_window_s=0.0,
                             tdpa_velocity_floor_m_per_s=1e-4)  # fmt: skip
    d = _slave_with_tdpa([5.0, 0.0, 0.0], params)
    _ledger_closes(d)
    assert d["tank_energy"][0].min() >= -1e-12
    assert d["scaling"][2].min() < 1.0
    # Without a window the observer is the plain Hannaford-Ryu PO: the slave (storage KE)
    # never holds more than the initial credit.
    assert np.all(d["ke"][0] <= params.initial_energy_J + 1e-9)


def test_window_forgets_the_initial_credit():
    """With a 0.5 s window and no push, the initial credit leaves the observer after one
    window, logged as spilled energy (exactly the credit)."""
    params = PassivityParams(strategy="tdpa", initial_energy_J=0.3, tdpa_window_s=0.5)
    d = _slave_with_tdpa([0.0, 0.0, 0.0], params, duration=1.0)
    _ledger_closes(d)
    E = d["tank_energy"][0]
    assert E[100] == pytest.approx(0.3) and abs(E[-1]) < 1e-12
    assert H * d["spilled_power"][0].sum() == pytest.approx(0.3, rel=1e-12)


def test_windowed_pc_bounds_the_energy_per_window():
    """A windowed PO limits what the active port injects to what the window holds. When the
    credit leaves the window, the debits it paid for are still inside: the observer shows a
    debt and the PC cuts the push (s = 0) until the debits leave too."""
    params = PassivityParams(strategy="tdpa", initial_energy_J=0.2, tdpa_window_s=0.5,
                             tdpa_velocity_floor_m_per_s=1e-4)  # fmt: skip
    d = _slave_with_tdpa([5.0, 0.0, 0.0], params)
    _ledger_closes(d)
    assert d["ke"][0].max() <= params.initial_energy_J + 1e-9
    E, s = d["tank_energy"][0], d["scaling"][2]
    in_debt = E < -1e-9
    assert in_debt.any() and s.min() == 0.0  # a debt: the push is cut
    assert E.min() >= -params.initial_energy_J - 1e-9  # at most the forgotten credit


def test_velocity_floor_lets_small_violations_pass():
    """With a floor above every velocity the PC never acts: forces pass, the observer's debt
    grows (the known price of the floor)."""
    params = PassivityParams(strategy="tdpa", initial_energy_J=0.05, tdpa_window_s=0.0,
                             tdpa_velocity_floor_m_per_s=10.0)  # fmt: skip
    d = _slave_with_tdpa([5.0, 0.0, 0.0], params)
    assert np.all(d["scaling"] == 1.0)
    assert d["tank_energy"][0].min() < -0.5
    _ledger_closes(d)


def test_strategy_selection_and_errors():
    sp = VirtualSlaveParams()
    assert isinstance(MakePassivitySupervisor(params=PassivityParams(), slave_params=sp),
                      PassivitySupervisor)  # fmt: skip
    with pytest.raises(ConfigError, match="passivity.strategy"):
        TimeDomainPassivitySupervisor(params=PassivityParams(), slave_params=sp)
    with pytest.raises(ConfigError, match="passivity.strategy"):
        PassivitySupervisor(params=PassivityParams(strategy="tdpa"), slave_params=sp)
    with pytest.raises(ConfigError, match="passivity.tdpa_velocity_floor_m_per_s"):
        PassivityParams(tdpa_velocity_floor_m_per_s=-1.0).validate("passivity")
    with pytest.raises(ConfigError, match="passivity.master_send_threshold_J"):
        PassivityParams(master_send_threshold_J=1e-4).validate("passivity")


# ---------------------------------------------------------------------------------------------
# The master-side tank.


def test_master_tank_pays_exactly_the_devices_feedback_work():
    """The tank's predicted work equals the device model's displayed-feedback power x h, for
    random states and any scale (the same midpoint arithmetic)."""
    dev = HapticDeviceParams()
    tank = MasterTank(PassivityParams(master_side=True), dev)
    model = HapticDeviceModel(dev)
    rng = np.random.default_rng(0)
    p_out, v_out = np.zeros(3), np.zeros(3)
    for _ in range(20):
        v, f_h, f_f = rng.normal(size=3) * 0.3, rng.normal(size=3) * 3, rng.normal(size=3) * 8
        s = rng.uniform()
        f = tank.displayed(f_f, True).copy()
        _, p_fb, _ = model.step(np.zeros(3), v, f_h, s * f, True, p_out, v_out)
        assert tank.work(s, f, v, f_h) == pytest.approx(model.h * p_fb, rel=1e-12, abs=1e-15)


def test_master_tank_floor_scales_the_feedback():
    """Feedback pushing the handle along its motion (positive work) with a nearly empty
    tank: s < 1 and the tank lands at, not below, its floor."""
    dev = HapticDeviceParams()
    params = PassivityParams(master_side=True, master_min_energy_J=0.001)
    tank = MasterTank(params, dev)
    v, f_h, f_f = np.array([0.5, 0, 0]), np.zeros(3), np.array([10.0, 0, 0])
    T = 0.001 + 1e-4  # less than one step of the unscaled work (~2e-3 J)
    s = tank.decide(T, 0.0, v, f_h, f_f, True)
    assert 0.0 < s < 1.0
    work = tank.work(s, tank.displayed(f_f, True), v, f_h)
    T_next, paid, sent = tank.step(T, 0.0, work)
    assert T_next >= 0.001 - 1e-15 and T_next == pytest.approx(0.001, abs=1e-12)
    assert sent == 0.0 and paid == pytest.approx(work)
    # Absorbing feedback (against the motion) is never scaled; the work the handle does
    # against it is credited, and the surplus above the threshold is sent to the slave side.
    assert tank.decide(T, 0.0, v, f_h, -f_f, True) == 1.0
    T_next, paid, sent = tank.step(0.09, 0.0, -0.03)
    assert paid == 0.0 and sent == pytest.approx(0.02) and T_next == pytest.approx(0.1)
    # Disabled: unscaled, everything metered is sent on, the tank is a ledger.
    off = MasterTank(PassivityParams(master_side=True, enabled=False), dev)
    assert off.decide(T, 0.0, v, f_h, f_f, True) == 1.0
    assert off.step(0.05, 0.02, 0.03) == pytest.approx((0.02, 0.03, 0.02))
