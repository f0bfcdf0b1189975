"""Small cases of input, each refused in one line with exit code 2 (or accepted when valid):
YAML 1.2 numbers, duplicate keys, starts outside the room, unreadable files, a binary scenario,
unusable run folders, a target picture without texture, a plant slower than its controller; an
empty scenario is the default."""

import argparse
import os

import cv2
import numpy as np
import pytest

from hapticnav.cli import main
from hapticnav.cli._common import load
from hapticnav.common.errors import ConfigError
from hapticnav.config.resources import DEFAULT_SCENARIO
from hapticnav.config.scenario import Scenario, dump_scenario, load_scenario


def _refused(capsys, argv, *needles):
    """``hapticnav ARGV`` exits 2 with one line on stderr holding every needle."""
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


def _resolved(scenario) -> str:
    scenario.base_dir = ""
    return dump_scenario(scenario)


# ------------------------------------------------------------------ accepted
def test_scientific_notation_is_a_number(tmp_path):
    assert load_scenario(overrides=["channel.delay_s=1e-3"]).channel.delay_s == 1e-3
    f = tmp_path / "s.yaml"
    f.write_text("channel:\n  delay_s: 1e-3\n  jitter_s: 2.5E-4\n")
    sc = load_scenario(f)
    assert (sc.channel.delay_s, sc.channel.jitter_s) == (1e-3, 2.5e-4)
    args = argparse.Namespace(scenario=None, set=[], duration=0.00001, no_record=False)
    assert load(args).duration_s == 1e-5


def test_an_empty_mapping_is_the_default_scenario(tmp_path):
    empty = tmp_path / "defaults.yaml"
    empty.write_text("# every default\n{}\n")
    assert _resolved(load_scenario(empty)) == _resolved(load_scenario(DEFAULT_SCENARIO))
    # ... because the dataclass defaults are the paper's experiment.
    assert _resolved(Scenario()) == _resolved(load_scenario(DEFAULT_SCENARIO))
    assert Scenario().map_source == "perception"
    assert [o.name for o in Scenario().obstacles] == ["box_obstacle", "cylinder"]


# ------------------------------------------------------------------ refused
@pytest.mark.parametrize("text", ["", "\n\n", "# a scenario\n# nothing yet\n", "---\n"])
def test_an_empty_scenario_file_is_refused(tmp_path, capsys, text):
    """An empty file (or comments only) is a mistake more often than a wish for the defaults
    (``{}`` says that); it is not run on the defaults without a word."""
    f = tmp_path / "empty.yaml"
    f.write_text(text)
    line = _refused(capsys, ["simulate", str(f)], "scenario: got an empty scenario file", "{}")
    assert str(f) in line
    with pytest.raises(ConfigError, match=r"^scenario: got an empty YAML text"):
        load_scenario(data="")


@pytest.mark.parametrize(
    "text, needle",
    [
        ("duration_s: 5\nduration_s: 6\n", "'duration_s' written twice"),
        ("channel:\n  delay_s: 0\n  delay_s: 0.1\n", "'delay_s' written twice"),
    ],
)
def test_duplicate_keys_are_refused(tmp_path, capsys, text, needle):
    f = tmp_path / "dup.yaml"
    f.write_text(text)
    _refused(capsys, ["simulate", str(f)], needle)


@pytest.mark.parametrize(
    "position, bound",
    [("[-3.5, 0, -2]", "0 <= value"), ("[-3.5, 0, 3.5]", "<= 2.9")],
)
def test_a_start_under_the_floor_or_above_the_ceiling_names_the_start(capsys, position, bound):
    line = _refused(
        capsys,
        ["simulate", "--set", f"vehicle.initial_position_m={position}"],
        "vehicle.initial_position_m[2]",
        bound,
    )
    assert "spiral_length_m" not in line
    # The scripted spiral too: the error names the position, not the spiral's length.
    spiral = str(DEFAULT_SCENARIO.parent / "spiral.yaml")
    _refused(
        capsys,
        ["simulate", spiral, "--set", f"vehicle.initial_position_m={position}"],
        "vehicle.initial_position_m[2]",
    )


def test_an_unreadable_texture_is_refused_at_validation(tmp_path, capsys):
    bad = tmp_path / "wall.png"
    bad.write_text("not a PNG at all")
    _refused(capsys, ["simulate", "--set", f"room.wall_texture={bad}"], "room.wall_texture", "PNG")
    _refused(
        capsys, ["simulate", "--set", f"obstacles[0].texture={bad}"], "obstacles[0].texture", "PNG"
    )


def test_a_non_image_target_is_refused(tmp_path, capsys):
    bad = tmp_path / "target.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n" + b"\x00" * 4)  # a PNG signature and nothing else
    _refused(capsys, ["simulate", "--set", f"target.image={bad}"], "target.image", "PNG")


def test_a_target_picture_without_texture_is_refused_before_the_run(tmp_path, capsys):
    # A smooth picture (a gradient: no corner anywhere) gives the target detector nothing to
    # identify it by; the run is refused with the field, not failed at its first frame.
    plain = tmp_path / "plain.png"
    gradient = np.tile(np.linspace(60, 200, 256).astype(np.uint8), (256, 1))
    cv2.imwrite(str(plain), cv2.merge([gradient] * 3))
    out = tmp_path / "run"
    line = _refused(
        capsys,
        ["simulate", "--set", f"target.image={plain}", "--out", str(out), "--no-record"],
        "target.image",
        "keypoints",
    )
    assert "0 keypoints found" in line
    assert not (out / "metrics.json").exists()  # refused before the simulation started


@pytest.mark.parametrize(
    "content, needle",
    [
        ("this is not XML", "SDFormat"),
        ("<robot name='r'><link name='base_link'/></robot>", "<robot>"),
        ("<sdf version='1.9'></sdf>", "<model>"),
    ],
)
def test_a_non_sdf_model_file_is_refused(tmp_path, capsys, content, needle):
    model = tmp_path / "model.sdf"
    model.write_text(content)
    _refused(capsys, ["simulate", "--set", f"vehicle.model={model}"], "vehicle.model", needle)


def test_a_binary_scenario_file_is_refused(tmp_path, capsys):
    f = tmp_path / "scenario.yaml"
    f.write_bytes(bytes(range(256)) * 4)
    _refused(capsys, ["simulate", str(f)], "scenario", "binary")
    f.write_bytes(b"duration_s: 5\x00\x00\n")  # valid UTF-8, with NUL bytes
    _refused(capsys, ["simulate", str(f)], "scenario", "binary")


def test_unusable_run_folders_are_refused(tmp_path, capsys):
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    _refused(capsys, ["simulate", "--out", str(a_file)], "--out", "this is a file")
    _refused(capsys, ["simulate", "--out", str(a_file / "run")], "--out", "can be created")
    if os.path.isdir("/proc"):  # even as root, /proc takes no new folder
        _refused(capsys, ["simulate", "--out", "/proc/x"], "--out", "/proc/x")
    used = tmp_path / "used"
    used.mkdir()
    (used / "energy.json").write_text("{}")  # without the marker of a run folder
    _refused(capsys, ["simulate", "--out", str(used)], "--out", "energy.json", "not a run folder")
    _refused(capsys, ["simulate", "--out", str(used), "--overwrite"], "energy.json")
    assert (used / "energy.json").is_file()  # nothing touched


def test_a_plant_slower_than_its_controller_is_refused(capsys):
    _refused(
        capsys,
        ["simulate", "--set", "plant.multibody.time_step=0.1"],
        "plant.multibody.time_step",
        "low_level_controller.rate_hz",
        "at least as fast",
    )
    # The IMU samples the plant too.
    with pytest.raises(ConfigError, match="imu.rate_hz"):
        load_scenario(overrides=["plant.multibody.time_step=0.0016", "imu.rate_hz=1000"])
    plant = load_scenario(overrides=["plant.multibody.time_step=0.002"]).plant
    assert plant.rate_hz == pytest.approx(500.0)


def test_the_plant_config_is_drakes_and_checked():
    """``plant.multibody`` is Drake's MultibodyPlantConfig: what AddMultibodyPlant is given;
    a contact model or solver Drake (or our geometry) does not offer is refused by name."""
    plant = load_scenario().plant.multibody
    assert (plant.time_step, plant.contact_model, plant.discrete_contact_approximation) == (
        0.001,
        "point",
        "sap",
    )
    with pytest.raises(ConfigError, match=r"^plant\.multibody\.contact_model: got 'hydro'"):
        load_scenario(overrides=["plant.multibody.contact_model=hydro"])
    with pytest.raises(ConfigError, match=r"discrete_contact_approximation: got 'fast'"):
        load_scenario(overrides=["plant.multibody.discrete_contact_approximation=fast"])
    with pytest.raises(ConfigError, match=r"^plant\.rate_hz: unknown field"):
        load_scenario(overrides=["plant.rate_hz=500"])


@pytest.mark.parametrize(
    "fault, needle",
    [
        ("{kind: smoke, t_start_s: 1, t_end_s: 2}", "faults[0].kind"),
        ("{kind: pose_dropout, t_start_s: 2, t_end_s: 1}", "faults[0].t_end_s"),
        ("{kind: delay_spike, t_start_s: 1, t_end_s: 2}", "faults[0].extra_delay_s"),
        ("{kind: imu_bias_step, t_start_s: 1, t_end_s: 2}", "faults[0].accel_bias_m_per_s2"),
        ("{kind: pose_dropout, t_start_s: 1, t_end_s: 2, colour: red}", "faults[0].colour"),
        ("{kind: delay_spike, t_start_s: 1, t_end_s: 2, extra_delay_s: .nan}", "extra_delay_s"),
    ],
)
def test_bad_faults_are_refused(capsys, fault, needle):
    _refused(capsys, ["simulate", "--set", f"faults=[{fault}]"], needle)


def test_a_fault_without_a_kind_is_refused_naming_the_kinds(capsys, tmp_path):
    """No kind is not a camera_blackout."""
    kinds = ["camera_blackout", "pose_dropout", "delay_spike", "operator_release"]
    fault = "faults=[{t_start_s: 1, t_end_s: 2}]"
    _refused(capsys, ["simulate", "--set", fault], "faults[0].kind: missing", *kinds)
    f = tmp_path / "s.yaml"
    f.write_text("faults:\n  - {kind: pose_dropout, t_start_s: 1, t_end_s: 2}\n"
                 "  - {t_start_s: 3, t_end_s: 4}\n")  # fmt: skip
    _refused(capsys, ["simulate", str(f)], "faults[1].kind: missing", *kinds)


@pytest.mark.parametrize(
    "fault, field, allowed",
    [
        ("{kind: pose_dropout, t_start_s: 1, t_end_s: 2, extra_delay_s: 0.3}",
         "faults[0].extra_delay_s: got 0.3", "its fields: kind, t_start_s, t_end_s)"),
        ("{kind: delay_spike, t_start_s: 1, t_end_s: 2, extra_delay_s: 0.3,"
         " gyro_bias_rad_per_s: [0, 0, 1]}",
         "faults[0].gyro_bias_rad_per_s", "t_end_s, extra_delay_s)"),
        ("{kind: imu_bias_step, t_start_s: 1, t_end_s: 2, accel_bias_m_per_s2: [1, 0, 0],"
         " extra_delay_s: 0.0}",
         "faults[0].extra_delay_s: got 0.0", "accel_bias_m_per_s2, gyro_bias_rad_per_s)"),
    ],
)  # fmt: skip
def test_a_field_of_another_kind_is_refused(capsys, fault, field, allowed):
    """A field the fault's kind does not read is refused (naming the kind's own fields), even
    at the value that would do nothing."""
    kind = fault.split(",")[0].split(": ")[1]
    _refused(capsys, ["simulate", "--set", f"faults=[{fault}]"], field, f"not on a {kind}", allowed)


def test_a_fault_is_edited_in_place_by_an_override():
    """``--set faults[0].FIELD=...`` re-reads the resolved list: the other kinds' fields are
    not in it (unset), so the edit is checked like the file."""
    base = "faults=[{kind: delay_spike, t_start_s: 1, t_end_s: 2, extra_delay_s: 0.2}]"
    scenario = load_scenario(overrides=[base, "faults[0].extra_delay_s=0.4"])
    assert scenario.faults[0].extra_delay_s == 0.4
    assert scenario.faults[0].accel_bias_m_per_s2 is None
    refused = r"^faults\[0\]\.accel_bias_m_per_s2: got \[1\.0, 0\.0, 0\.0\]; allowed: not on a"
    with pytest.raises(ConfigError, match=refused):
        load_scenario(overrides=[base, "faults[0].accel_bias_m_per_s2=[1, 0, 0]"])
    # An imu_bias_step may give one bias; the other is zero (and listed so in metrics.json).
    one = "faults=[{kind: imu_bias_step, t_start_s: 1, t_end_s: 2, gyro_bias_rad_per_s: [0, 0, 1]}]"
    fault = load_scenario(overrides=[one]).faults[0]
    assert fault.biases() == [0, 0, 0, 0, 0, 1]
    assert fault.as_dict()["accel_bias_m_per_s2"] == [0.0, 0.0, 0.0]


@pytest.mark.parametrize(
    "extra, channel, bound",
    [
        ("1.0e9", [], "value <= 100 s"),
        ("100.5", [], "value <= 100 s"),
        ("45", ["channel.rate_hz=2500", "channel.delay_s=0.05"], "value <= 39.95 s"),
    ],
)
def test_a_delay_spike_beyond_the_channel_buffer_is_refused(capsys, extra, channel, bound):
    """A spike is buffered packet by packet (one slot per period of latency): 1e9 s would be
    65 TiB. The bound is the channel's MAX_LATENCY_PERIODS, named in the error."""
    fault = f"faults=[{{kind: delay_spike, t_start_s: 1, t_end_s: 2, extra_delay_s: {extra}}}]"
    argv = ["simulate", "--set", "map_source=ground_truth", "--set", fault]
    for item in channel:
        argv += ["--set", item]
    _refused(capsys, argv, "faults[0].extra_delay_s", bound, "MAX_LATENCY_PERIODS = 100000")
    # The bound itself is accepted (the buffer then holds 1e5 periods).
    ok = fault.replace(extra, "99.0")
    assert load_scenario(overrides=[ok, "map_source=ground_truth"]).faults[0].extra_delay_s == 99


def test_a_fault_on_a_block_the_scenario_lacks_is_refused(capsys):
    fault = "faults=[{kind: camera_blackout, t_start_s: 1, t_end_s: 2}]"
    _refused(
        capsys,
        ["simulate", "--set", "map_source=ground_truth", "--set", fault],
        "faults[0].kind",
        "a camera",
    )
    overlap = (
        "faults=[{kind: pose_dropout, t_start_s: 1, t_end_s: 3},"
        " {kind: pose_dropout, t_start_s: 2, t_end_s: 4}]"
    )
    _refused(capsys, ["simulate", "--set", overlap], "faults[1].t_start_s", "overlap")


# ------------------------------------------------------------------ nothing replaced unasked
G = ["--quiet", "--no-record", "--set", "map_source=ground_truth", "--set", "logging.plots=false"]


def _simulate(out, *extra) -> list[str]:
    return ["simulate", *G, "--out", str(out), "--duration", "0.2", *extra]


def test_overwrite_never_removes_a_file_no_run_wrote(tmp_path, capsys, monkeypatch):
    project = tmp_path / "proj"
    project.mkdir()
    (project / "thesis.tex").write_text("years of work")
    (project / "figures").mkdir()
    line = _refused(capsys, _simulate(project, "--overwrite"), "thesis.tex", "figures/")
    assert "not a run folder" in line and "nothing in it is replaced" in line
    # Without the flag the refusal does not steer to it (nor call the files another run's).
    line = _refused(capsys, _simulate(project), "thesis.tex")
    assert "--overwrite" not in line and "another run" not in line
    # --out . inside the project: the same.
    monkeypatch.chdir(project)
    _refused(capsys, _simulate(".", "--overwrite"), "thesis.tex")
    assert (project / "thesis.tex").read_text() == "years of work"
    assert sorted(p.name for p in project.iterdir()) == ["figures", "thesis.tex"]


def test_overwrite_replaces_only_an_earlier_run(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(_simulate(out)) == 0, capsys.readouterr().err
    (out / "energy.json").write_text("{}")  # the energy report's: a file runs write here
    line = _refused(capsys, _simulate(out), "an earlier run", "--overwrite")
    assert main(_simulate(out, "--overwrite")) == 0, capsys.readouterr().err
    assert not (out / "energy.json").exists()
    # A file the user put into the run folder: refused by name, nothing removed.
    (out / "notes.txt").write_text("mine")
    before = sorted(p.name for p in out.iterdir())
    line = _refused(capsys, _simulate(out, "--overwrite"), "notes.txt", "which no run wrote")
    assert "metrics.json" not in line
    assert sorted(p.name for p in out.iterdir()) == before


def test_overwrite_replaces_a_runs_camera_images_and_exports_only(tmp_path):
    from hapticnav.simulation.folder import prepare_run_folder

    out = prepare_run_folder(tmp_path / "run")
    (out / "metrics.json").write_text("{}")
    (out / "run.mcap").write_bytes(b"mcap")  # hapticnav export's default output
    (out / "camera").mkdir()  # logging.camera_images
    (out / "camera" / "000000033333333.jpg").write_bytes(b"jpeg")
    prepare_run_folder(out, overwrite=True)
    assert sorted(p.name for p in out.iterdir()) == [".hapticnav-run.json"]
    # A file of the user in camera/ makes it foreign: refused by name, nothing removed.
    (out / "camera").mkdir()
    (out / "camera" / "000000033333333.jpg").write_bytes(b"jpeg")
    (out / "camera" / "notes.txt").write_text("mine")
    with pytest.raises(ConfigError, match="camera/"):
        prepare_run_folder(out, overwrite=True)
    assert sorted(p.name for p in (out / "camera").iterdir()) == [
        "000000033333333.jpg",
        "notes.txt",
    ]


def test_every_file_a_run_writes_is_in_its_marker(tmp_path, capsys):
    """The marker names the files that --overwrite may replace: a run with its plots, its
    recording and the energy report writes none beside them."""
    from hapticnav.simulation.folder import MARKER, marker_files

    out = tmp_path / "run"
    argv = ["simulate", "--quiet", "--set", "map_source=ground_truth", "--out", str(out)]
    assert main([*argv, "--duration", "0.5"]) == 0, capsys.readouterr().err
    assert main(["energy", str(out)]) in (0, 3), capsys.readouterr().err
    written = {p.name for p in out.iterdir()} - {MARKER}
    assert {"meshcat.html", "forcefield.png", "energy.json", "energy_flows.png"} <= written
    assert written <= marker_files(out)


def test_teleop_refuses_a_used_run_folder(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(_simulate(out)) == 0, capsys.readouterr().err
    metrics = (out / "metrics.json").read_text()
    argv = ["teleop", "--input", "udp:0", "--duration", "1", "--out", str(out), *G[2:]]
    _refused(capsys, argv, "--out", "an earlier run", "--overwrite")
    assert (out / "metrics.json").read_text() == metrics
    (out / "notes.txt").write_text("mine")
    _refused(capsys, [*argv, "--overwrite"], "notes.txt")
    assert (out / "notes.txt").read_text() == "mine"


def test_scenario_generate_never_replaces_a_file_it_did_not_write(tmp_path, capsys):
    mine = tmp_path / "mine.yaml"
    mine.write_text("duration_s: 5\n")
    gen = ["scenario", "generate", "--seed", "1", "--out", str(mine)]
    _refused(capsys, gen, "--out", "mine.yaml", "--overwrite")
    _refused(capsys, [*gen, "--overwrite"], "--out", "nothing is replaced")
    assert mine.read_text() == "duration_s: 5\n"
    assert not (tmp_path / "mine_textures").exists()
    # Its own file: refused without the flag, replaced with it.
    room = tmp_path / "room.yaml"
    gen = ["scenario", "generate", "--seed", "1", "--out", str(room)]
    assert main(gen) == 0, capsys.readouterr().err
    first = room.read_text()
    _refused(capsys, gen, "--out", "--overwrite")
    assert main(["scenario", "generate", "--seed", "2", "--out", str(room), "--overwrite"]) == 0
    capsys.readouterr()
    assert room.read_text() != first
    # A texture folder holding files of the user: no copy replaces them.
    other = tmp_path / "other.yaml"
    (tmp_path / "other_textures").mkdir()
    for p in (tmp_path / "room_textures").iterdir():
        (tmp_path / "other_textures" / p.name).write_bytes(b"my picture")
    gen = ["scenario", "generate", "--seed", "2", "--out", str(other), "--overwrite"]
    _refused(capsys, gen, "other_textures", "nothing is replaced")
    assert not other.exists()
    assert {p.read_bytes() for p in (tmp_path / "other_textures").iterdir()} == {b"my picture"}


# ------------------------------------------------------------------ bad output paths
def test_bad_output_paths_are_one_line(tmp_path, capsys):
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    for out, needle in ((a_file, "this is a file"), (a_file / "sub", "Not a directory")):
        _refused(capsys, ["diagram", "--out", str(out)], "--out", str(out), needle)
        _refused(capsys, ["sweep", "--param", "channel.delay_s=0,0.1", "--out", str(out)],
                 "--out", str(out))  # fmt: skip
    _refused(capsys, ["scenario", "generate", "--seed", "1", "--out", str(a_file / "r.yaml")],
             "--out", "is a file")  # fmt: skip
    if os.path.isdir("/proc"):  # even as root, /proc takes no new folder or file
        _refused(capsys, ["diagram", "--out", "/proc/x"], "--out", "/proc/x")
        _refused(capsys, ["scenario", "generate", "--seed", "1", "--out", "/proc/r.yaml"],
                 "--out", "/proc/r.yaml")  # fmt: skip
    assert a_file.read_text() == "x"


def test_a_sweep_never_replaces_a_file_no_sweep_wrote(tmp_path, capsys):
    from hapticnav.simulation.sweep import prepare_sweep_folder

    argv = ["sweep", "--param", "channel.delay_s=0,0.1", "--duration", "0.1", "--out"]
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "sweep.csv").write_text("my table")  # a sweep's name, but no sweep's grid
    (mine / "thesis.tex").write_text("my thesis")
    _refused(capsys, [*argv, str(mine)], "sweep.csv", "no sweep wrote", "nothing in it")
    assert (mine / "sweep.csv").read_text() == "my table"
    assert sorted(p.name for p in mine.iterdir()) == ["sweep.csv", "thesis.tex"]
    # A folder holding none of a sweep's names takes a sweep beside its files.
    project = tmp_path / "project"
    project.mkdir()
    (project / "thesis.tex").write_text("my thesis")
    assert prepare_sweep_folder(project) == project
    # An earlier sweep's folder is resumed.
    earlier = tmp_path / "earlier"
    (earlier / "points").mkdir(parents=True)
    (earlier / "sweep.json").write_text('{"points": []}\n')
    (earlier / "sweep.csv").write_text("a,b\n")
    assert prepare_sweep_folder(earlier) == earlier


def test_a_sweep_value_given_twice_is_refused(tmp_path, capsys):
    out = tmp_path / "sweep"
    argv = ["sweep", "--out", str(out), "--duration", "0.1"]
    _refused(capsys, [*argv, "--param", "channel.delay_s=0,0,0.1"], "channel.delay_s", "0 twice")
    _refused(capsys, [*argv, "--param", "channel.delay_s=0,0.0"], "channel.delay_s", "0.0")
    lists = "passivity.enabled+channel.delay_s=[true,0],[true,0.0]"
    _refused(capsys, [*argv, "--param", lists], "passivity.enabled+channel.delay_s")
    scenario = tmp_path / "a.yaml"
    scenario.write_text("duration_s: 5\n")
    files = f"scenario={scenario},{tmp_path}/./a.yaml"
    _refused(capsys, [*argv, "--param", files], "the same run")
    assert not out.exists()
    # true is not 1, nor 1 the text "1": distinct values are kept.
    from hapticnav.simulation.sweep import parse_param

    assert parse_param("x=true,1,'1'").values == [True, 1, "1"]


def test_an_unreachable_scheduler_is_one_line_within_its_deadline(tmp_path, capsys, monkeypatch):
    import socket

    import hapticnav.simulation.sweep as sweep

    monkeypatch.setattr(sweep, "SCHEDULER_TIMEOUT_S", 2.0)
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        address = f"tcp://127.0.0.1:{s.getsockname()[1]}"
    argv = ["sweep", "--param", "channel.delay_s=0,0.1", "--duration", "0.1"]
    code = main([*argv, "--out", str(tmp_path / "s"), "--scheduler", address])
    err = capsys.readouterr().err
    assert code == 2, err
    errors = [line for line in err.splitlines() if line.startswith("hapticnav: error")]
    assert len(errors) == 1 and "Traceback" not in err, err
    assert f"--scheduler: got {address!r}" in errors[0] and "2 s" in errors[0]


@pytest.fixture
def read_only_folder(tmp_path):
    """A read-only filesystem (a tmpfs mounted ro; root ignores chmod), or skip."""
    import subprocess

    folder = tmp_path / "ro"
    folder.mkdir()
    mount = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "ro", "none", str(folder)],
        capture_output=True,
        timeout=30,
    )
    if mount.returncode != 0:
        pytest.skip("cannot mount a read-only tmpfs here")
    try:
        yield folder
    finally:
        subprocess.run(["umount", str(folder)], capture_output=True, timeout=30)


def test_a_read_only_filesystem_is_one_line(read_only_folder, capsys):
    ro = read_only_folder
    for argv in (
        ["diagram", "--out", str(ro / "d")],
        ["diagram", "--out", str(ro)],
        ["scenario", "generate", "--seed", "1", "--out", str(ro / "r.yaml")],
        ["simulate", "--out", str(ro / "run")],
        ["sweep", "--param", "channel.delay_s=0,0.1", "--out", str(ro / "s")],
    ):
        _refused(capsys, argv, "--out", str(ro), "Read-only file system")


@pytest.mark.parametrize("value", ["0", "-1", ".inf", ".nan"])
def test_a_worker_deadline_that_is_not_a_positive_time_is_refused(capsys, value):
    _refused(
        capsys,
        ["simulate", "--set", f"health.worker_deadline_s={value}"],
        f"health.worker_deadline_s: got {value.lstrip('.')}",
        "allowed: ",
    )


def test_a_visual_odometry_lk_window_below_3_px_is_refused_at_load(capsys):
    """The VO's LK runs with the matching's parameters, whose window is at least 3 px: the
    value is refused at the load, named by its own field, not later by the block."""
    _refused(
        capsys,
        ["simulate", "--set", "odometry.visual_odometry.lk_window_px=2"],
        "odometry.visual_odometry.lk_window_px: got 2; allowed: an integer >= 3",
    )
    load_scenario(overrides=["odometry.visual_odometry.lk_window_px=3"])


@pytest.mark.parametrize(
    "field, value, allowed",
    [
        ("scale_correction_gain", "1.5", "0 < value <= 1"),
        ("scale_correction_threshold", "0", "0 < value < 1"),
        ("scale_correction", "2", "true or false"),
        ("scale_correction_max_shift_m", "-0.1", ">= 0"),
        ("scale_correction_late_threshold", "1.2", "0 < value < 1"),
        ("takeoff_scale_s", "-1", "0 <= value <= 60"),
        ("init_rotation", "'imu'", "one of ['essential_matrix', 'gyro']"),
    ],
)
def test_a_bad_vo_setting_is_refused_at_load(capsys, field, value, allowed):
    _refused(
        capsys,
        ["simulate", "--set", f"odometry.visual_odometry.{field}={value}"],
        f"odometry.visual_odometry.{field}: got {value}",
        allowed,
    )


def test_a_bad_settled_start_is_refused_at_load(capsys):
    """``plant.start_settled`` is a boolean: anything else is refused at the load, named."""
    _refused(
        capsys,
        ["simulate", "--set", "plant.start_settled=maybe"],
        "plant.start_settled: got 'maybe'",
        "true or false",
    )
    assert load_scenario(overrides=["plant.start_settled=true"]).plant.start_settled is True


# ------------------------------------------------------------------ sizes


def _boxes(n: int) -> str:
    rows = ", ".join(
        f"{{name: b{i}, size_m: [0.05, 0.05, 0.05], position_m: "
        f"[{-2.0 + 0.1 * (i % 60):.2f}, {-3.0 + 0.1 * (i // 60):.2f}, 0.025]}}"
        for i in range(n)
    )
    return f"obstacles: [{rows}]\n"


def test_more_obstacles_than_the_limit_are_refused_before_anything_is_built(tmp_path, capsys):
    from hapticnav.config.scenario import MAX_OBSTACLES

    path = tmp_path / "many.yaml"
    path.write_text(_boxes(MAX_OBSTACLES + 1))
    line = _refused(capsys, ["simulate", str(path)], "obstacles: got 1001 obstacles")
    assert "at most 1000" in line and "MAX_OBSTACLES" in line
    # At the limit it loads (and validates); a scenario built in Python is checked too.
    scenario = load_scenario(data=_boxes(MAX_OBSTACLES))
    assert len(scenario.obstacles) == MAX_OBSTACLES
    scenario.obstacles.append(scenario.obstacles[0])
    with pytest.raises(ConfigError, match=r"^obstacles: got 1001 obstacles; allowed: at most"):
        scenario.validate()


def test_more_operator_segments_or_faults_than_the_limits_are_refused(capsys):
    from hapticnav.config.scenario import MAX_OPERATOR_SEGMENTS

    segment = "{t_start_s: 0, t_end_s: 1}"
    data = f"operator: {{segments: [{', '.join([segment] * (MAX_OPERATOR_SEGMENTS + 1))}]}}\n"
    with pytest.raises(ConfigError, match=r"^operator\.segments: got 1001 segments; allowed: at"):
        load_scenario(data=data)
    fault = "{kind: pose_dropout, t_start_s: 0, t_end_s: 0.1}"
    with pytest.raises(ConfigError, match=r"^faults: got 101 faults; allowed: at most 100"):
        load_scenario(data=f"faults: [{', '.join([fault] * 101)}]\n")


def test_a_scenario_file_over_the_size_limit_is_refused_unread(tmp_path, capsys):
    from hapticnav.config.scenario import MAX_SCENARIO_BYTES

    path = tmp_path / "huge.yaml"
    path.write_text("duration_s: 1.0\n" + "#" * MAX_SCENARIO_BYTES + "\n")
    line = _refused(capsys, ["simulate", str(path)], "scenario: got", "huge.yaml")
    assert f"of {MAX_SCENARIO_BYTES + 17} bytes" in line and "at most 1048576 bytes" in line
    with pytest.raises(ConfigError, match=r"^scenario: got data of \d+ bytes; allowed: at most"):
        load_scenario(data=path.read_text())
