"""Errors and checks for bad input (no Drake import).

Every check names the field (dotted path, as written in the scenario YAML), the bad value and
what is allowed, so that the CLI can print one line and exit with code 2. Each scenario section
(a dataclass) owns a ``validate(prefix)`` method built on these checks, ``prefix`` being the
section's dotted path (:func:`dotted` joins it to a field's name). A section's values are
checked once, where it is built from outside values: by the scenario's load for every section,
or by whoever builds one in Python (``params.validate()``); what is built from checked params
does not check them again. A function's scalar arguments are checked with the same helpers;
its array arguments with :mod:`hapticnav.common.arrays`.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Sequence


class ConfigError(ValueError):
    """Bad configuration: a scenario field, a CLI argument or a parameter out of range."""


def one_line(error: BaseException) -> str:
    """``Type: message`` of ``error`` in one line, with its cause: a message of several lines
    (a worker's failure carries the traceback of the exception in the worker, e.g.
    ``the perception worker failed:`` then the traceback, then ``ValueError: ...``) keeps its
    first line and, after a traceback, the exception's own lines (from the first line after
    the traceback's indented frames on)."""
    lines = [line.rstrip() for line in str(error).splitlines() if line.strip()]
    text = lines[0] if lines else ""
    marker = "Traceback (most recent call last):"
    if marker in lines:
        start = lines.index(marker) + 1
        while start < len(lines) and lines[start].startswith(" "):
            start += 1
        text = " ".join([text, *(line.strip() for line in lines[start:])])
    return f"{type(error).__name__}: {text}" if text else type(error).__name__


def dotted(prefix: str, name: str) -> str:
    """The dotted path of field ``name`` in the section at ``prefix`` (``name`` alone at top)."""
    return f"{prefix}.{name}" if prefix else name


def _fmt(value) -> str:
    return repr(value)


def fail(field: str, value, allowed: str):
    """Raises the one-line ConfigError ``field: got value; allowed: allowed``."""
    raise ConfigError(f"{field}: got {_fmt(value)}; allowed: {allowed}")


def check(ok: bool, field: str, value, allowed: str) -> None:
    """Raises ConfigError (:func:`fail`) unless ``ok``: for a constraint no helper below states."""
    if not ok:
        fail(field, value, allowed)


def _is_number(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def check_finite(field: str, value) -> None:
    """Raises ConfigError unless ``value`` (a number or a sequence of numbers) is finite."""
    values = value if isinstance(value, Sequence) and not isinstance(value, str) else [value]
    for v in values:
        if not _is_number(v) or not math.isfinite(v):
            fail(field, value, "finite number(s)")


def check_positive(field: str, value) -> None:
    """Raises ConfigError unless ``value`` is a finite number > 0."""
    check_finite(field, value)
    check(value > 0, field, value, "a number > 0")


def check_nonnegative(field: str, value) -> None:
    """Raises ConfigError unless ``value`` is a finite number >= 0."""
    check_finite(field, value)
    check(value >= 0, field, value, "a number >= 0")


def check_range(field: str, value, low: float, high: float) -> None:
    """Raises ConfigError unless ``low <= value <= high``."""
    check_finite(field, value)
    check(low <= value <= high, field, value, f"{low} <= value <= {high}")


def _bound(bound) -> tuple[float, str]:
    """``(number, text)`` of a bound given as a number or as ``(name, number)``."""
    name, number = bound if isinstance(bound, tuple) else ("", bound)
    text = f"{number:g}" if isinstance(number, float) else f"{number}"
    return number, f"{name} ({text})" if name else text


def check_interval(
    field: str,
    value,
    *,
    above=None,
    at_least=None,
    below=None,
    at_most=None,
    inf: bool = False,
    note: str = "",
) -> None:
    """Raises ConfigError unless ``value`` is a number within the bounds given.

    Each bound is a number or ``(name, number)`` (another field: the message names it).
    ``above``/``below`` are strict, ``at_least``/``at_most`` inclusive; ``inf``: an infinite
    value is allowed (within the bounds); ``note`` is added to the message in parentheses.
    Example: ``check_interval("camera.rate_hz", 120.0, above=0, at_most=87)`` raises
    ``camera.rate_hz: got 120.0; allowed: 0 < value <= 87``.
    """
    low = above if above is not None else at_least
    high = below if below is not None else at_most
    low_value, low_text = _bound(low) if low is not None else (-math.inf, "")
    high_value, high_text = _bound(high) if high is not None else (math.inf, "")
    ok = _is_number(value) and not math.isnan(value) and (inf or math.isfinite(value))
    if ok:
        ok = (value > low_value if above is not None else value >= low_value) and (
            value < high_value if below is not None else value <= high_value
        )
    if not ok:
        left = f"{low_text} {'<' if above is not None else '<='} " if low is not None else ""
        right = f" {'<' if below is not None else '<='} {high_text}" if high is not None else ""
        allowed = f"{left}value{right}" if (left or right) else "a number"
        if inf:
            allowed += " (inf allowed)"
        if note:
            allowed += f" ({note})"
        fail(field, value, allowed)


def check_int(field: str, value, low: int | None = None, high: int | None = None) -> None:
    """Raises ConfigError unless ``value`` is an integer (not a bool) in ``[low, high]``."""
    if low is not None and high is not None:
        allowed = f"an integer, {low} <= value <= {high}"
    elif low is not None:
        allowed = f"an integer >= {low}"
    elif high is not None:
        allowed = f"an integer <= {high}"
    else:
        allowed = "an integer"
    ok = isinstance(value, numbers.Integral) and not isinstance(value, bool)
    check(
        ok and (low is None or value >= low) and (high is None or value <= high),
        field,
        value,
        allowed,
    )


def check_bool(field: str, value) -> None:
    """Raises ConfigError unless ``value`` is ``True`` or ``False``."""
    check(isinstance(value, bool), field, value, "true or false")


def check_vector(field: str, value, size: int) -> None:
    """Raises ConfigError unless ``value`` is a sequence of ``size`` finite numbers."""
    if not isinstance(value, Sequence) or isinstance(value, str) or len(value) != size:
        fail(field, value, f"a list of {size} numbers")
    check_finite(field, list(value))


def check_positive_vector(field: str, value, size: int) -> None:
    """Raises ConfigError unless ``value`` is a list of ``size`` numbers, each > 0 (each named
    ``field[i]``)."""
    check_vector(field, value, size)
    for i, v in enumerate(value):
        check_positive(f"{field}[{i}]", v)


def check_choice(field: str, value, choices: Sequence[str]) -> None:
    """Raises ConfigError unless ``value`` is one of ``choices``."""
    check(value in choices, field, value, f"one of {list(choices)}")


def check_fields(check_one: Callable, prefix: str, section, names: Sequence[str], *args) -> None:
    """Applies ``check_one(dotted(prefix, name), section.name, *args)`` to each of ``names``:
    the same rule for several fields of one section."""
    for name in names:
        check_one(dotted(prefix, name), getattr(section, name), *args)
