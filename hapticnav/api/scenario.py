"""``load_scenario`` in every form a notebook has a scenario in: a file, a packaged name, YAML
text, a mapping, a :class:`~hapticnav.config.scenario.Scenario`; overrides as ``--set``
strings or as a mapping."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path

from hapticnav.common.errors import ConfigError
from hapticnav.common.yaml12 import yaml_dump
from hapticnav.config import scenario as config
from hapticnav.config.resources import SCENARIOS_DIR, scenario_file
from hapticnav.config.scenario import Scenario


def packaged_scenarios() -> list[str]:
    """The names of the scenarios shipped with the package (``default``, ``live``, ...)."""
    return sorted(p.stem for p in SCENARIOS_DIR.glob("*.yaml"))


def _allowed() -> str:
    names = ", ".join(packaged_scenarios())
    return (
        f"a YAML file, a packaged name ({names}), YAML text, a mapping or a Scenario "
        "(hapticnav.load_scenario)"
    )


def override_strings(overrides) -> list[str]:
    """``overrides`` as ``dotted.field=VALUE`` strings (the CLI's ``--set``): a sequence of such
    strings as they are, or a mapping ``{dotted.field: value}`` with each value written as
    YAML (JSON is YAML: numbers, strings, booleans, lists and mappings)."""
    if overrides is None:
        return []
    if isinstance(overrides, Mapping):
        items = []
        for key, value in overrides.items():
            if not isinstance(key, str) or not key:
                raise ConfigError(f"overrides: got key {key!r}; allowed: a dotted field name")
            try:
                text = json.dumps(value, allow_nan=False)
            except (TypeError, ValueError):
                raise ConfigError(
                    f"overrides[{key!r}]: got {value!r}; allowed: a number, a string, a bool, "
                    "a list or a mapping of those (or a 'field=VALUE' string with YAML tags)"
                ) from None
            items.append(f"{key}={text}")
        return items
    if isinstance(overrides, str) or not isinstance(overrides, Sequence):
        raise ConfigError(
            f"overrides: got {overrides!r}; allowed: a list of 'dotted.field=VALUE' strings "
            "or a mapping {dotted.field: value}"
        )
    for item in overrides:
        if not isinstance(item, str):
            raise ConfigError(
                f"overrides: got item {item!r}; allowed: 'dotted.field=VALUE' strings"
            )
    return list(overrides)


def load_scenario(source=None, overrides=None) -> Scenario:
    """A validated scenario from ``source``, with ``overrides`` on top.

    Args:
        source: one of

            - None or ``"default"``: the packaged ``scenarios/default.yaml`` (the paper's
              experiment); any packaged name: ``"spiral"``, ``"live"``, ``"outdoor"``
              (:func:`packaged_scenarios`);
            - a path (``str`` or ``Path``) to a YAML file: its relative paths resolve against
              the file's folder;
            - YAML text (a string holding a newline or a ``key: value`` pair): relative paths
              resolve against the current folder;
            - a mapping: the same data as the YAML (``{"duration_s": 5, "map_source":
              "ground_truth"}``), on top of the defaults;
            - a :class:`~hapticnav.config.scenario.Scenario` (e.g. to derive one with other
              overrides; the given one is not changed).
        overrides: ``["dotted.field=VALUE", ...]`` as the CLI's ``--set`` (VALUE is YAML), or a
            mapping ``{"dotted.field": value}``; applied in order.

    Raises:
        ConfigError: a one-line message naming the field or the argument, the value and what
            is allowed (an unknown name, a missing file, a wrong field or value).
    """
    sets = override_strings(overrides)
    if source is None:
        return config.load_scenario(overrides=sets)
    if isinstance(source, Scenario):
        return config.load_scenario(data=config.dump_scenario(source), overrides=sets)
    if isinstance(source, Mapping):
        return config.load_scenario(data=yaml_dump(dict(source)), overrides=sets)
    if isinstance(source, Path):
        return config.load_scenario(source, overrides=sets)
    if not isinstance(source, str):
        raise ConfigError(
            f"scenario: got {source!r} ({type(source).__name__}); allowed: {_allowed()}"
        )
    text = source.strip()
    if "\n" in text or text.startswith("{"):
        return config.load_scenario(data=source, overrides=sets)
    if text in packaged_scenarios():
        return config.load_scenario(scenario_file(text), overrides=sets)
    path = Path(text).expanduser()
    if path.exists() or path.suffix in (".yaml", ".yml") or "/" in text:
        return config.load_scenario(path, overrides=sets)
    if ":" in text:
        return config.load_scenario(data=source, overrides=sets)
    raise ConfigError(f"scenario: got {source!r}; allowed: {_allowed()}")
