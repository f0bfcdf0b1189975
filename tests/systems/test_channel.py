import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, Sine

from hapticnav.systems.channel import Channel
from hapticnav.teleop.channel import ChannelParams


def test_delay_of_k_samples_in_a_diagram():
    b = DiagramBuilder()
    ch = b.AddSystem(Channel(params=ChannelParams(delay_s=0.005)))
    sine = b.AddSystem(Sine(amplitude=1.0, frequency=10.0, phase=0.3, size=3))
    energy = b.AddSystem(ConstantVectorSource([0.0]))
    b.Connect(sine.get_output_port(0), ch.GetInputPort("v_star_in"))
    b.Connect(sine.get_output_port(0), ch.GetInputPort("v_v_in"))
    b.Connect(energy.get_output_port(), ch.GetInputPort("energy_packet_in"))
    log = LogVectorOutput(ch.GetOutputPort("v_star_out"), b, publish_period=1e-3)
    back = LogVectorOutput(ch.GetOutputPort("v_v_out"), b, publish_period=1e-3)
    d = b.Build()
    sim = Simulator(d)
    sim.AdvanceTo(0.1)
    root = sim.get_context()
    t = log.FindLog(root).sample_times()
    y = log.FindLog(root).data()[0]
    # Logged at t_k: the channel's output after tick k-1, i.e. the input at t_{k-1-5}.
    sent_at = np.maximum(t - 1e-3 - 0.005, 0.0)
    expected = np.sin(10.0 * sent_at + 0.3)  # Sine.frequency is in rad/s
    np.testing.assert_allclose(y[1:], expected[1:], atol=1e-12)
    np.testing.assert_allclose(back.FindLog(root).data()[0], y)
    assert ch.get_name() == "channel"


def test_energy_outputs_close_the_ledger():
    ch = Channel(params=ChannelParams(delay_s=0.003, loss_probability=0.5, seed=1))
    c = ch.CreateDefaultContext()
    ch.GetInputPort("v_star_in").FixValue(c, [1.0, 2.0, 3.0])
    ch.GetInputPort("v_v_in").FixValue(c, [0.0, 0.0, 0.0])
    for n in range(50):
        ch.GetInputPort("energy_packet_in").FixValue(c, [0.01 * (n + 1)])
        ds = ch.AllocateDiscreteVariables()
        ch.CalcForcedDiscreteVariableUpdate(c, ds)
        c.get_mutable_discrete_state().SetFrom(ds)
        delivered = ch.GetOutputPort("energy_packet_out").Eval(c)[0]
        transit = ch.GetOutputPort("energy_in_transit").Eval(c)[0]
        lost = ch.GetOutputPort("energy_lost").Eval(c)[0]
        assert abs(delivered + transit + lost - 0.01 * (n + 1)) < 1e-12
    np.testing.assert_array_equal(ch.GetOutputPort("v_star_out").Eval(c), [1.0, 2.0, 3.0])
    assert 0.0 < lost < 0.5
