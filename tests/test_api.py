"""The Python API (docs/api.md): ``load_scenario``'s forms and errors, ``simulate`` returning
a Run whose metrics, logs and figures are the run folder's, and ``import hapticnav`` staying
free of Drake."""

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

import hapticnav
import hapticnav.simulation.run as run_module
from hapticnav import Run, build_diagram, load_scenario, simulate
from hapticnav.common.errors import ConfigError
from hapticnav.config.resources import scenario_file
from hapticnav.simulation.run import RunFailed

SHORT = {"map_source": "ground_truth", "viewer.record": False, "logging.plots": False}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return simulate(
        "default", tmp_path_factory.mktemp("api") / "run", overrides=SHORT, duration=1.5
    )


def test_the_runs_metrics_are_its_folders(run):
    assert run.status == "completed"
    assert run.metrics == json.loads((run.folder / "metrics.json").read_text())
    assert run.metrics["duration_s"] == pytest.approx(1.5)
    assert run.metrics["collisions"] == 0
    # The figures agree with the logs they come from.
    t, state = run.logs["plant.vehicle_state"]
    assert t[-1] == pytest.approx(run.metrics["duration_s"])
    clearance = run.logs["clearance_monitor.clearance"]
    assert run.metrics["min_clearance_m"] == pytest.approx(clearance.values[:, 1].min())


def test_the_runs_logs_are_logs_npz_with_signals_json_labels_and_units(run):
    signals = json.loads((run.folder / "signals.json").read_text())
    assert sorted(run.logs) == sorted(signals)
    with np.load(run.folder / "logs.npz") as npz:
        for name, meta in signals.items():
            log = run.logs[name]
            np.testing.assert_array_equal(log.values, npz[name])
            np.testing.assert_array_equal(log.times, npz[name + ".time"])
            assert list(log.labels) == meta["labels"] and log.unit == meta["unit"]
    state = run.logs["plant.vehicle_state"]
    np.testing.assert_array_equal(state["z"], state.values[:, state.labels.index("z")])
    assert state.columns("x", "y").shape == (len(state.times), 2)
    with pytest.raises(KeyError, match="'altitude' not in"):
        state["altitude"]
    with pytest.raises(KeyError, match="no signal 'plant.nothing'"):
        run.logs["plant.nothing"]


def test_a_run_reopens_from_its_folder_and_draws_its_figures(run, tmp_path):
    again = Run.open(run.folder)
    assert again.metrics == run.metrics and not again.temporary
    assert again.scenario.duration_s == 1.5 and again.scenario.map_source == "ground_truth"
    assert again.figures() == {}  # logging.plots off: the run wrote none
    paths = again.plot(tmp_path)
    names = {p.name for p in paths}
    assert {"trajectory.png", "tracking.png", "teleop_x.png", "forcefield.png"} <= names
    assert all(p.parent == tmp_path and p.stat().st_size > 10_000 for p in paths)
    with pytest.raises(ConfigError, match="no metrics.json"):
        Run.open(tmp_path)


def test_the_forcefield_plot_reads_the_runs_map(run, tmp_path):
    """A run with a map.npz (the perception's) draws Fig. 8 on that map: it reads back cube by
    cube."""
    from hapticnav.world.oracle import ground_truth_map

    folder = tmp_path / "copy"
    shutil.copytree(run.folder, folder)
    saved = ground_truth_map(run.scenario, run.scenario.perception.occupancy)
    keys, states = saved.keys_and_states()
    np.savez_compressed(
        folder / "map.npz", cube_size_m=saved.cube_size, final_keys=keys, final_states=states
    )
    again = Run.open(folder)._final_map()
    read_keys, read_states = again.keys_and_states()
    order, read_order = np.lexsort(keys.T), np.lexsort(read_keys.T)
    np.testing.assert_array_equal(read_keys[read_order], keys[order])
    np.testing.assert_array_equal(read_states[read_order], states[order])
    assert again.cube_size == saved.cube_size


def test_export_without_the_exporter_says_so(run, monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "hapticnav.export", None)  # as if not installed
    with pytest.raises(ConfigError, match="run.export: .*hapticnav.export"):
        run.export(tmp_path / "run.mcap")


def test_export_calls_export_run_of_the_folder(run, monkeypatch, tmp_path):
    calls = []
    module = type(sys)("hapticnav.export")
    module.export_run = lambda folder, out, format: calls.append((folder, out, format)) or out
    monkeypatch.setitem(sys.modules, "hapticnav.export", module)
    assert run.export(tmp_path / "x.csv", format="csv") == tmp_path / "x.csv"
    assert calls == [(run.folder, tmp_path / "x.csv", "csv")]


def test_without_out_the_run_owns_a_temporary_folder():
    run = simulate(overrides=SHORT, duration=0.2, progress=False)
    folder = run.folder
    assert run.temporary and (folder / "metrics.json").is_file()
    with run:
        assert run.logs["plant.vehicle_state"].times[-1] == pytest.approx(0.2)
    assert not folder.exists()
    run.close()  # again: nothing to do


def test_a_failed_run_raises_with_its_run_or_returns_it(tmp_path, monkeypatch):
    class FailingSimulator(run_module.Simulator):
        def AdvanceTo(self, t):
            if t > 0.35:
                raise RuntimeError("injected failure")
            return super().AdvanceTo(t)

    monkeypatch.setattr(run_module, "Simulator", FailingSimulator)
    with pytest.raises(RunFailed, match=r"stopped at t = 0\.300 s: failed: RuntimeError") as e:
        simulate(out=tmp_path / "raised", overrides=SHORT, duration=1.0, progress=False)
    failed = e.value.run
    assert failed.status == "failed" and failed.metrics["stopped_at_s"] == pytest.approx(0.3)
    assert failed.logs["plant.vehicle_state"].times[-1] == pytest.approx(0.3)
    returned = simulate(overrides=SHORT, duration=1.0, progress=False, check=False)
    assert returned.status == "failed" and "injected failure" in returned.metrics["error"]
    assert returned.temporary  # the failed run's folder is still the Run's to delete
    returned.close()
    assert not returned.folder.exists()


def test_load_scenario_forms(tmp_path):
    default = load_scenario()
    assert load_scenario("default").duration_s == default.duration_s
    spiral = load_scenario("spiral")
    assert spiral.reference_source == load_scenario(scenario_file("spiral")).reference_source
    assert load_scenario(str(scenario_file("spiral"))).reference_source == spiral.reference_source
    assert {"default", "live", "outdoor", "spiral"} <= set(hapticnav.packaged_scenarios())
    text = load_scenario("duration_s: 3.5\nmap_source: ground_truth\n")
    assert (text.duration_s, text.map_source) == (3.5, "ground_truth")
    assert load_scenario("duration_s: 2.5").duration_s == 2.5
    mapping = load_scenario({"duration_s": 4.0}, overrides={"map_source": "ground_truth"})
    assert (mapping.duration_s, mapping.map_source) == (4.0, "ground_truth")
    sets = load_scenario("default", overrides=["duration_s=6", "room.size_m=[9, 8, 3]"])
    assert sets.duration_s == 6.0 and list(sets.room.size_m) == [9.0, 8.0, 3.0]
    derived = load_scenario(sets, overrides={"duration_s": 7})
    assert derived.duration_s == 7.0 and sets.duration_s == 6.0
    assert list(derived.room.size_m) == [9.0, 8.0, 3.0]
    copy = tmp_path / "mine.yaml"
    copy.write_text(scenario_file("spiral").read_text())
    assert load_scenario(copy).base_dir == str(tmp_path)


@pytest.mark.parametrize(
    "source, overrides, match",
    [
        ("nosuch", None, r"scenario: got 'nosuch'; allowed: .*packaged name \(default, "),
        ("nosuch.yaml", None, r"scenario: got 'nosuch.yaml'; allowed: an existing YAML file"),
        (3, None, r"scenario: got 3 \(int\); allowed: a YAML file"),
        ("duration_s: [", None, "scenario: not valid YAML"),
        ({"duration_z": 1}, None, "duration_z"),
        ({"duration_s": -1}, None, "duration_s: got -1"),
        ("default", {"duration_s": object()}, r"overrides\['duration_s'\]: got <object"),
        ("default", {"duration_s": float("nan")}, r"overrides\['duration_s'\]: got nan"),
        ("default", "duration_s=1", "overrides: got 'duration_s=1'; allowed: a list"),
        ("default", ["duration_s"], "--set 'duration_s': allowed form: dotted.field=VALUE"),
        ("default", {"map_source": "camera"}, "map_source: got 'camera'"),
    ],
)
def test_load_scenario_errors_name_the_field_and_what_is_allowed(source, overrides, match):
    with pytest.raises(ConfigError, match=match):
        load_scenario(source, overrides=overrides)


def test_simulate_refuses_bad_arguments_before_running(tmp_path):
    used = tmp_path / "used"
    used.mkdir()
    (used / "notes.txt").write_text("mine")
    with pytest.raises(
        ConfigError, match="--out: got .*is not a run folder: nothing in it is replaced"
    ):
        simulate(overrides=SHORT, out=used, duration=0.1, progress=False)
    assert (used / "notes.txt").read_text() == "mine"
    with pytest.raises(ConfigError, match="duration: got 0"):
        simulate(overrides=SHORT, duration=0, progress=False)


def test_simulate_checks_a_scenario_changed_in_python(tmp_path):
    """A Scenario object edited after its load is checked at simulate's entry: the bad field
    is named and nothing is run or written."""
    scenario = load_scenario(overrides=SHORT)
    scenario.virtual_slave.mass_kg = -1.0
    out = tmp_path / "run"
    with pytest.raises(ConfigError, match=r"virtual_slave\.mass_kg: got -1"):
        simulate(scenario, out=out, progress=False)
    assert not out.exists() or not any(out.iterdir())


def test_build_diagram_is_the_builders():
    built = build_diagram(load_scenario(overrides=SHORT))
    assert built.diagram.HasSubsystemNamed("vision_force")


def test_import_hapticnav_does_not_load_drake():
    code = "import sys, hapticnav; print('pydrake' in sys.modules, callable(hapticnav.simulate))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.stdout.split() == ["False", "True"], out.stderr
