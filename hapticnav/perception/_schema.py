"""Make the perception parameter dataclasses scenario fields (no Drake import).

``pydrake.common.yaml.yaml_load_typed`` / ``yaml_dump_typed`` read each field's type from
``dataclasses.fields(cls)[i].type``. Under ``from __future__ import annotations`` (used by the
perception modules) that is a *string*, which Drake's YAML machinery rejects (an
``AssertionError``). :func:`yaml_schema` replaces the strings by the resolved types.
"""

from __future__ import annotations

import dataclasses
import typing


def yaml_schema(cls):
    """Class decorator (above ``@dataclass``): resolve string annotations of ``cls``'s fields."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        f.type = hints[f.name]
    return cls
