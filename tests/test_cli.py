"""The CLI end to end: a short run writes every promised file; the diagram command."""

import io
import json
import subprocess
import sys

import numpy as np
import pytest

import hapticnav.simulation.run as run_module
from hapticnav.analysis.logs import LabelledLogs
from hapticnav.common.labels import XYZ
from hapticnav.common.run_schema import TRUTH_LOG
from hapticnav.config.scenario import load_scenario
from hapticnav.simulation.run import RunFailed, run
from hapticnav.systems.quadrotor import contact_sag_m


def test_simulate_writes_the_run_folder(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "hapticnav.cli", "simulate", "--duration", "1.0", "--out", str(out)],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    # On a pipe the progress is plain lines (no carriage-return bar), a bounded number of them.
    assert "\r" not in proc.stdout and "\r" not in proc.stderr
    progress = [line for line in proc.stderr.splitlines() if line.startswith("progress:")]
    assert 2 <= len(progress) <= 11, proc.stderr
    assert progress[-1].startswith("progress: 100 % t = 1.00/1.00 s")
    for name in ("scenario.yaml", "logs.npz", "signals.json", "metrics.json"):
        assert (out / name).is_file(), name
    for name in ("trajectory.png", "tracking.png"):
        assert (out / name).stat().st_size > 10_000, name
    metrics = json.loads((out / "metrics.json").read_text())
    for key in (
        "duration_s",
        "wall_time_s",
        "real_time_factor",
        "min_clearance_m",
        "collisions",
        "tracking_rms_m",
    ):
        assert key in metrics, key
    assert metrics["status"] == "completed"
    assert metrics["duration_s"] == pytest.approx(1.0)
    # Completed is not the task done: after 1 s the vehicle is metres from the target, and the
    # summary says so with the distance.
    assert metrics["final_target_distance_m"] > 7.0
    assert metrics["target_reached"] is False
    assert "(target NOT reached: the stop is 0.5 +- 0.05 m)" in proc.stdout
    # The logs are readable with numpy alone, with the documented layout.
    signals = json.loads((out / "signals.json").read_text())
    with np.load(out / "logs.npz") as logs:
        for name, meta in signals.items():
            data, t = logs[name], logs[name + ".time"]
            assert data.shape == (len(t), len(meta["labels"]))
        assert logs["plant.vehicle_state.time"][-1] == pytest.approx(1.0)
        # Read by label: the vehicle took off from the scenario's start (with
        # plant.start_settled, below it by the contact's sag; unit quaternion).
        run_logs = LabelledLogs.of(logs, out)
        xyz = run_logs.columns(TRUTH_LOG, *XYZ)
        scenario = load_scenario()
        sag = contact_sag_m(scenario) if scenario.plant.start_settled else 0.0
        start = np.asarray(scenario.vehicle.initial_position_m) - [0.0, 0.0, sag]
        np.testing.assert_allclose(xyz[0], start, atol=1e-6)
        q = run_logs.columns(TRUTH_LOG, "qw", "qx", "qy", "qz")
        np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-9)
    # The resolved scenario reloads to the same run.
    again = load_scenario(out / "scenario.yaml")
    assert again.duration_s == 1.0


class _Stream(io.StringIO):
    def __init__(self, terminal: bool):
        super().__init__()
        self.terminal = terminal

    def isatty(self) -> bool:
        return self.terminal


def test_progress_is_a_bar_on_a_terminal_and_tenths_elsewhere():
    """A thousand updates: on a terminal a bar redrawn in place, at most once per period;
    on a pipe one line per tenth of the duration reached, and none with a carriage return."""
    times = [0.05 * k for k in range(1, 1001)]  # 50 s in 50 ms steps
    tty = _Stream(terminal=True)
    bar = run_module._Progress(50.0, True, period_s=1.0, stream=tty)
    for t in times:
        bar.update(t)
    bar.close(times[-1])
    # Once per simulated second (0.05, 1.05, ..., 49.05 s) and at the end.
    assert tty.getvalue().count("\r") == 51 and tty.getvalue().endswith("\n")
    pipe = _Stream(terminal=False)
    bar = run_module._Progress(50.0, True, period_s=1.0, stream=pipe)
    for t in times[:-100]:  # stopped at 45 s
        bar.update(t)
    bar.close(times[-101])
    lines = pipe.getvalue().splitlines()
    assert "\r" not in pipe.getvalue()
    assert [line.split()[1] for line in lines] == [str(10 * k) for k in range(10)]
    assert lines[-1].startswith("progress:  90 % t = 45.00/50.00 s")
    quiet = _Stream(terminal=False)
    bar = run_module._Progress(50.0, False, stream=quiet)
    bar.update(10.0)
    bar.close(10.0)
    assert quiet.getvalue() == ""


def test_diagram_writes_dot_with_the_named_blocks(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "hapticnav.cli", "diagram", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    dot = (tmp_path / "hapticnav.dot").read_text()
    for name in ("plant", "low_level_controller", "propellers", "scene_graph"):
        assert name in dot, name


def _fail_a_run(simulator_class, match, tmp_path, monkeypatch, make_scenario):
    """Runs 2 s of the default scenario on ``simulator_class`` (a Simulator that breaks the
    run at 0.5 s), expects RunFailed matching ``match``; returns (scenario, metrics.json)."""
    monkeypatch.setattr(run_module, "Simulator", simulator_class)
    scenario = make_scenario("duration_s=2", "logging.plots=false")
    with pytest.raises(RunFailed, match=match):
        run(scenario, out_dir=tmp_path, progress=False, chunk_s=0.5)
    return scenario, json.loads((tmp_path / "metrics.json").read_text())


def test_a_run_that_fails_midway_keeps_its_logs(tmp_path, monkeypatch, make_scenario):
    class FailingSimulator(run_module.Simulator):
        def AdvanceTo(self, t):
            if t > 0.5:
                raise RuntimeError("injected failure")
            return super().AdvanceTo(t)

    match = r"stopped at t = 0\.500 s: failed: RuntimeError: injected"
    _, metrics = _fail_a_run(FailingSimulator, match, tmp_path, monkeypatch, make_scenario)
    assert metrics["status"] == "failed"
    assert metrics["stopped_at_s"] == pytest.approx(0.5)
    with np.load(tmp_path / "logs.npz") as logs:
        assert logs["plant.vehicle_state.time"][-1] == pytest.approx(0.5)


def test_a_nan_in_the_vehicle_state_stops_the_run_within_a_monitor_period(
    tmp_path, monkeypatch, make_scenario
):
    class PoisoningSimulator(run_module.Simulator):
        def AdvanceTo(self, t):
            if t > 0.5 and not getattr(self, "poisoned", False):
                self.poisoned = True
                context = self.get_mutable_context()
                diagram = self.get_system()
                plant = diagram.GetSubsystemByName("plant")
                plant_context = plant.GetMyMutableContextFromRoot(context)
                # The plant is discrete: its state is one discrete group [q, v] (Drake's
                # setters refuse a non-finite value, as a diverging step would not).
                x = plant_context.get_mutable_discrete_state(0).get_mutable_value()
                x[plant.num_positions()] = np.nan
            return super().AdvanceTo(t)

    # Whichever sees it first names it: the divergence monitor (20 Hz), SceneGraph's pose
    # check or the plant's contact solver (the vehicle stands on the floor at 0.5 s).
    match = r"stopped at t = 0\.[56]\d* s: .*(not finite|non-finite|is NaN)"
    scenario, metrics = _fail_a_run(PoisoningSimulator, match, tmp_path, monkeypatch, make_scenario)
    assert metrics["status"] in ("diverged", "failed")
    # Stopped within one monitor period of the poisoning, not at the chunk's end.
    period = 1.0 / scenario.health.rate_hz
    assert 0.5 <= metrics["stopped_at_s"] <= 0.5 + period + 1e-9
