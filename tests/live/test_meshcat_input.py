"""The browser operator and panel: Drake's Meshcat driven through its own API and through a
WebSocket client that sends what the page sends."""

import math
import time

import numpy as np
import pytest
from meshcat_client import MeshcatPageClient
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from hapticnav.common.errors import ConfigError
from hapticnav.live import hand_input as H
from hapticnav.live import meshcat_operator as MO
from hapticnav.live import meshcat_panel as MP
from hapticnav.live.protocol import LINK_STATUS_LABELS
from hapticnav.systems.master import Master
from hapticnav.teleop.haptic import HapticDeviceParams, MasterParams
from hapticnav.teleop.operator_model import OperatorParams

K_H, B_H = 200.0, 8.0


@pytest.fixture(scope="module")
def meshcat():
    return Meshcat()


@pytest.fixture
def page(meshcat):
    client = MeshcatPageClient(meshcat.port())
    yield client
    client.close()


def wait_for(predicate, timeout_s: float = 3.0) -> None:
    """The page's messages arrive on Meshcat's own thread: wait (bounded) until seen."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError("Meshcat did not receive the page's message in time")
        time.sleep(0.01)


class OpenLoop:
    """The browser's operator alone (its intent: target, dead-man, period)."""

    def __init__(self, meshcat, **params):
        builder = DiagramBuilder()
        self.op = builder.AddSystem(
            MO.MeshcatOperator(meshcat=meshcat, params=H.HandInputParams(**params))
        )
        self.simulator = Simulator(builder.Build())
        self.simulator.Initialize()

    def advance(self, dt: float = 0.05) -> None:
        self.simulator.AdvanceTo(self.simulator.get_context().get_time() + dt)

    def out(self, name: str) -> np.ndarray:
        context = self.op.GetMyContextFromRoot(self.simulator.get_context())
        return self.op.GetOutputPort(name).Eval(context).copy()


def test_keyboard_sliders_and_dead_man(meshcat, page):
    rig = OpenLoop(meshcat)
    names = MO.SLIDER_NAMES
    assert set(names.values()) <= set(meshcat.GetSliderNames())
    assert {MO.HAND_BUTTON, MO.CENTRE_BUTTON} <= set(meshcat.GetButtonNames())
    meshcat.SetSliderValue(names["x"], 0.02)
    meshcat.SetSliderValue(names["y"], -0.012)
    meshcat.SetSliderValue(names["z"], 0.032)
    rig.advance()
    np.testing.assert_allclose(rig.out("p_des"), [0.02, -0.012, 0.032], atol=1e-12)
    # The dead-man starts released: hands off, no feedback.
    assert rig.out("hand_on")[0] == 0.0 and rig.out("haptic_on")[0] == 0.0
    assert rig.out("period")[0] == 0.0

    page.click(MO.HAND_BUTTON)
    wait_for(lambda: meshcat.GetButtonClicks(MO.HAND_BUTTON) == 1)
    rig.advance()
    assert rig.out("hand_on")[0] == 1.0 and rig.out("haptic_on")[0] == 1.0
    assert rig.out("period")[0] == 1.0

    # Released: hands off (period 2).
    page.click(MO.HAND_BUTTON)
    wait_for(lambda: meshcat.GetButtonClicks(MO.HAND_BUTTON) == 2)
    rig.advance()
    assert rig.out("hand_on")[0] == 0.0
    assert rig.out("period")[0] == 2.0

    # Centre: the sliders go back to zero.
    page.click(MO.CENTRE_BUTTON)
    wait_for(lambda: meshcat.GetButtonClicks(MO.CENTRE_BUTTON) == 1)
    rig.advance()
    np.testing.assert_array_equal(rig.out("p_des"), 0.0)
    for axis in "xyz":
        assert meshcat.GetSliderValue(names[axis]) == 0.0


def test_slider_values_are_kept_inside_the_workspace(meshcat):
    rig = OpenLoop(meshcat, range_m=0.05, step_m=0.005)
    meshcat.SetSliderValue(MO.SLIDER_NAMES["x"], 0.3)
    meshcat.SetSliderValue(MO.SLIDER_NAMES["z"], -1.0)
    rig.advance()
    np.testing.assert_allclose(rig.out("p_des"), [0.05, 0.0, -0.05], atol=1e-12)


def test_gamepad_sticks_and_held_dead_man(meshcat, page):
    R = 0.08
    rig = OpenLoop(meshcat, input="gamepad", range_m=R)
    assert MO.HAND_BUTTON not in meshcat.GetButtonNames()
    buttons = [0.0] * 16
    buttons[5] = 1.0  # right shoulder held
    # Left stick full up and half left; right stick a little down (inside the dead zone: 0).
    page.gamepad([-0.5, -1.0, 0.3, 0.05], buttons)
    wait_for(lambda: meshcat.GetGamepad().index is not None)
    rig.advance()
    d = 0.1
    expected = [R, R * (0.5 - d) / (1 - d), 0.0]
    np.testing.assert_allclose(rig.out("p_des"), expected, rtol=1e-12)
    assert rig.out("hand_on")[0] == 1.0
    # The sliders mirror the sticks (to their step).
    assert meshcat.GetSliderValue(MO.SLIDER_NAMES["x"]) == pytest.approx(R)
    buttons[5] = 0.0
    page.gamepad([-0.5, -1.0, 0.3, 0.05], buttons)
    wait_for(lambda: meshcat.GetGamepad().button_values[5] == 0.0)
    rig.advance()
    assert rig.out("hand_on")[0] == 0.0


def test_the_handle_follows_the_slider_on_the_simulated_device(meshcat, page):
    """The browser's target and dead-man drive the ``master``'s simulated hand and device:
    with the slave at rest (v_v = 0) the handle settles where the hand's spring balances the
    feedback's, ``p = K_h p_des / (K_h + k_f)``."""
    builder = DiagramBuilder()
    op = builder.AddSystem(MO.MeshcatOperator(meshcat=meshcat))
    master_params = MasterParams()
    master = builder.AddSystem(
        Master(
            operator=OperatorParams(stiffness_N_per_m=K_H, damping_N_s_per_m=B_H),
            device=HapticDeviceParams(),
            master=master_params,
        )
    )
    for port in ("p_des", "hand_on", "haptic_on"):
        builder.Connect(op.GetOutputPort(port), master.GetInputPort(port))
    zero = builder.AddSystem(ConstantVectorSource(np.zeros(3)))
    builder.Connect(zero.get_output_port(), master.GetInputPort("v_v"))
    simulator = Simulator(builder.Build())
    simulator.Initialize()
    meshcat.SetSliderValue(MO.SLIDER_NAMES["x"], 0.04)
    meshcat.SetSliderValue(MO.SLIDER_NAMES["y"], -0.02)
    page.click(MO.HAND_BUTTON)
    wait_for(lambda: meshcat.GetButtonClicks(MO.HAND_BUTTON) == 1)
    simulator.AdvanceTo(2.0)
    context = master.GetMyContextFromRoot(simulator.get_context())
    k_f = master_params.feedback_stiffness_N_per_m
    np.testing.assert_allclose(
        master.GetOutputPort("p_m").Eval(context),
        K_H / (K_H + k_f) * np.array([0.04, -0.02, 0.0]),
        atol=1e-4,
    )
    assert abs(master.GetOutputPort("v_m").Eval(context)).max() < 1e-3
    assert op.GetOutputPort("period").Eval(op.GetMyContextFromRoot(simulator.get_context())) == 1


def test_panel_shows_the_numbers(meshcat):
    builder = DiagramBuilder()
    panel = builder.AddSystem(MP.LivePanel(meshcat=meshcat, max_force_N=12.0))
    status = np.zeros(len(LINK_STATUS_LABELS))
    status[LINK_STATUS_LABELS.index("age_s")] = 0.125
    for port, value in (
        ("f_f", [3.0, 0.0, -4.0]),
        ("tank_energy", [0.75]),
        ("period", [3.0]),
        ("link_status", status),
    ):
        source = builder.AddSystem(ConstantVectorSource(np.asarray(value, float)))
        builder.Connect(source.get_output_port(), panel.GetInputPort(port))
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(0.25)
    assert meshcat.GetSliderValue(MP.FORCE_DISPLAY) == pytest.approx(5.0)
    assert meshcat.GetSliderValue(MP.TANK_DISPLAY) == pytest.approx(0.75)
    assert meshcat.GetSliderValue(MP.PERIOD_DISPLAY) == 3.0
    assert meshcat.GetSliderValue(MP.LINK_DISPLAY) == pytest.approx(0.125)


def test_pure_input_maths():
    assert H.stick(0.05, 0.1) == 0.0
    assert H.stick(1.0, 0.1) == 1.0 and H.stick(-1.5, 0.1) == -1.0
    assert H.stick(math.nan, 0.1) == 0.0
    assert H.stick(0.55, 0.1) == pytest.approx(0.5)
    assert H.toggled(False, 3, 0) and not H.toggled(False, 4, 2)
    periods = [0]
    for hand in (False, True, True, False, True, False, False):
        periods.append(H.next_period(periods[-1], hand))
    assert periods == [0, 0, 1, 1, 2, 3, 4, 4]


@pytest.mark.parametrize(
    "kwargs, pattern",
    [
        ({"input": "joystick"}, r"live.input: got 'joystick'; allowed: one of"),
        ({"step_m": 0.2}, r"live.step_m: got 0.2; allowed: 0 < value <= range_m \(0.08\)"),
        ({"gamepad_deadman_button": -1}, r"gamepad_deadman_button: got -1"),
        ({"gamepad_deadzone": 1.0}, r"gamepad_deadzone: got 1.0"),
    ],
)
def test_bad_input_params(kwargs, pattern):
    with pytest.raises(ConfigError, match=pattern):
        H.HandInputParams(**kwargs).validate()


def test_closing_the_page_lets_go_of_the_handle(meshcat):
    """The dead-man is a toggle: a closed tab must not leave it held."""
    rig = OpenLoop(meshcat)
    page = MeshcatPageClient(meshcat.port())
    page.click(MO.HAND_BUTTON)
    wait_for(lambda: meshcat.GetButtonClicks(MO.HAND_BUTTON) == 1)
    meshcat.SetSliderValue(MO.SLIDER_NAMES["x"], 0.02)
    rig.advance()
    assert rig.out("hand_on")[0] == 1.0 and rig.out("watchdog_trips")[0] == 0.0
    page.close()
    wait_for(lambda: meshcat.GetNumActiveConnections() == 0)
    rig.advance()
    assert rig.out("hand_on")[0] == 0.0 and rig.out("watchdog_trips")[0] == 1.0
    rig.advance()
    assert rig.out("watchdog_trips")[0] == 1.0  # counted once
