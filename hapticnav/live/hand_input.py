"""A person's hand from a browser: keys, sliders and a gamepad (pure Python, no Drake import).

The maths of the live ``operator`` (:mod:`hapticnav.live.meshcat_operator`): the handle
target from a gamepad's sticks, the dead-man toggled by a button's clicks, and the count of the
paper's periods (odd: hand on, shared control; even: hands off, the field alone acts).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from hapticnav.common.errors import (
    check_choice,
    check_int,
    check_interval,
    check_positive,
    check_range,
    dotted,
)

#: Keyboard map of the handle axes: axis -> (decrement key, increment key), JavaScript codes.
#: x forward (W) / back (S), y left (A) / right (D), z up (R) / down (F).
AXIS_KEYS = {"x": ("KeyS", "KeyW"), "y": ("KeyD", "KeyA"), "z": ("KeyF", "KeyR")}
#: The dead-man (hand on / off) toggle and the centre key.
HAND_KEY = "Space"
CENTRE_KEY = "KeyC"


@dataclass
class HandInputParams:
    """The browser operator's controls."""

    # "keyboard" (sliders stepped by keys, a dead-man toggle) or "gamepad" (sticks, a held
    # button as dead-man).
    input: str = "keyboard"
    # Half-range of the handle sliders and sticks, m (the device's workspace radius).
    range_m: float = 0.08
    # One key press moves the handle target by this much, m.
    step_m: float = 0.004
    # How often the browser's controls are read, Hz.
    poll_rate_hz: float = 50.0
    # Gamepad button held as the dead-man (standard mapping: 4 left, 5 right shoulder).
    gamepad_deadman_button: int = 5
    # Stick deflections below this fraction are zero (sticks left alone are not exactly 0).
    gamepad_deadzone: float = 0.1

    def validate(self, prefix: str = "live") -> None:
        """Raises ``ConfigError`` naming ``prefix.<field>`` for the first bad field."""
        check_choice(dotted(prefix, "input"), self.input, ("keyboard", "gamepad"))
        check_positive(dotted(prefix, "range_m"), self.range_m)
        check_interval(
            dotted(prefix, "step_m"), self.step_m, above=0, at_most=("range_m", self.range_m)
        )
        check_positive(dotted(prefix, "poll_rate_hz"), self.poll_rate_hz)
        check_int(dotted(prefix, "gamepad_deadman_button"), self.gamepad_deadman_button, 0, 31)
        check_range(dotted(prefix, "gamepad_deadzone"), self.gamepad_deadzone, 0.0, 0.9)


def stick(value: float, deadzone: float) -> float:
    """One stick axis in [-1, 1] with a dead zone, rescaled so the output is continuous and
    reaches +-1 at full deflection; a non-finite value reads as 0."""
    if not math.isfinite(value):
        return 0.0
    value = max(-1.0, min(1.0, value))
    magnitude = abs(value)
    if magnitude <= deadzone:
        return 0.0
    return math.copysign((magnitude - deadzone) / (1.0 - deadzone), value)


def gamepad_target(axes: Sequence[float], range_m: float, deadzone: float, out) -> bool:
    """Writes the handle target (m, master frame: x forward, y left, z up) from the standard
    gamepad mapping into ``out``: left stick up = +x, left = +y; right stick up = +z. Returns
    False (``out`` untouched) when the gamepad reports fewer than four axes."""
    if len(axes) < 4:
        return False
    out[0] = -stick(axes[1], deadzone) * range_m
    out[1] = -stick(axes[0], deadzone) * range_m
    out[2] = -stick(axes[3], deadzone) * range_m
    return True


def button_held(button_values: Sequence[float], index: int) -> bool:
    """True while the gamepad button ``index`` is pressed more than half way."""
    return index < len(button_values) and button_values[index] > 0.5


def toggled(state: bool, clicks: int, clicks_seen: int) -> bool:
    """The dead-man after the button was clicked ``clicks - clicks_seen`` more times (each
    click toggles it)."""
    return state ^ bool((clicks - clicks_seen) % 2)


def next_period(period: int, hand_on: bool) -> int:
    """The paper's period number after the hand state ``hand_on``: 0 before the hand first
    holds the handle, then odd while held (shared control) and even while off."""
    held_now = period % 2 == 1
    if hand_on != held_now and (hand_on or period > 0):
        return period + 1
    return period
