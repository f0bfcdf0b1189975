import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from hapticnav.common.errors import ConfigError
from hapticnav.systems.passivity import PassivitySupervisor
from hapticnav.systems.virtual_slave import VirtualSlave
from hapticnav.teleop.tank import PassivityParams
from hapticnav.teleop.virtual_slave import VirtualSlaveParams


def _slave_with_tank(F_V, tank_params, packets=None, supervised=True, duration_s=3.0):
    b = DiagramBuilder()
    sp = VirtualSlaveParams()
    slave = b.AddSystem(VirtualSlave(params=sp))
    tank = b.AddSystem(PassivitySupervisor(params=tank_params, slave_params=sp))
    v_star = b.AddSystem(ConstantVectorSource([0.0, 0.0, 0.0]))
    force = b.AddSystem(ConstantVectorSource(F_V))
    for dst in (slave, tank):
        b.Connect(v_star.get_output_port(), dst.GetInputPort("v_star"))
        b.Connect(force.get_output_port(), dst.GetInputPort("F_V"))
    if packets is not None:
        b.Connect(b.AddSystem(packets).get_output_port(0), tank.GetInputPort("energy_packet"))
    b.Connect(slave.GetOutputPort("v_v"), tank.GetInputPort("v_v"))
    b.Connect(tank.GetOutputPort("scaling"), slave.GetInputPort("scaling"))
    if supervised:
        b.Connect(tank.GetOutputPort("slave_step"), slave.GetInputPort("supervised_step"))
    names = ["tank_energy", "scaling", "dissipated_power", "received_power", "injected_power",
             "spilled_power", "port_powers"]  # fmt: skip
    logs = {n: LogVectorOutput(tank.GetOutputPort(n), b, publish_period=1e-3) for n in names}
    logs["ke"] = LogVectorOutput(slave.GetOutputPort("kinetic_energy"), b, publish_period=1e-3)
    logs["slave_powers"] = LogVectorOutput(slave.GetOutputPort("port_powers"), b, 1e-3)
    for port in ("x_v", "v_v", "a_v", "safety_force"):
        logs[port] = LogVectorOutput(slave.GetOutputPort(port), b, 1e-3)
    sim = Simulator(b.Build())
    sim.AdvanceTo(duration_s)
    root = sim.get_context()
    return {n: log.FindLog(root).data() for n, log in logs.items()}


def test_constant_push_is_limited_by_the_tank():
    """A constant 5 N vision push (an active port) would give the slave 5/b_v = 1.67 m/s and
    keep injecting b_v v^2 - recycled by the damper - plus the kinetic energy. The tank allows
    only T(0) - epsilon of net energy."""
    params = PassivityParams(initial_energy_J=0.2, min_energy_J=0.01, max_energy_J=1.0)
    d = _slave_with_tank([5.0, 0.0, 0.0], params)
    T = d["tank_energy"][0]
    assert T.min() >= params.min_energy_J
    assert d["scaling"][2].min() < 1.0
    h = 1e-3
    net = d["dissipated_power"][0] + d["received_power"][0] - d["injected_power"][0]
    net -= d["spilled_power"][0]
    np.testing.assert_allclose(np.diff(T), h * net[1:], atol=1e-14, rtol=0)
    # Slave's own balance: KE+ - KE = h * sum(port powers) at every step.
    np.testing.assert_allclose(
        np.diff(d["ke"][0]), h * d["slave_powers"].sum(axis=0)[1:], atol=1e-14, rtol=0
    )
    # Passivity: KE + T never exceeds the initial budget (no packets).
    assert np.all(d["ke"][0] + T <= params.initial_energy_J + 1e-12)
    # The tank's active powers and the slave's port powers agree (master port: minus damper).
    np.testing.assert_allclose(d["port_powers"][2], d["slave_powers"][2], atol=1e-15)


def test_supervised_step_is_the_slaves_own_step():
    """The slave applying the supervisor's copy of its step (``slave_step``) moves exactly as
    it does stepping its own dynamics, also while the tank scales the forces."""
    params = PassivityParams(initial_energy_J=0.2, min_energy_J=0.01, max_energy_J=1.0)
    own = _slave_with_tank([5.0, 0.0, 0.0], params, supervised=False, duration_s=1.0)
    supervised = _slave_with_tank([5.0, 0.0, 0.0], params, supervised=True, duration_s=1.0)
    assert own["scaling"][2].min() < 1.0  # the tank acts within the run
    for name, data in own.items():
        np.testing.assert_array_equal(supervised[name], data, err_msg=name)


def test_disabled_passes_unscaled():
    params = PassivityParams(enabled=False, initial_energy_J=0.2, max_energy_J=1.0)
    d = _slave_with_tank([5.0, 0.0, 0.0], params)
    assert np.all(d["scaling"] == 1.0)
    assert d["ke"][0, -1] == pytest.approx(0.5 * 0.75 * (5.0 / 3.0) ** 2, rel=1e-3)
    assert d["tank_energy"][0].min() < 0.0  # a ledger only


def test_received_energy_is_credited_once():
    # Cumulative delivered energy: 0.1 J at first tick, then constant (a held value).
    params = PassivityParams(initial_energy_J=0.5, max_energy_J=10.0)
    d = _slave_with_tank([0.0, 0.0, 0.0], params, packets=ConstantVectorSource([0.1]))
    received = 1e-3 * d["received_power"][0].sum()
    assert received == pytest.approx(0.1, rel=1e-12)
    assert d["tank_energy"][0, -1] == pytest.approx(0.6, rel=1e-12)


def test_rate_mismatch_and_strategy_errors():
    with pytest.raises(ConfigError, match="passivity.rate_hz"):
        PassivitySupervisor(
            params=PassivityParams(rate_hz=500.0), slave_params=VirtualSlaveParams()
        )
    with pytest.raises(ConfigError, match="passivity.strategy"):
        PassivitySupervisor(
            params=PassivityParams(strategy="tdpa"), slave_params=VirtualSlaveParams()
        )
