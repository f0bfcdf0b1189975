import numpy as np
import pytest

from hapticnav.systems.virtual_slave import VirtualSlave
from hapticnav.teleop.virtual_slave import VirtualSlaveParams


def test_step_hand_computed_and_port_powers(step):
    slave = VirtualSlave(params=VirtualSlaveParams(initial_position_m=[1.0, 2.0, 3.0]))
    assert slave.get_name() == "virtual_slave"
    c = slave.CreateDefaultContext()
    slave.set_state(c, x_v=[1.0, 2.0, 3.0], v_v=[0.2, 0.0, 0.0])
    slave.GetInputPort("v_star").FixValue(c, [1.0, 0.0, 0.0])
    slave.GetInputPort("F_c").FixValue(c, [0.0, 0.5, 0.0])
    slave.GetInputPort("F_V").FixValue(c, [0.0, 0.0, -0.2])
    slave.GetInputPort("scaling").FixValue(c, [1.0, 0.5, 1.0])
    ke0 = slave.GetOutputPort("kinetic_energy").Eval(c)[0]
    assert ke0 == pytest.approx(0.5 * 0.75 * 0.04)
    step(slave, c)
    h, m, b = 1e-3, 0.75, 3.0
    v0 = np.array([0.2, 0, 0])
    F_a = np.array([b * 1.0, 0.25, -0.2])
    v1 = ((m - h * b / 2) * v0 + h * F_a) / (m + h * b / 2)
    np.testing.assert_allclose(slave.GetOutputPort("v_v").Eval(c), v1, rtol=1e-13)
    np.testing.assert_allclose(slave.GetOutputPort("x_v").Eval(c), [1, 2, 3] + h * v1, rtol=1e-13)
    v_mid = 0.5 * (v0 + v1)
    expected = [(b * np.array([1.0, 0, 0]) - b * v_mid) @ v_mid, 0.25 * v_mid[1], -0.2 * v_mid[2]]
    powers = slave.GetOutputPort("port_powers").Eval(c)
    np.testing.assert_allclose(powers, expected, rtol=1e-12)
    ke1 = slave.GetOutputPort("kinetic_energy").Eval(c)[0]
    assert ke1 - ke0 == pytest.approx(h * powers.sum(), abs=1e-16)
    # The acceleration feed-forward is the step's (v+ - v) / h = (F_a - b_v v_mid) / m_v.
    a_v = slave.GetOutputPort("a_v").Eval(c)
    np.testing.assert_allclose(a_v, (v1 - v0) / h, rtol=1e-9)
    np.testing.assert_allclose(a_v, (F_a - b * v_mid) / m, rtol=1e-9)


def test_optional_ports_default_to_free_unscaled_slave(step):
    slave = VirtualSlave(params=VirtualSlaveParams())
    c = slave.CreateDefaultContext()
    slave.GetInputPort("v_star").FixValue(c, [0.4, 0.0, 0.0])
    for _ in range(3000):
        step(slave, c)
    np.testing.assert_allclose(slave.GetOutputPort("v_v").Eval(c), [0.4, 0, 0], rtol=1e-5)
    # No feedthrough: the outputs are state, so the slave closes loops without algebraic loops.
    assert not slave.HasAnyDirectFeedthrough()
