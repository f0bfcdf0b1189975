"""The fault matrix, kept cheap: each injected fault acts in the diagram (what its consumer
reads changes), and the run stays safe: no collision, the tank never under its floor, the run
completes or stops with a named cause, nothing lost (logs up to the stop, the channel's energy
ledger closed). The full matrix at a harder moment, on both maps: benchmarks/bench_faults.py.
"""

import json

import numpy as np
import pytest

from hapticnav.analysis.faults import fault_outcome, hard_moments
from hapticnav.analysis.logs import columns
from hapticnav.common.run_schema import ODOMETRY_DIAGNOSTICS_LABELS
from hapticnav.config.scenario import load_scenario
from hapticnav.simulation.run import RunFailed, run

QUIET = ["logging.plots=false", "viewer.record=false"]

#: The oracle map's first 9.5 s (take-off, the approach along -y, the turn towards the box) with
#: the five faults that do not need a camera, one after the other.
WINDOWS = {
    "pose_dropout": (4.5, 5.3),
    "channel_blackout": (5.5, 6.3),
    "delay_spike": (6.5, 7.3),
    "operator_release": (7.5, 8.3),
    "imu_bias_step": (8.5, 9.3),
}
EXTRA = {
    "delay_spike": ", extra_delay_s: 0.2",
    "imu_bias_step": ", accel_bias_m_per_s2: [0.5, 0.0, 0.0], gyro_bias_rad_per_s: [0, 0, 0.02]",
}


def _faults(windows, extra):
    items = [
        f"{{kind: {k}, t_start_s: {a}, t_end_s: {b}{extra.get(k, '')}}}"
        for k, (a, b) in windows.items()
    ]
    return "faults=[" + ", ".join(items) + "]"


def _window(logs, name, a, b):
    t = logs[name + ".time"]
    return logs[name][(t >= a) & (t < b)]


def _assert_safe(outcome):
    assert outcome["collisions"] == 0
    assert outcome["tank_above_floor"] in (True, None)
    assert outcome["named_cause"]
    assert outcome["logs_complete"]
    residual = outcome["channel_ledger_residual_J"]
    assert residual is None or residual < 5e-3  # one packet's worth between two ticks


@pytest.fixture(scope="module")
def oracle_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("faults_oracle")
    scenario = load_scenario(
        overrides=QUIET + ["map_source=ground_truth", "duration_s=9.5", _faults(WINDOWS, EXTRA)]
    )
    result = run(scenario, out_dir=out, progress=False)
    return result, out


def test_the_oracle_run_with_five_faults_completes_safely(oracle_run):
    result, out = oracle_run
    outcome = fault_outcome(result.metrics, result.logs)
    assert outcome["status"] == "completed"
    _assert_safe(outcome)
    listed = json.loads((out / "metrics.json").read_text())["faults"]
    assert [(f["kind"], f["t_start_s"], f["t_end_s"]) for f in listed] == [
        (k, a, b) for k, (a, b) in WINDOWS.items()
    ]
    assert listed[2]["extra_delay_s"] == 0.2
    assert all(f["acted"] and f["acted_s"] == pytest.approx(0.8) for f in listed)
    # The tanks' balances close from their counters through every fault (rounding only).
    assert result.metrics["energy_balance_error_J"] < 1e-9
    assert result.metrics["master_tank_balance_error_J"] < 1e-9


def test_a_pose_dropout_gives_the_ekf_no_pose(oracle_run):
    logs = oracle_run[0].logs
    a, b = WINDOWS["pose_dropout"]
    accepted = columns(
        _window(logs, "odometry.diagnostics", a + 0.02, b),
        ODOMETRY_DIAGNOSTICS_LABELS,
        "n_accepted",
    )
    assert accepted.max() == accepted.min()  # no pose applied in the window
    after = columns(
        _window(logs, "odometry.diagnostics", b + 0.1, b + 0.3),
        ODOMETRY_DIAGNOSTICS_LABELS,
        "n_accepted",
    )
    assert after.min() > accepted.max()  # applied again after it
    diagnostics = _window(logs, "odometry.diagnostics", a, b + 0.01)
    sigma = columns(diagnostics, ODOMETRY_DIAGNOSTICS_LABELS, "sigma_position_m")
    assert sigma[-1] > 3 * sigma[0]  # the filter knows it is dead-reckoning


def test_a_channel_blackout_loses_the_packets_and_the_watchdog_stops_the_slave(oracle_run):
    logs = oracle_run[0].logs
    a, b = WINDOWS["channel_blackout"]
    lost = np.ravel(logs["channel.energy_lost"])  # one column
    t = logs["channel.energy_lost.time"]
    assert lost[t < a].max() == 0.0 and lost[t >= b].min() > 0.0  # packets lost, energy kept
    # After the watchdog (0.1 s) the slave is commanded v* = 0: it brakes.
    speed = np.linalg.norm(_window(logs, "virtual_slave.v_v", a + 0.15, b), axis=1)
    before = np.linalg.norm(_window(logs, "virtual_slave.v_v", a - 0.1, a), axis=1)
    assert speed[-1] < 0.5 * before.mean()


def test_a_released_handle_commands_no_velocity(oracle_run):
    logs = oracle_run[0].logs
    a, b = WINDOWS["operator_release"]
    v_star = _window(logs, "master_controller.v_star", a + 0.01, b)
    assert np.abs(v_star).max() == 0.0  # the dead-man clutch is released
    assert np.abs(_window(logs, "master_controller.v_star", b + 0.2, b + 0.4)).max() > 0.0


def test_an_imu_bias_step_is_learnt_by_the_filter(oracle_run):
    logs = oracle_run[0].logs
    a, b = WINDOWS["imu_bias_step"]
    bax = oracle_run[0].columns("odometry.diagnostics", "bax")
    t = logs["odometry.diagnostics.time"]
    before = bax[(t > a - 0.2) & (t < a)].mean()
    end = bax[(t > b - 0.05) & (t < b)].mean()
    assert end - before > 0.1  # the estimate moves towards the +0.5 m/s^2 step


def test_an_imu_bias_step_does_not_lock_the_filter_out_of_its_poses(oracle_run):
    """The step drifts the estimate until the innovation gate trips; the filter then scales its
    covariance and takes the poses again (without that it rejected 150 of 220 poses and
    drifted 3.4 cm in the fault matrix's oracle run)."""
    result = oracle_run[0]
    logs = result.logs
    a, _ = WINDOWS["imu_bias_step"]
    t = logs["odometry.diagnostics.time"]
    rejected = result.columns("odometry.diagnostics", "n_rejected")
    in_step = (t >= a) & (t <= t[-1])
    assert rejected[in_step][-1] - rejected[in_step][0] <= 20
    truth_t, truth = logs["plant.vehicle_state.time"], logs["plant.vehicle_state"]
    estimate = logs["odometry.vehicle_state_estimate"]
    i = np.searchsorted(logs["odometry.vehicle_state_estimate.time"], truth_t).clip(
        0, len(estimate) - 1
    )
    error = np.linalg.norm(truth[:, 4:7] - estimate[i, 4:7], axis=1)
    assert error[truth_t >= a].max() < 0.025


def test_camera_faults_on_the_camera_map(tmp_path):
    # A short blackout is survived; a freeze longer than the monitor's tolerance stops the run
    # with the cause named. Half-resolution camera (the same camera path, a quarter of the
    # render cost).
    windows = {"camera_blackout": (1.5, 2.1), "camera_freeze": (2.6, 4.5)}
    scenario = load_scenario(
        overrides=QUIET
        + ["duration_s=5", "camera.width_px=376", "camera.height_px=240", _faults(windows, {})]
    )
    with pytest.raises(RunFailed, match="camera: the same image .* frozen"):
        run(scenario, out_dir=tmp_path, progress=False)
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    with np.load(tmp_path / "logs.npz") as f:
        logs = {k: f[k] for k in f.files}
    outcome = fault_outcome(metrics, logs)
    assert outcome["status"] == "failed" and outcome["monitor"] == "health_camera"
    _assert_safe(outcome)
    freeze = windows["camera_freeze"][0] + scenario.health.camera_frozen_s
    assert freeze < metrics["stopped_at_s"] < freeze + 0.2
    # The perception saw the black images (no corner) and real ones again after them.
    diag = logs["perception.diagnostics"]
    t = logs["perception.diagnostics.time"]
    a, b = windows["camera_blackout"]
    assert diag[(t > a + 0.1) & (t < b), 2].max() == 0
    # After it, every mapped frame (the map updates every perception.map_every_n_frames-th
    # frame; the others detect no corners) finds corners again.
    after = diag[(t > b + 0.1) & (t < windows["camera_freeze"][0]), 2]
    mapped = after[after > 0]
    assert mapped.size >= after.size / (scenario.perception.map_every_n_frames + 1)
    assert mapped.min() > 20


def _clearance_log(t, current):
    return {
        "clearance_monitor.clearance": np.column_stack(
            [current, np.minimum.accumulate(current), np.zeros_like(t)]
        ),
        "clearance_monitor.clearance.time": t,
    }


def test_the_hard_moments_are_where_the_vehicle_is_closest_and_closing_fastest():
    # A flight beside a wall 0.75 m away (not approached) for 10 s with the hand on, then a
    # piloted approach at 0.5 m/s from 1.5 m to 0.7 m (ending at 11.6 s), then hands off: the
    # field brakes the vehicle, which creeps to rest 0.2 m from the target's wall.
    t = np.arange(0.0, 20.0, 0.01)
    current = np.full_like(t, 0.75)
    current[t >= 10.0] = 1.5 - 0.5 * (t[t >= 10.0] - 10.0)
    late = t >= 11.6
    current[late] = 0.2 + 0.5 * np.exp(-(t[late] - 11.6) / 1.0)
    moments = hard_moments(_clearance_log(t, current), [(0.0, 11.6)], 1.0)
    # Closest: the first instant within 1 cm of the 0.2 m minimum (0.5 exp(-s) = 0.01 at
    # s = ln 50 = 3.91 s after 11.6 s), the window centred on it.
    t_c = 11.6 + np.log(50.0)
    assert moments["closest"][0] == pytest.approx(t_c - 0.5, abs=0.02)
    assert moments["closest"][1] == pytest.approx(t_c + 0.5, abs=0.02)
    # Piloted: the last second of the approach (the shortest time to contact with the hand
    # on), not the wall the vehicle merely flew beside (nearer, but never approached).
    assert moments["piloted"] == pytest.approx((10.59, 11.59), abs=0.02)


def test_the_hard_moments_refuse_a_run_without_a_clearance_log():
    with pytest.raises(ValueError, match="clearance"):
        hard_moments({}, [(0.0, 1.0)], 1.0)
    t = np.arange(0.0, 5.0, 0.01)
    with pytest.raises(ValueError, match="hand_on"):
        hard_moments(_clearance_log(t, np.ones_like(t)), [(6.0, 7.0)], 1.0)


def test_a_fault_after_the_runs_end_is_listed_as_never_acted(tmp_path, capsys):
    """metrics.json lists every fault, each marked with whether it acted; the run's summary
    names the one scheduled after the end (it did nothing, so it must not read as survived)."""
    from hapticnav.cli import main

    faults = (
        "faults=[{kind: pose_dropout, t_start_s: 0.5, t_end_s: 2.0},"
        " {kind: operator_release, t_start_s: 5.0, t_end_s: 6.0}]"
    )
    out = tmp_path / "run"
    argv = ["simulate", "--out", str(out), "--duration", "1", "--quiet", "--no-record"]
    argv += ["--set", "map_source=ground_truth", "--set", "logging.plots=false", "--set", faults]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    listed = json.loads((out / "metrics.json").read_text())["faults"]
    assert [(f["kind"], f["acted"]) for f in listed] == [
        ("pose_dropout", True),
        ("operator_release", False),
    ]
    assert listed[0]["acted_s"] == pytest.approx(0.5)  # cut at the run's end
    assert listed[1]["acted_s"] == 0.0
    assert "faults[1] operator_release (5-6 s): never acted (the run ended at 1 s)" in printed
    assert "faults[0]" not in printed
