"""The teleoperation loop of the default scenario on the real plant (first 12 s)."""

import numpy as np
import pytest

from hapticnav.run import run


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    from hapticnav.scenario import load_scenario

    scenario = load_scenario(overrides=["duration_s=12", "logging.plots=false"])
    out = tmp_path_factory.mktemp("teleop")
    return scenario, run(scenario, out_dir=out, progress=False)


def _at(logs, name, t):
    times = logs[name + ".time"]
    return logs[name][min(np.searchsorted(times, t), len(times) - 1)]


def test_vehicle_follows_the_commanded_velocity(short_run):
    scenario, result = short_run
    logs = result.logs
    alpha = scenario.master.max_speed_m_per_s / scenario.master.max_position_m
    # 4-10 s: the hand asks for -y; v* = alpha p_m and the vehicle moves at that speed.
    v_star = _at(logs, "master_controller.v_star", 8.0)
    p_m = _at(logs, "haptic_device.p_m", 8.0)
    np.testing.assert_allclose(v_star, alpha * p_m, atol=1e-6)
    assert v_star[1] == pytest.approx(-0.25, rel=0.1)
    # In free space the vehicle reaches the steady speed alpha p_m within 2 %.
    v_command = alpha * _at(logs, "haptic_device.p_m", 9.8)
    v_vehicle = _at(logs, "plant.vehicle_state", 9.8)[10:13]
    assert np.linalg.norm(v_vehicle - v_command) < 0.02 * np.linalg.norm(v_command)
    # It took off to about 1 m first.
    assert _at(logs, "plant.vehicle_state", 4.0)[6] > 0.6


def test_vehicle_tracks_the_virtual_slave_and_the_tank_holds(short_run):
    scenario, result = short_run
    m = result.metrics
    assert m["status"] == "completed"
    assert m["tracking_rms_m"] < 0.03
    assert m["collisions"] == 0
    assert m["tank_min_J"] >= scenario.passivity.min_energy_J - 1e-12
    # The displayed feedback never exceeds the device's limit.
    assert m["max_feedback_force_N"] <= scenario.master.max_force_N + 1e-9
