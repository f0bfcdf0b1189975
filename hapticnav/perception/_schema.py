"""Helpers that make the perception parameter dataclasses scenario fields (no Drake import).

``pydrake.common.yaml.yaml_load_typed`` / ``yaml_dump_typed`` read each field's type from
``dataclasses.fields(cls)[i].type``. Under ``from __future__ import annotations`` (used by the
perception modules) that is a *string*, which Drake's YAML machinery rejects (an
``AssertionError``). :func:`yaml_schema` replaces the strings by the resolved types.

:func:`validate_dataclass` turns the ``__post_init__`` checks of a parameter dataclass (which
raise ``ValueError`` at construction) into a
:class:`~hapticnav.common.errors.ConfigError` naming the
dotted scenario field: values loaded by ``yaml_load_typed`` are assigned after construction, so
``__post_init__`` never sees them.
"""

from __future__ import annotations

import dataclasses
import re
import typing

from hapticnav.common.errors import ConfigError


def yaml_schema(cls):
    """Class decorator (above ``@dataclass``): resolve string annotations of ``cls``'s fields."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        f.type = hints[f.name]
    return cls


_MESSAGE = re.compile(r"^(?P<name>\w+) must (?:be )?(?P<allowed>.*?)(?:; got .*)?$", re.DOTALL)


def _allowed(message: str) -> str:
    match = _MESSAGE.match(message)
    return match.group("allowed") if match else message


def validate_dataclass(params, prefix: str) -> None:
    """Check every field of a parameter dataclass (recursively) with its own ``__post_init__``.

    Each scalar field is checked alone (the default instance with only that field replaced),
    so the error names it: ``perception.occupancy.cube_size_m: got -1.0; allowed: a finite
    number > 0``. Then the whole instance is rebuilt to catch constraints between fields.

    Raises:
        ConfigError: naming the dotted field, the value and what is allowed.
    """
    cls = type(params)
    default = cls()
    for f in dataclasses.fields(params):
        value = getattr(params, f.name)
        where = f"{prefix}.{f.name}" if prefix else f.name
        if dataclasses.is_dataclass(value):
            validate_dataclass(value, where)
            continue
        try:
            dataclasses.replace(default, **{f.name: value})
        except (ValueError, TypeError) as error:
            raise ConfigError(f"{where}: got {value!r}; allowed: {_allowed(str(error))}") from None
    try:
        dataclasses.replace(params)
    except (ValueError, TypeError) as error:
        raise ConfigError(f"{prefix or cls.__name__}: {error}") from None
