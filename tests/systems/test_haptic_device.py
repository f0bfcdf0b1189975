import numpy as np
import pytest

from hapticnav.systems.haptic_device import HapticDevice
from hapticnav.teleop.haptic import HapticDeviceParams


def test_step_energy_and_optional_ports(step):
    params = HapticDeviceParams()
    dev = HapticDevice(params=params)
    assert dev.get_name() == "haptic_device"
    c = dev.CreateDefaultContext()
    dev.GetInputPort("f_h").FixValue(c, [1.0, 0.0, 0.0])
    dev.GetInputPort("f_f").FixValue(c, [0.0, 20.0, 0.0])  # saturated to 12 N
    h, m, b = 1 / 2500, 0.2, 2.0
    step(dev, c)
    v_expected = h * np.array([1.0, 12.0, 0.0]) / (m + h * b / 2)
    np.testing.assert_allclose(dev.GetOutputPort("v_m").Eval(c), v_expected, rtol=1e-13)
    np.testing.assert_allclose(dev.GetOutputPort("p_m").Eval(c), h * v_expected, rtol=1e-13)
    assert dev.GetOutputPort("clutch_engaged").Eval(c)[0] == 1.0  # unconnected = engaged
    ke = dev.GetOutputPort("kinetic_energy").Eval(c)[0]
    powers = dev.GetOutputPort("port_powers").Eval(c)
    loss = dev.GetOutputPort("dissipated_power").Eval(c)[0]
    assert ke == pytest.approx(h * (powers.sum() - loss), rel=1e-12)  # from rest
    np.testing.assert_allclose(powers, [v_expected[0] / 2, 12.0 * v_expected[1] / 2], rtol=1e-13)
    # Feedback off and clutch released.
    dev.GetInputPort("haptic_on").FixValue(c, [0.0])
    dev.GetInputPort("clutch").FixValue(c, [0.0])
    v0 = dev.GetOutputPort("v_m").Eval(c).copy()
    step(dev, c)
    v1 = dev.GetOutputPort("v_m").Eval(c)
    np.testing.assert_allclose(
        v1, ((m - h * b / 2) * v0 + h * np.array([1.0, 0, 0])) / (m + h * b / 2), rtol=1e-13
    )
    assert dev.GetOutputPort("clutch_engaged").Eval(c)[0] == 0.0


def test_workspace_is_never_left(step):
    dev = HapticDevice(params=HapticDeviceParams())
    c = dev.CreateDefaultContext()
    dev.GetInputPort("f_h").FixValue(c, [20.0, 0.0, 0.0])
    dev.GetInputPort("f_f").FixValue(c, [0.0, 0.0, 0.0])
    for _ in range(2500):
        step(dev, c)
    assert np.linalg.norm(dev.GetOutputPort("p_m").Eval(c)) <= 0.08 * (1 + 1e-15)
    assert abs(dev.GetOutputPort("v_m").Eval(c)[0]) < 1e-12  # pinned at the wall
