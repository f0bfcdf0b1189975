"""The project's YAML: text as plain data in Drake's form, and back (no Drake import).

One reader for scenarios, ``--set`` and ``--param`` values and a run folder's ``scenario.yaml``:
PyYAML's safe loader (its C parser, libyaml, where PyYAML has it) with

- YAML 1.2 numbers: ``1e-3`` is a float (PyYAML's YAML 1.1 wants a dot, ``1.0e-3``; Drake's
  typed reader converts such text in a float field, but a swept value or a run folder's reader
  has no field type to go by);
- a key written twice in one mapping refused, naming both lines;
- a ``!Tag`` mapping read as Drake's ``pydrake.common.yaml.yaml_load_data`` reads it: the
  mapping with one more key, ``_tag: "!Tag"`` (the variant of a union field). The data is what
  Drake's typed reader takes, so ``hapticnav.config.scenario`` hands it over as it is.

:func:`yaml_dump` writes such data back as text, the ``_tag`` of a mapping as its tag and the
keys in their order.
"""

from __future__ import annotations

import re

import yaml

from hapticnav.common.errors import ConfigError

#: The key of a tagged mapping's tag in plain data (Drake's ``yaml_load_data`` convention).
TAG_KEY = "_tag"


class _Loader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):
    """See the module."""


# YAML 1.1 (PyYAML) wants a dot in a float ("1.0e-3"); YAML 1.2 does not ("1e-3").
_Loader.yaml_implicit_resolvers = {
    k: [(tag, rx) for tag, rx in v if tag != "tag:yaml.org,2002:float"]
    for k, v in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
        re.X,
    ),
    list("-+0123456789."),
)


def _construct_mapping(loader, node, deep=False):
    seen = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            line = key_node.start_mark.line + 1
            raise ConfigError(
                f"scenario: key {key!r} written twice in one mapping (line {seen[key]} and "
                f"line {line}); allowed: each key once"
            )
        seen[key] = key_node.start_mark.line + 1
    return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)


def _construct_tagged(loader, tag_suffix, node):
    """``!Name {...}``: the mapping of a union field's variant ``Name``, with ``_tag: "!Name"``
    (as Drake's reader)."""
    if not isinstance(node, yaml.MappingNode):
        raise ConfigError(
            f"scenario: tag !{tag_suffix} (line {node.start_mark.line + 1}); allowed: a tag on "
            "a mapping (- !Box {name: ..., size_m: [...]})"
        )
    data = _construct_mapping(loader, node, deep=True)
    data[TAG_KEY] = f"!{tag_suffix}"
    return data


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
_Loader.add_multi_constructor("!", _construct_tagged)


def yaml_load(text: str):
    """YAML text as Python data (see the module). Raises ``yaml.YAMLError`` for text that is
    not YAML, and ConfigError for a key written twice or a tag on something not a mapping."""
    return yaml.load(text, Loader=_Loader)  # noqa: S506 - a SafeLoader subclass


class _Dumper(yaml.SafeDumper):
    """PyYAML's safe dumper that writes a mapping's ``_tag`` as its tag."""

    def represent_dict(self, data):
        if TAG_KEY in data:
            fields = {k: v for k, v in data.items() if k != TAG_KEY}
            return self.represent_mapping(data[TAG_KEY], fields)
        return super().represent_dict(data)


_Dumper.add_representer(dict, _Dumper.represent_dict)


def yaml_dump(data) -> str:
    """Plain data (dicts, lists, scalars; a mapping's ``_tag`` its tag) as YAML text, keys in
    their order: :func:`yaml_load` reads it back to the same data."""
    return yaml.dump(data, Dumper=_Dumper, sort_keys=False, default_flow_style=None)


__all__ = ["TAG_KEY", "yaml_dump", "yaml_load"]
