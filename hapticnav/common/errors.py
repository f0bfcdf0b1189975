"""Errors and checks for bad input (no Drake import).

Every check names the field (dotted path, as written in the scenario YAML), the bad value and
what is allowed, so that the CLI can print one line and exit with code 2.
"""

from __future__ import annotations

import math
from collections.abc import Sequence


class ConfigError(ValueError):
    """Bad configuration: a scenario field, a CLI argument or a parameter out of range."""


def _fmt(value) -> str:
    return repr(value)


def check_finite(field: str, value) -> None:
    """Raises ConfigError unless ``value`` (a number or a sequence of numbers) is finite."""
    values = value if isinstance(value, Sequence) and not isinstance(value, str) else [value]
    for v in values:
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
            raise ConfigError(f"{field}: got {_fmt(value)}; allowed: finite number(s)")


def check_positive(field: str, value) -> None:
    """Raises ConfigError unless ``value`` is a finite number > 0."""
    check_finite(field, value)
    if not value > 0:
        raise ConfigError(f"{field}: got {_fmt(value)}; allowed: a number > 0")


def check_nonnegative(field: str, value) -> None:
    """Raises ConfigError unless ``value`` is a finite number >= 0."""
    check_finite(field, value)
    if not value >= 0:
        raise ConfigError(f"{field}: got {_fmt(value)}; allowed: a number >= 0")


def check_range(field: str, value, low: float, high: float) -> None:
    """Raises ConfigError unless ``low <= value <= high``."""
    check_finite(field, value)
    if not (low <= value <= high):
        raise ConfigError(f"{field}: got {_fmt(value)}; allowed: {low} <= value <= {high}")


def check_vector(field: str, value, size: int) -> None:
    """Raises ConfigError unless ``value`` is a sequence of ``size`` finite numbers."""
    if not isinstance(value, Sequence) or isinstance(value, str) or len(value) != size:
        raise ConfigError(f"{field}: got {_fmt(value)}; allowed: a list of {size} numbers")
    check_finite(field, list(value))


def check_choice(field: str, value, choices: Sequence[str]) -> None:
    """Raises ConfigError unless ``value`` is one of ``choices``."""
    if value not in choices:
        raise ConfigError(f"{field}: got {_fmt(value)}; allowed: one of {list(choices)}")
