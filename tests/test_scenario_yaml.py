"""The scenario's YAML as documented (docs/running.md, Scenarios): parsed once by
``hapticnav.common.yaml12`` into Drake's plain data, walked for the dotted-path messages, read
by Drake's typed reader; YAML 1.2 numbers, tagged obstacles, no key twice, unknown fields
named."""

import dataclasses
import typing

import pytest
from pydrake.common.yaml import yaml_load_data, yaml_load_typed

import hapticnav
from hapticnav.api import packaged_scenarios
from hapticnav.common.errors import ConfigError
from hapticnav.common.yaml12 import yaml_dump, yaml_load
from hapticnav.config.resources import scenario_file
from hapticnav.config.scenario import (
    Box,
    Cylinder,
    Scenario,
    _typed,
    dump_scenario,
    load_scenario,
    parse_overrides,
)

TAGGED = (
    "channel: {delay_s: 1e-3, jitter_s: 2.5E-4}\n"
    "obstacles:\n"
    "  - !Cylinder {name: post, radius_m: 0.2, length_m: 2.0, position_m: [1, 1, 1]}\n"
    "  - {name: crate, size_m: [0.5, 0.5, 1.0], position_m: [-1, 1, 0.5]}\n"
)


def test_a_yaml_1_2_float_is_a_number_in_the_file_and_in_a_value():
    s = load_scenario(data=TAGGED, overrides=["vehicle.mass_kg=8e-1"])
    assert (s.channel.delay_s, s.channel.jitter_s, s.vehicle.mass_kg) == (1e-3, 2.5e-4, 0.8)
    assert parse_overrides(["a=1e-3"]) == [("a", 0.001)]  # a number before any field type
    with pytest.raises(ConfigError, match=r"^random_seed: got 1000\.0; allowed: an integer$"):
        load_scenario(data="random_seed: 1e3")


def test_a_tag_picks_the_obstacle_shape_and_is_refused_where_nothing_has_variants():
    s = load_scenario(data=TAGGED)
    assert [(type(o), o.name) for o in s.obstacles] == [(Cylinder, "post"), (Box, "crate")]
    assert s.obstacles[0].radius_m == 0.2 and s.obstacles[1].size_m == [0.5, 0.5, 1.0]
    # The API's mapping form writes the tag as Drake's plain data does (docs/api.md).
    post = {"_tag": "!Cylinder", "name": "post", "radius_m": 0.2, "length_m": 2.0}
    mapped = hapticnav.load_scenario({"obstacles": [{**post, "position_m": [1, 1, 1]}]})
    assert mapped.obstacles == s.obstacles[:1]
    with pytest.raises(ConfigError, match=r"^room: got tag !Box; allowed: no tag"):
        load_scenario(data="room: !Box {size_m: [9, 7, 3]}")
    with pytest.raises(ConfigError, match=r"^obstacles: got !Box \{'name': 'a'\}; allowed: a list"):
        load_scenario(data="obstacles: !Box {name: a}")


def test_a_key_written_twice_names_both_lines():
    text = "duration_s: 5\nvehicle:\n  mass_kg: 0.7\n  mass_kg: 0.8\n"
    with pytest.raises(ConfigError) as info:
        load_scenario(data=text)
    assert str(info.value) == (
        "scenario: key 'mass_kg' written twice in one mapping (line 3 and line 4); "
        "allowed: each key once"
    )


def test_an_unknown_or_mistyped_nested_field_is_named_by_its_dotted_path():
    with pytest.raises(ConfigError) as info:
        load_scenario(data="perception: {occupancy: {cube_size_mm: 0.1}}")
    message = str(info.value)
    assert message.startswith("perception.occupancy.cube_size_mm: unknown field; allowed: ")
    assert "cube_size_m," in message
    with pytest.raises(ConfigError, match=r"^perception\.occupancy\.cube_size_m: got 'x'; allowed"):
        load_scenario(data="perception: {occupancy: {cube_size_m: x}}")
    with pytest.raises(ConfigError, match=r"^obstacles\[2\]\.radius_m: unknown field"):
        load_scenario(data=TAGGED + "  - !Box {name: a, radius_m: 1}\n")


@pytest.mark.parametrize("name", packaged_scenarios())
def test_the_data_goes_to_drakes_reader_as_yaml_load_typed_reads_the_text(name):
    """:func:`_typed` hands the parsed data to the private function behind Drake's
    ``yaml_load_typed``: the scenario is the one ``yaml_load_typed`` reads from the text."""
    text = scenario_file(name).read_text()
    ours = _typed(yaml_load(text), Scenario())
    drakes = yaml_load_typed(schema=Scenario, data=text, defaults=Scenario())
    assert dump_scenario(ours) == dump_scenario(drakes)


def test_the_plain_data_is_drakes_and_writes_back_to_itself():
    data = yaml_load(TAGGED)
    assert data["obstacles"][0]["_tag"] == "!Cylinder" and "_tag" not in data["obstacles"][1]
    # Drake's reader gives the same data (but for YAML 1.1 numbers: 1e-3 is text there).
    drakes = yaml_load_data(TAGGED.replace("1e-3", "0.001").replace("2.5E-4", "0.00025"))
    assert drakes == yaml_load(TAGGED)
    assert yaml_load(yaml_dump(data)) == data
    assert _typed(data, Scenario()).obstacles == load_scenario(data=yaml_dump(data)).obstacles


def test_every_dataclass_of_the_schema_has_resolved_field_types():
    """Drake's reader reads ``dataclasses.fields(cls)[i].type``; the perception modules use
    ``from __future__ import annotations``, whose string types the scenario resolves."""
    seen, todo = set(), [Scenario]
    while todo:
        tp = todo.pop()
        todo.extend(typing.get_args(tp))
        if dataclasses.is_dataclass(tp) and tp not in seen:
            seen.add(tp)
            for f in dataclasses.fields(tp):
                assert not isinstance(f.type, str), (tp, f.name, f.type)
                todo.append(f.type)
    assert {"PerceptionParams", "OccupancyParams", "CameraParams"} <= {c.__name__ for c in seen}
