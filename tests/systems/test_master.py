"""The ``master`` block: hand, device, law and tank stepped together, as four 2.5 kHz blocks
would step them, in 500 Hz events of 5 substeps."""

import numpy as np
import pytest

from hapticnav.common.errors import ConfigError
from hapticnav.systems.master import Master
from hapticnav.systems.operator import Operator
from hapticnav.teleop.haptic import HapticDeviceModel, HapticDeviceParams, MasterLaw, MasterParams
from hapticnav.teleop.master_tank import MasterTank
from hapticnav.teleop.operator_model import OperatorModel, OperatorParams, OperatorSegment
from hapticnav.teleop.tank import PassivityParams

#: Per event: (p_des, hand_on, haptic_on, v_v), the inputs held over the event's substeps.
EVENTS = 60


def _inputs(rng):
    out = []
    for k in range(EVENTS):
        hand = k < 40 or k >= 48  # let go for 8 events
        haptic = not 20 <= k < 25
        p_des = np.array([0.06, -0.03, 0.02]) * min(1.0, k / 10) + rng.normal(0, 0.01, 3)
        v_v = rng.normal(0.0, 0.6, 3)  # a slave that often pushes the feedback to inject
        out.append((p_des, 1.0 if hand else 0.0, 1.0 if haptic else 0.0, v_v))
    return out


def _reference(operator, device, master, passivity, inputs):
    """The four blocks (operator impedance, haptic device, master controller, master tank) as
    separate 2.5 kHz blocks: at each tick each reads the others' values of the previous tick
    (held outputs), with the pure models stepped in a plain loop."""
    hand = OperatorModel(OperatorParams(stiffness_N_per_m=operator.stiffness_N_per_m))
    dev = HapticDeviceModel(device)
    law = MasterLaw(master)
    tank = MasterTank(passivity, device, meter_work=master.meter_operator_work)
    budget = master.energy_budget_power_W * law.h
    p, v = np.array(device.initial_position_m, float), np.zeros(3)
    f_h, haptic, clutch, engaged = np.zeros(3), 1.0, 0.0, 1.0
    v_star, f_f, meter = np.zeros(3), np.zeros(3), 0.0
    T, sent, counters = tank.initial, 0.0, np.zeros(3)
    rows = []
    for p_des, hand_on, haptic_on, v_v in inputs:
        ke0 = 0.5 * dev.mass * float(v @ v)
        work_ports = 0.0
        for _ in range(master.substeps):
            # Master supervisor (its feedthrough f_f_out and its update).
            display = haptic >= 0.5
            E_in = budget if engaged >= 0.5 else 0.0
            s = tank.decide(T, E_in, v, f_h, f_f, display)
            f_out = s * tank.displayed(f_f, True)
            work = tank.work(s, tank.displayed(f_f, display), v, f_h)
            # Master controller.
            if display:
                meter += law.metered_energy(f_f, v, engaged >= 0.5)
            elif engaged >= 0.5:
                meter += law.budget * law.h
            v_star_next = law.velocity_command(p, engaged >= 0.5, np.zeros(3))
            f_f_next = law.feedback_force(p, v_v, np.zeros(3))
            # Operator.
            f_h_next = hand.force(p_des if hand_on >= 0.5 else None, p, v, np.zeros(3))
            # Haptic device.
            p_next, v_next = np.zeros(3), np.zeros(3)
            a, b, c = dev.step(p, v, f_h, f_out, display, p_next, v_next)
            work_ports += dev.h * (a + b - c)
            T, paid, sent_step = tank.step(T, E_in, work)
            sent += sent_step
            counters += (E_in, tank.absorbed(work), paid)
            engaged, haptic, clutch = clutch, haptic_on, hand_on
            p, v, f_h, v_star, f_f = p_next, v_next, f_h_next, v_star_next, f_f_next
        ke1 = 0.5 * dev.mass * float(v @ v)
        rows.append((p, v, f_h, v_star, f_f, meter, T, sent, counters.copy(), ke1 - ke0))
    return rows


def _params():
    operator = OperatorParams(stiffness_N_per_m=300.0)
    device = HapticDeviceParams(initial_position_m=[0.01, 0.0, 0.0])
    master = MasterParams(energy_budget_power_W=0.05)
    passivity = PassivityParams(master_side=True, master_initial_energy_J=0.01)
    return operator, device, master, passivity


def test_the_master_block_reproduces_the_four_blocks_to_rounding(step):
    """Same inputs, 60 events of 5 substeps (0.12 s) with the hand let go, the feedback off
    and the tank's floor reached: the fused block's trajectory is the four 2.5 kHz blocks'.

    Tolerance 1e-13 relative (1e-16 J / m absolute): the block and the reference make the same
    floating-point operations in the same order on the same pure models, so they agree to the
    last bits; what remains is the reference's numpy temporaries vs the block's in-place
    buffers (identical IEEE operations) -- a real difference (one substep of lag, one missed
    substep) is 1e-4 or more."""
    operator, device, master, passivity = _params()
    assert master.substeps == 5
    inputs = _inputs(np.random.default_rng(7))
    reference = _reference(operator, device, master, passivity, inputs)
    block = Master(operator=operator, device=device, master=master, passivity=passivity)
    c = block.CreateDefaultContext()
    scaled = False
    for (p_des, hand_on, haptic_on, v_v), ref in zip(inputs, reference, strict=True):
        block.GetInputPort("p_des").FixValue(c, p_des)
        block.GetInputPort("hand_on").FixValue(c, [hand_on])
        block.GetInputPort("haptic_on").FixValue(c, [haptic_on])
        block.GetInputPort("v_v").FixValue(c, v_v)
        ke0 = block.GetOutputPort("kinetic_energy").Eval(c)[0]
        step(block, c)
        out = {
            name: block.GetOutputPort(name).Eval(c).copy()
            for name in (
                "p_m", "v_m", "f_h", "v_star", "f_f", "metered_energy", "tank_energy",
                "energy_packet", "energy_counters", "kinetic_energy", "port_powers",
                "dissipated_power", "scaling",
            )
        }  # fmt: skip
        p, v, f_h, v_star, f_f, meter, T, sent, counters, dke = ref
        for name, expected in (
            ("p_m", p), ("v_m", v), ("f_h", f_h), ("v_star", v_star), ("f_f", f_f),
            ("metered_energy", [meter]), ("tank_energy", [T]), ("energy_packet", [sent]),
            ("energy_counters", counters),
        ):  # fmt: skip
            np.testing.assert_allclose(out[name], expected, rtol=1e-13, atol=1e-16, err_msg=name)
        # The device's balance over the event: KE+ - KE = N h (sum(port powers) - loss).
        n_h = master.substeps / master.rate_hz
        dke_block = out["kinetic_energy"][0] - ke0
        assert dke_block == pytest.approx(dke, rel=1e-12, abs=1e-18)
        balance = n_h * (out["port_powers"].sum() - out["dissipated_power"][0])
        assert dke_block == pytest.approx(balance, rel=1e-9, abs=1e-15)
        # The tank's ledger closes exactly: T = T0 + budget + absorbed - paid - sent.
        budget, absorbed, paid = out["energy_counters"]
        closure = passivity.master_initial_energy_J + budget + absorbed - paid - sent
        assert out["tank_energy"][0] == pytest.approx(closure, abs=1e-15)
        assert out["tank_energy"][0] >= passivity.master_min_energy_J - 1e-15
        scaled |= out["scaling"][0] < 1.0
    assert scaled  # the floor was reached: the tank scaled the feedback
    assert np.abs(reference[45][3]).max() == 0.0  # the hand let go: no command
    assert np.abs(reference[-1][3]).max() > 0.0


def test_one_substep_per_event_is_the_device_rate(step):
    """event_rate_hz = rate_hz: one substep, the same as the four blocks at 2.5 kHz."""
    operator, device, _, passivity = _params()
    master = MasterParams(event_rate_hz=2500.0)
    assert master.substeps == 1
    inputs = _inputs(np.random.default_rng(2))[:30]
    reference = _reference(operator, device, master, passivity, inputs)
    block = Master(operator=operator, device=device, master=master, passivity=passivity)
    c = block.CreateDefaultContext()
    for (p_des, hand_on, haptic_on, v_v), ref in zip(inputs, reference, strict=True):
        for name, value in (("p_des", p_des), ("hand_on", [hand_on]), ("haptic_on", [haptic_on])):
            block.GetInputPort(name).FixValue(c, value)
        block.GetInputPort("v_v").FixValue(c, v_v)
        step(block, c)
        np.testing.assert_allclose(block.GetOutputPort("p_m").Eval(c), ref[0], rtol=1e-13)
        np.testing.assert_allclose(block.GetOutputPort("tank_energy").Eval(c), [ref[6]])


def test_without_the_tank_the_laws_packets_go_to_the_channel(step):
    operator, device, master, _ = _params()
    block = Master(operator=operator, device=device, master=master, passivity=None)
    assert not block.HasOutputPort("tank_energy")
    c = block.CreateDefaultContext()
    block.GetInputPort("p_des").FixValue(c, [0.04, 0.0, 0.0])
    block.GetInputPort("hand_on").FixValue(c, [1.0])
    block.GetInputPort("haptic_on").FixValue(c, [1.0])
    block.GetInputPort("v_v").FixValue(c, [0.0, 0.0, 0.0])
    for _ in range(50):
        step(block, c)
    packets = block.GetOutputPort("energy_packet").Eval(c)[0]
    assert packets == block.GetOutputPort("metered_energy").Eval(c)[0] > 0.0
    np.testing.assert_array_equal(
        block.GetOutputPort("f_f_out").Eval(c), block.GetOutputPort("f_f").Eval(c)
    )


def test_a_real_device_replaces_the_simulated_hand_and_device(step):
    """device_input: the law reads the device's p_m; the budget fills the packets; no
    device or hand outputs."""
    operator, device, _, _ = _params()
    master = MasterParams(energy_budget_power_W=0.1)
    block = Master(operator=operator, device=device, master=master, device_input=True)
    assert not block.HasOutputPort("kinetic_energy") and not block.HasInputPort("p_des")
    c = block.CreateDefaultContext()
    block.GetInputPort("p_m").FixValue(c, [0.04, 0.0, 0.0])
    block.GetInputPort("v_m").FixValue(c, [0.0, 0.0, 0.0])
    block.GetInputPort("hand_on").FixValue(c, [1.0])
    block.GetInputPort("haptic_on").FixValue(c, [0.0])
    block.GetInputPort("v_v").FixValue(c, [0.25, 0.0, 0.0])
    step(block, c)
    np.testing.assert_allclose(block.GetOutputPort("v_star").Eval(c), [0.5, 0, 0])  # 12.5 * 0.04
    np.testing.assert_allclose(block.GetOutputPort("f_f_out").Eval(c), [-3.0, 0, 0])
    # Feedback off, clutch engaged: only the budget, 0.1 W over the event's 2 ms.
    assert block.GetOutputPort("energy_packet").Eval(c)[0] == pytest.approx(0.1 * 0.002)
    block.GetInputPort("hand_on").FixValue(c, [0.0])
    step(block, c)
    assert np.all(block.GetOutputPort("v_star").Eval(c) == 0.0)


def test_a_real_device_with_the_hands_force_keeps_the_master_tank(step):
    """device_input with ``f_h`` and the tank: a handle moving along the feedback takes the
    feedback's work from the tank, which reaches its floor and scales the force; its ledger
    closes exactly."""
    operator, device, master, passivity = _params()
    block = Master(
        operator=operator, device=device, master=master, passivity=passivity, device_input=True
    )
    c = block.CreateDefaultContext()
    block.GetInputPort("p_m").FixValue(c, [0.02, 0.0, 0.0])
    block.GetInputPort("v_m").FixValue(c, [-0.3, 0.0, 0.0])  # along f_f = -3 N: injecting
    block.GetInputPort("f_h").FixValue(c, [-1.0, 0.0, 0.0])
    block.GetInputPort("hand_on").FixValue(c, [1.0])
    block.GetInputPort("haptic_on").FixValue(c, [1.0])
    block.GetInputPort("v_v").FixValue(c, [0.0, 0.0, 0.0])
    for _ in range(50):
        step(block, c)
    T = block.GetOutputPort("tank_energy").Eval(c)[0]
    budget, absorbed, paid = block.GetOutputPort("energy_counters").Eval(c)
    sent = block.GetOutputPort("energy_packet").Eval(c)[0]
    assert paid > 0.0 and absorbed == 0.0
    assert T == pytest.approx(passivity.master_initial_energy_J + budget - paid - sent, abs=1e-15)
    assert T >= passivity.master_min_energy_J - 1e-15
    assert block.GetOutputPort("scaling").Eval(c)[0] < 1.0


def test_the_rates_are_checked():
    with pytest.raises(ConfigError, match=r"master.event_rate_hz: got 1000.0"):
        MasterParams(event_rate_hz=1000.0).validate("master")
    with pytest.raises(ConfigError, match=r"master.event_rate_hz: got 5000.0"):
        MasterParams(event_rate_hz=5000.0).validate("master")
    operator, device, master, passivity = _params()
    with pytest.raises(ConfigError, match=r"operator.rate_hz: got 1000.0; allowed: haptic"):
        Master(operator=OperatorParams(rate_hz=1000.0), device=device, master=master)


def test_the_operator_outputs_the_schedule_at_the_time_read():
    params = OperatorParams(
        segments=[
            OperatorSegment(t_start_s=0.0, t_end_s=2.0, p_des_end_m=[0.04, 0, 0]),
            OperatorSegment(t_start_s=2.0, t_end_s=3.0, hand_on=False, haptic_on=False),
        ],
    )
    op = Operator(params=params)
    assert [op.get_output_port(i).get_name() for i in range(3)] == ["p_des", "hand_on", "haptic_on"]
    c = op.CreateDefaultContext()
    c.SetTime(1.0)
    np.testing.assert_allclose(op.GetOutputPort("p_des").Eval(c), [0.02, 0, 0])
    assert op.GetOutputPort("hand_on").Eval(c)[0] == op.GetOutputPort("haptic_on").Eval(c)[0] == 1
    c.SetTime(2.5)  # hands off, feedback off
    assert np.all(op.GetOutputPort("p_des").Eval(c) == 0.0)
    assert op.GetOutputPort("hand_on").Eval(c)[0] == op.GetOutputPort("haptic_on").Eval(c)[0] == 0
    c.SetTime(3.5)  # outside the schedule: hands off, default_haptic_on
    assert op.GetOutputPort("haptic_on").Eval(c)[0] == 1.0


@pytest.mark.parametrize("pull_from_s, released_at_s", [(0.0, None), (3.65, 3.7), (99.0, 5.0)])
def test_a_goal_directed_operator_pilots_on_until_it_feels_the_pull(pull_from_s, released_at_s):
    """The piloted segment (ends at 3 s) goes on while the pull is under until_pull_N: felt
    from the start, it ends at 3 s exactly as without the goal; felt from 3.65 s, the hand lets
    go at the next decision (3.7 s); never felt, at the longest extension (5 s)."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder, LeafSystem
    from pydrake.systems.primitives import VectorLog, VectorLogSink

    class Pull(LeafSystem):
        def __init__(self):
            super().__init__()
            self.DeclareVectorOutputPort(
                "pull",
                3,
                lambda c, o: o.SetFromVector([0.0, 0.6 * (c.get_time() >= pull_from_s), 0.0]),
            )

    params = OperatorParams(
        segments=[
            OperatorSegment(
                t_start_s=1.0,
                t_end_s=3.0,
                p_des_end_m=[0.04, 0, 0],
                until_pull_N=0.5,
                max_extension_s=2.0,
            ),
        ],
    )
    b = DiagramBuilder()
    op = b.AddSystem(Operator(params=params))
    pull = b.AddSystem(Pull())
    b.Connect(pull.get_output_port(), op.GetInputPort("pull"))
    log = b.AddSystem(VectorLogSink(1, publish_period=0.01))
    b.Connect(op.GetOutputPort("hand_on"), log.get_input_port())
    diagram = b.Build()
    sim = Simulator(diagram)
    sim.AdvanceTo(6.0)
    data: VectorLog = log.FindLog(sim.get_context())
    t, on = data.sample_times(), data.data()[0]
    last_on = t[on > 0.5].max()
    expected = 3.0 if released_at_s is None else released_at_s
    assert expected - 0.011 < last_on <= expected + 1e-9, (last_on, expected)
