"""The live session's wiring: --input parsing, the master device in the builder, the panel."""

import pytest
from pydrake.geometry import Meshcat

from hapticnav.common.errors import ConfigError
from hapticnav.config.resources import scenario_file
from hapticnav.config.scenario import load_scenario
from hapticnav.diagram.builder import build_diagram
from hapticnav.live.session import LiveInput, _extend, master_device_factory, parse_input


@pytest.mark.parametrize(
    "text, expected",
    [
        ("keyboard", LiveInput("keyboard")),
        ("gamepad", LiveInput("gamepad")),
        ("udp:47000", LiveInput("udp", 47000)),
        ("udp:0", LiveInput("udp", 0)),
        ("lcm", LiveInput("lcm")),
        (
            "lcm:udpm://239.255.76.67:7667?ttl=0",
            LiveInput("lcm", url="udpm://239.255.76.67:7667?ttl=0"),
        ),
    ],
)
def test_parse_input(text, expected):
    assert parse_input(text) == expected
    assert str(parse_input(text)) == text


@pytest.mark.parametrize(
    "text", ["", "mouse", "udp:", "udp:65536", "udp:-1", "udp:12ab", "UDP:1", "lcm:", "LCM"]
)
def test_parse_input_refuses(text):
    with pytest.raises(
        ConfigError,
        match=r"^--input: got .*; allowed: keyboard, gamepad, udp:PORT .* or lcm\[:URL\]",
    ):
        parse_input(text)


@pytest.fixture(scope="module")
def meshcat():
    return Meshcat()


def build(live, meshcat, *overrides):
    scenario = load_scenario(scenario_file("live"), overrides=list(overrides))
    return build_diagram(
        scenario,
        meshcat=meshcat,
        master_device_factory=master_device_factory(live, meshcat=meshcat),
        extend=_extend(meshcat, scenario),
    )


def test_the_browser_master_takes_the_operators_place_with_the_master_side_tank(meshcat):
    built = build(LiveInput("keyboard"), meshcat, "passivity.master_side=true")
    diagram = built.diagram
    for name in ("browser_master", "master", "live_panel"):
        assert diagram.HasSubsystemNamed(name), name
    for name in ("operator", "haptic_device", "master_supervisor", "device_bridge"):
        assert not diagram.HasSubsystemNamed(name), name
    logged = {s.name for s in built.signals}
    # The master's sub-models' signals under their own names: the energy ledger checks the
    # device and the master-side tank.
    assert {"haptic_device.port_powers", "haptic_device.kinetic_energy", "operator.f_h"} <= logged
    assert {"master_supervisor.tank_energy", "master_supervisor.energy_counters"} <= logged
    assert {"browser_master.p_des", "browser_master.period", "browser_master.haptic_on"} <= logged


def test_the_device_bridge_takes_both_places(meshcat):
    built = build(LiveInput("udp", 0), meshcat, "passivity.master_side=false")
    diagram = built.diagram
    assert diagram.HasSubsystemNamed("device_bridge") and diagram.HasSubsystemNamed("live_panel")
    assert not diagram.HasSubsystemNamed("operator")
    assert "device_bridge.link_status" in {s.name for s in built.signals}
    diagram.GetSubsystemByName("device_bridge").close()


def test_a_device_cannot_have_the_master_side_tank(meshcat):
    with pytest.raises(ConfigError, match=r"passivity.master_side: got True; allowed: false"):
        build(LiveInput("udp", 0), meshcat, "passivity.master_side=true")
