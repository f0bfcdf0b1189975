import numpy as np
import pytest

from hapticnav.systems.master import MasterController
from hapticnav.teleop.haptic import MasterParams


def test_law_clutch_saturation_and_metering(step):
    mc = MasterController(params=MasterParams())
    assert mc.get_name() == "master_controller"
    c = mc.CreateDefaultContext()
    mc.GetInputPort("p_m").FixValue(c, [0.04, 0.0, 0.0])
    mc.GetInputPort("v_m").FixValue(c, [0.1, 0.0, 0.0])
    mc.GetInputPort("v_v").FixValue(c, [0.25, 0.0, 0.0])
    step(mc, c)
    np.testing.assert_allclose(mc.GetOutputPort("v_star").Eval(c), [0.5, 0, 0])  # 12.5 * 0.04
    f_f = mc.GetOutputPort("f_f").Eval(c).copy()
    np.testing.assert_allclose(f_f, [150.0 * (0.25 / 12.5 - 0.04), 0, 0])  # -3 N
    assert mc.GetOutputPort("energy_packet").Eval(c)[0] == 0.0  # f_f was 0 during the step
    step(mc, c)
    # The operator moved the handle (+0.1 m/s) against -3 N: 0.3 W over 0.4 ms.
    assert mc.GetOutputPort("energy_packet").Eval(c)[0] == pytest.approx(0.3 / 2500)
    # Clutch released: zero command; feedback not displayed: nothing metered.
    mc.GetInputPort("clutch_engaged").FixValue(c, [0.0])
    mc.GetInputPort("haptic_on").FixValue(c, [0.0])
    step(mc, c)
    assert np.all(mc.GetOutputPort("v_star").Eval(c) == 0.0)
    assert mc.GetOutputPort("energy_packet").Eval(c)[0] == pytest.approx(0.3 / 2500)
    mc.GetInputPort("p_m").FixValue(c, [0.08, 0.08, 0.0])
    mc.GetInputPort("v_v").FixValue(c, [0.0, 0.0, 0.0])
    step(mc, c)
    assert np.linalg.norm(mc.GetOutputPort("f_f").Eval(c)) == pytest.approx(12.0)
