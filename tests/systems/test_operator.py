import numpy as np
import pytest

from hapticnav.systems.operator import Operator
from hapticnav.teleop.operator_model import OperatorParams, OperatorSegment


def test_ports_and_impedance(step):
    params = OperatorParams(
        stiffness_N_per_m=200.0,
        damping_N_s_per_m=8.0,
        segments=[
            OperatorSegment(t_start_s=0.0, t_end_s=2.0, p_des_end_m=[0.04, 0, 0]),
            OperatorSegment(t_start_s=2.0, t_end_s=3.0, hand_on=False, haptic_on=False),
        ],
    )
    op = Operator(params=params)
    assert op.get_name() == "operator"
    assert [op.get_output_port(i).get_name() for i in range(3)] == ["f_h", "haptic_on", "clutch"]
    c = op.CreateDefaultContext()
    op.GetInputPort("p_m").FixValue(c, [0.01, 0.0, 0.0])
    op.GetInputPort("v_m").FixValue(c, [0.05, 0.0, 0.0])
    c.SetTime(1.0)  # p_des = 0.02
    step(op, c)
    np.testing.assert_allclose(op.GetOutputPort("f_h").Eval(c), [200 * 0.01 - 8 * 0.05, 0, 0])
    assert op.GetOutputPort("haptic_on").Eval(c)[0] == 1.0
    assert op.GetOutputPort("clutch").Eval(c)[0] == 1.0
    c.SetTime(2.5)  # hands off, feedback off
    step(op, c)
    assert np.all(op.GetOutputPort("f_h").Eval(c) == 0.0)
    assert op.GetOutputPort("haptic_on").Eval(c)[0] == 0.0
    assert op.GetOutputPort("clutch").Eval(c)[0] == 0.0


def test_initial_outputs_follow_the_schedule_at_zero():
    op = Operator(params=OperatorParams())  # empty schedule: hands off, feedback on
    c = op.CreateDefaultContext()
    assert op.GetOutputPort("clutch").Eval(c)[0] == 0.0
    assert op.GetOutputPort("haptic_on").Eval(c)[0] == pytest.approx(1.0)
