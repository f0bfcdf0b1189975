"""Scenario loading: defaults, overrides, and every bad-input case with its named error."""

import dataclasses
import subprocess
import sys

import pytest
from pydrake.systems.analysis import ExtractSimulatorConfig, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from hapticnav.common.errors import ConfigError
from hapticnav.config.resources import DEFAULT_SCENARIO
from hapticnav.config.scenario import Box, Cylinder, Scenario, dump_scenario, load_scenario


def test_default_scenario_is_the_paper_room():
    s = load_scenario()
    assert s.room.size_m == [9.0, 7.0, 3.0]
    assert [o.shape for o in s.obstacles] == ["box", "cylinder"]
    assert s.vehicle.mass_kg == 0.75
    assert s.duration_s == 50.0


def test_dump_and_reload_round_trip(tmp_path):
    s = load_scenario(overrides=["low_level_controller.rate_hz=250", "obstacles[1].radius_m=0.35"])
    path = tmp_path / "resolved.yaml"
    path.write_text(dump_scenario(s))
    again = load_scenario(path)
    assert again.low_level_controller.rate_hz == 250.0
    assert again.obstacles[1].radius_m == 0.35
    assert dump_scenario(again) == dump_scenario(s)


def test_overrides_accept_yaml_values():
    s = load_scenario(
        overrides=["vehicle.initial_position_m=[0.5, 1.0, 0.1]", "target.enabled=false"]
    )
    assert s.vehicle.initial_position_m == [0.5, 1.0, 0.1]
    assert s.target.enabled is False


@pytest.mark.parametrize(
    "yaml_text, field, allowed",
    [
        ("duraton_s: 3", "duraton_s", "unknown field"),
        ("vehicle: {mass: 3}", "vehicle.mass", "unknown field"),
        ("duration_s: abc", "duration_s", "a number"),
        ("target: {enabled: 3}", "target.enabled", "true or false"),
        ("obstacles: {name: a}", "obstacles", "a list"),
        ("plant: {multibody: {time_step: 0}}", "plant.multibody.time_step", "> 0"),
        ("low_level_controller: {rate_hz: -5}", "low_level_controller.rate_hz", "> 0"),
        (
            "low_level_controller: {position_integral_time_s: 0.1}",
            "low_level_controller.position_integral_time_s",
            "a number > 0.222 s",
        ),
        (
            "low_level_controller: {position_integral_band_m: -1}",
            "low_level_controller.position_integral_band_m",
            ">= 0",
        ),
        ("vehicle: {mass_kg: 0}", "vehicle.mass_kg", "<= value <="),
        ("vehicle: {inertia_kg_m2: [0.01, 0.01, 0.5]}", "vehicle.inertia_kg_m2", "triangle"),
        ("room: {size_m: [9, 7]}", "room.size_m", "3 numbers"),
        ("vehicle: {model: nowhere.sdf}", "vehicle.model", "an existing file"),
        (
            "obstacles: [{name: a, texture: missing.png}]",
            "obstacles[0].texture",
            "an existing file",
        ),
        (
            "obstacles: [{name: a, position_m: [4.3, 0, 1]}]",
            "obstacles[0].position_m[0]",
            "inside the room",
        ),
        ("obstacles: [!Cone {name: a}]", "obstacles[0]", "one of ['!Box', '!Cylinder']"),
        ("obstacles: [!Box {name: a, radius_m: 1}]", "obstacles[0].radius_m", "unknown field"),
        ("reference_source: joystick", "reference_source", "one of"),
        ("operator: {rate_hz: 1000}", "operator.rate_hz", "haptic_device.rate_hz = 2500.0"),
        ("master: {rate_hz: 1000}", "master.rate_hz", "haptic_device.rate_hz = 2500.0"),
        ("master: {event_rate_hz: 1000}", "master.event_rate_hz", "divided by an integer"),
    ],
)
def test_bad_input_names_field_value_and_allowed(yaml_text, field, allowed):
    with pytest.raises(ConfigError) as info:
        load_scenario(data=yaml_text)
    message = str(info.value)
    assert message.startswith(field + ":"), message
    assert allowed in message, message
    assert "\n" not in message


def test_obstacles_are_a_box_or_a_cylinder_by_their_tag():
    s = load_scenario(
        data="obstacles:\n"
        "  - !Cylinder {name: post, radius_m: 0.2, length_m: 2.0, position_m: [1, 1, 1]}\n"
        "  - {name: crate, size_m: [0.5, 0.5, 1.0], position_m: [-1, 1, 0.5]}\n"
        "  - !Box {name: wall, size_m: [0.2, 2.0, 2.0], position_m: [2, -1, 1]}\n",
        overrides=["obstacles[0].radius_m=0.25"],
    )
    assert [(type(o), o.shape, o.name) for o in s.obstacles] == [
        (Cylinder, "cylinder", "post"),
        (Box, "box", "crate"),  # untagged: the first variant, a box
        (Box, "box", "wall"),
    ]
    assert s.obstacles[0].radius_m == 0.25
    # The resolved scenario writes the tags back and reloads to the same obstacles.
    assert load_scenario(data=dump_scenario(s)).obstacles == s.obstacles


def test_an_old_style_shape_field_says_how_to_write_it_now():
    with pytest.raises(ConfigError) as info:
        load_scenario(data="obstacles: [{name: a, shape: cylinder, radius_m: 0.3}]")
    message = str(info.value)
    assert message.startswith("obstacles[0].shape: got 'cylinder'; allowed: no shape field")
    assert "- !Box {" in message and "- !Cylinder {" in message and "\n" not in message


def test_bad_override_is_refused():
    with pytest.raises(ConfigError, match=r"^plant\.multibody\.time_step: got -1"):
        load_scenario(overrides=["plant.multibody.time_step=-1"])
    with pytest.raises(ConfigError, match=r"index 7"):
        load_scenario(overrides=["obstacles[7].radius_m=1"])
    with pytest.raises(ConfigError, match="dotted.field=VALUE"):
        load_scenario(overrides=["plant.rate_hz"])


def test_cli_bad_input_exits_2_without_traceback(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("plant: {rate_hz: 0}\n")
    for args in (
        [str(bad)],
        ["--set", "vehicle.mass_kg=-1"],
        ["--duration", "-3"],
        [str(tmp_path / "missing.yaml")],
    ):
        proc = subprocess.run(
            [sys.executable, "-m", "hapticnav.cli", "simulate", *args, "--out", str(tmp_path)],
            capture_output=True,
            text=True,
        )
        assert proc.returncode == 2, (args, proc.stderr)
        assert "Traceback" not in proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("hapticnav: error: "), proc.stderr
    # Nothing was simulated into the folder.
    assert not (tmp_path / "logs.npz").exists()


def test_scenario_defaults_dataclass_validates():
    Scenario(base_dir=str(DEFAULT_SCENARIO.parent)).validate()


def test_the_simulator_section_is_drakes_simulator_config_with_its_defaults():
    """The default scenario's simulator section is what Drake's Simulator does by itself (so
    applying it changes nothing); a field of it is checked and named like any other."""
    builder = DiagramBuilder()
    builder.AddSystem(ConstantVectorSource([0.0]))
    drake_default = ExtractSimulatorConfig(Simulator(builder.Build()))
    assert repr(Scenario().simulator) == repr(drake_default)
    s = load_scenario(overrides=["simulator.target_realtime_rate=0.5"])
    assert s.simulator.target_realtime_rate == 0.5
    with pytest.raises(ConfigError, match=r"^simulator\.integration_scheme: got 'rk9'; allowed"):
        load_scenario(overrides=["simulator.integration_scheme=rk9"])
    with pytest.raises(ConfigError, match=r"^simulator\.max_step: unknown field"):
        load_scenario(overrides=["simulator.max_step=0.1"])


def _sections(value, found: set) -> set:
    """Every class of the scenario's sections (and of their sub-sections, obstacles and faults)
    whose own ``validate`` may run, from ``value`` down."""
    items = value if isinstance(value, list) else [value]
    for item in items:
        if dataclasses.is_dataclass(item):
            for cls in type(item).__mro__:
                if "validate" in vars(cls):
                    found.add(cls)
            for f in dataclasses.fields(item):
                _sections(getattr(item, f.name), found)
    return found


@pytest.mark.parametrize(
    "overrides",
    [
        [],  # the camera map: camera, perception, EKF on mocap
        ["odometry.pose_source=visual_odometry", "passivity.strategy=tdpa"],
        [
            "map_source=ground_truth",
            "faults=[{kind: delay_spike, t_start_s: 1, t_end_s: 2, extra_delay_s: 0.05}]",
        ],
    ],
    ids=["default", "visual_odometry_tdpa", "oracle_delay_spike"],
)
def test_each_section_is_validated_once_at_load_and_not_again_when_the_diagram_is_built(
    monkeypatch, overrides
):
    """One validation, at the load: each section's ``validate`` runs once for its dotted path
    (a bad value is refused there, before anything is built), and the blocks and models built
    from the validated sections do not check them again."""
    from hapticnav.diagram.builder import build_diagram

    scenario = load_scenario(overrides=["viewer.record=false", *overrides])
    calls = []
    for cls in _sections(scenario, set()):
        original = vars(cls)["validate"]

        def counted(self, *args, _cls=cls, _original=original, **kwargs):
            calls.append((_cls.__name__, args[0] if args else kwargs.get("prefix")))
            return _original(self, *args, **kwargs)

        monkeypatch.setattr(cls, "validate", counted)
    again = load_scenario(overrides=["viewer.record=false", *overrides])
    assert calls, "the load validates the sections"
    assert len(calls) == len(set(calls)), sorted(c for c in calls if calls.count(c) > 1)
    for name in ("camera", "perception", "perception.occupancy", "odometry", "passivity"):
        assert any(prefix == name for _, prefix in calls), name
    calls.clear()
    build_diagram(again)
    assert calls == [], calls
