"""The live ``operator``: a person's intent from the Meshcat page (keys, sliders or a gamepad)."""

from __future__ import annotations

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.framework import LeafSystem

from hapticnav.live.hand_input import (
    AXIS_KEYS,
    CENTRE_KEY,
    HAND_KEY,
    HandInputParams,
    button_held,
    gamepad_target,
    next_period,
    toggled,
)

#: Labels of the Meshcat controls (the page's control panel).
SLIDER_NAMES = {
    axis: f"{axis} [m] ({keys[1][-1]}+ {keys[0][-1]}-)" for axis, keys in AXIS_KEYS.items()
}
HAND_BUTTON = "hand on/off (Space)"
CENTRE_BUTTON = "centre (C)"


class MeshcatOperator(LeafSystem):
    """A person holding the simulated handle, through the browser: the handle target comes
    from three Meshcat sliders (stepped by keys) or a gamepad's sticks, the dead-man from a
    button. It has the outputs of the scripted ``operator`` (the intent); the ``master`` block
    steps the same passive hand impedance towards ``p_des`` on the simulated device.

    .. pydrake_system::

        name: browser_master
        input_ports: []
        output_ports:
        - p_des
        - hand_on
        - haptic_on
        - period
        - watchdog_trips

    Controls (``params.input``):

    - ``keyboard``: sliders ``x/y/z [m]`` (the handle target) in ``[-range_m, range_m]``,
      each key press one ``step_m``: W/S x forward/back, A/D y left/right, R/F z up/down; the
      button ``hand on/off`` (Space) toggles the dead-man; ``centre`` (C) puts the sliders
      back to 0.
    - ``gamepad`` (``Meshcat.GetGamepad()``, standard mapping): left stick up/left = +x/+y,
      right stick up = +z, full deflection = ``range_m``; the dead-man is held on the button
      ``gamepad_deadman_button``. The sliders mirror the sticks. No gamepad seen yet = hands off.

    The controls are read at ``params.poll_rate_hz`` (50 Hz by default); the outputs are held
    between reads:

    - ``p_des`` (3): the handle target read from the page, m, master frame = W.
    - ``hand_on``, ``haptic_on`` (1 each): 1 while the dead-man is held (the hand pulls the
      handle towards ``p_des``, the feedback is displayed and the master commands a velocity),
      else 0: releasing it is hands off, the paper's periods 2 and 4 where the field alone
      acts.
    - ``period`` (1): 0 before the hand first holds the handle, then odd while held, even
      while off (the paper's periods 1-4 and on).
    - ``watchdog_trips`` (1): how many times the hand was let go because no page was
      connected any more (a closed tab cannot leave the dead-man held); the page must be
      open to hold the handle.

    Args:
        meshcat: the ``Meshcat`` whose page holds the controls (added here; existing
            controls of the same names are replaced).
        params: the controls (:class:`~hapticnav.live.hand_input.HandInputParams`).
    """

    def __init__(
        self,
        *,
        meshcat: Meshcat,
        params: HandInputParams | None = None,
    ):
        super().__init__()
        self.set_name("browser_master")
        params = params if params is not None else HandInputParams()
        self._meshcat = meshcat
        self._params = params
        self._gamepad = params.input == "gamepad"
        self._add_controls()

        self._p_des = self.DeclareDiscreteState(3)
        self._hand = self.DeclareDiscreteState(1)
        self._period = self.DeclareDiscreteState(1)
        # Clicks of the hand and centre buttons already acted upon.
        self._seen = self.DeclareDiscreteState(2)
        self._trips = self.DeclareDiscreteState(1)
        self.DeclareStateOutputPort("p_des", self._p_des)
        self.DeclareStateOutputPort("hand_on", self._hand)
        self.DeclareStateOutputPort("haptic_on", self._hand)
        self.DeclareStateOutputPort("period", self._period)
        self.DeclareStateOutputPort("watchdog_trips", self._trips)
        self.DeclarePeriodicDiscreteUpdateEvent(
            period_sec=1.0 / params.poll_rate_hz, offset_sec=0.0, update=self._poll
        )
        self._target = np.zeros(3)
        self._shown = np.zeros(3)

    # ------------------------------------------------------------------ controls
    def _add_controls(self) -> None:
        m = self._meshcat
        p = self._params
        existing_sliders = set(m.GetSliderNames())
        existing_buttons = set(m.GetButtonNames())
        for axis, (decrement, increment) in AXIS_KEYS.items():
            name = SLIDER_NAMES[axis]
            if name in existing_sliders:
                m.DeleteSlider(name)
            keys = ("", "") if self._gamepad else (decrement, increment)
            m.AddSlider(name, -p.range_m, p.range_m, p.step_m, 0.0, *keys)
        for name in (HAND_BUTTON, CENTRE_BUTTON):
            if name in existing_buttons:
                m.DeleteButton(name)
        if not self._gamepad:
            m.AddButton(HAND_BUTTON, HAND_KEY)
            m.AddButton(CENTRE_BUTTON, CENTRE_KEY)

    @property
    def params(self) -> HandInputParams:
        return self._params

    # ------------------------------------------------------------------ events
    def _poll(self, context, discrete_state):
        m = self._meshcat
        target = self._target
        hand = context.get_discrete_state(self._hand)[0] > 0.5
        if self._gamepad:
            pad = m.GetGamepad()
            hand = False
            if pad.index is not None:
                p = self._params
                if gamepad_target(pad.axes, p.range_m, p.gamepad_deadzone, target):
                    # Mirror the sticks on the sliders (only what moved by half a step).
                    # (What the page shows is display only, so it is kept outside the Context.)
                    shown = self._shown
                    for i, axis in enumerate("xyz"):
                        if abs(target[i] - shown[i]) > 0.5 * p.step_m:
                            shown[i] = m.SetSliderValue(SLIDER_NAMES[axis], target[i])
                hand = button_held(pad.button_values, self._params.gamepad_deadman_button)
        else:
            seen = context.get_discrete_state(self._seen).get_value()
            hand_clicks = m.GetButtonClicks(HAND_BUTTON)
            centre_clicks = m.GetButtonClicks(CENTRE_BUTTON)
            hand = toggled(hand, hand_clicks, int(seen[0]))
            if centre_clicks != int(seen[1]):
                for axis in "xyz":
                    m.SetSliderValue(SLIDER_NAMES[axis], 0.0)
            for i, axis in enumerate("xyz"):
                target[i] = m.GetSliderValue(SLIDER_NAMES[axis])
            seen_out = discrete_state.get_mutable_vector(self._seen)
            seen_out[0] = hand_clicks
            seen_out[1] = centre_clicks
        # The page's watchdog: with no browser connected (tab closed, network gone) nobody
        # holds the handle, whatever the dead-man's last state: hands off, counted.
        was_held = context.get_discrete_state(self._hand)[0] > 0.5
        if hand and m.GetNumActiveConnections() == 0:
            hand = False
        if was_held and not hand and m.GetNumActiveConnections() == 0:
            discrete_state.get_mutable_vector(self._trips)[0] += 1.0
        period = int(context.get_discrete_state(self._period)[0])
        discrete_state.get_mutable_vector(self._p_des).set_value(target)
        discrete_state.get_mutable_vector(self._hand)[0] = 1.0 if hand else 0.0
        discrete_state.get_mutable_vector(self._period)[0] = next_period(period, hand)
