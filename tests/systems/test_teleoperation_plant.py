"""The paper's experiment (default scenario, 50 s) on the real plant with the ground-truth map.

One run serves every test here: the commanded speed in free space during the inspection, the
tracking and the tank, and the hands-off period where the field alone brings the vehicle around
the cylinder to the target and stops it at the safety distance.
"""

import numpy as np
import pytest

from hapticnav.analysis.logs import columns
from hapticnav.common.labels import STATE_LABELS, VELOCITY, XYZ
from hapticnav.common.run_schema import TRUTH_LOG
from hapticnav.simulation.run import run

#: Documented clearance margin of the experiment (the documented target): the vehicle's box stays at
#: least this far from every obstacle and wall (ground truth, SceneGraph signed distance).
CLEARANCE_MARGIN_M = 0.10


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    from hapticnav.config.scenario import load_scenario

    scenario = load_scenario(
        overrides=["map_source=ground_truth", "logging.plots=false", "viewer.record=false"]
    )
    assert scenario.duration_s == 50.0
    out = tmp_path_factory.mktemp("teleop")
    return scenario, run(scenario, out_dir=out, progress=False)


def _at(logs, name, t):
    times = logs[name + ".time"]
    return logs[name][min(np.searchsorted(times, t), len(times) - 1)]


def test_vehicle_follows_the_commanded_velocity(short_run):
    scenario, result = short_run
    logs = result.logs
    alpha = scenario.master.max_speed_m_per_s / scenario.master.max_position_m
    # 4-9 s: the hand asks for -y; v* = alpha p_m and the vehicle moves at that speed.
    segment = next(seg for seg in scenario.operator.segments if seg.t_start_s == 4.0)
    v_star = _at(logs, "master_controller.v_star", 8.0)
    p_m = _at(logs, "haptic_device.p_m", 8.0)
    np.testing.assert_allclose(v_star, alpha * p_m, atol=1e-5)  # log instants differ
    assert v_star[1] == pytest.approx(alpha * segment.p_des_start_m[1], rel=0.1)
    # In free space the vehicle reaches the steady speed alpha p_m within 2 %.
    v_command = alpha * _at(logs, "haptic_device.p_m", 8.8)
    v_vehicle = columns(_at(logs, TRUTH_LOG, 8.8), STATE_LABELS, *VELOCITY)
    assert np.linalg.norm(v_vehicle - v_command) < 0.02 * np.linalg.norm(v_command)
    # It took off to about 1 m first.
    assert columns(_at(logs, TRUTH_LOG, 4.0), STATE_LABELS, "z") > 0.6


def test_vehicle_tracks_the_virtual_slave_and_the_tank_holds(short_run):
    scenario, result = short_run
    m = result.metrics
    assert m["status"] == "completed"
    assert m["tracking_rms_m"] < 0.03
    assert m["collisions"] == 0
    assert m["tank_min_J"] >= scenario.passivity.min_energy_J - 1e-12
    # The displayed feedback never exceeds the device's limit.
    assert m["max_feedback_force_N"] <= scenario.master.max_force_N + 1e-9


def test_hands_off_the_field_brings_the_vehicle_to_the_target(short_run):
    scenario, result = short_run
    logs, m = result.logs, result.metrics
    target = np.asarray(scenario.target.position_m)
    t_s = scenario.vision_force.safety_distance_m
    # The last operator segment ends the piloting; after it nobody touches the handle.
    hands_off_s = max(seg.t_end_s for seg in scenario.operator.segments)
    assert hands_off_s == pytest.approx(40.5)
    t_h = logs["operator.f_h.time"]
    assert np.all(logs["operator.f_h"][t_h > hands_off_s + 0.01] == 0.0)
    # At the start of the hands-off period the vehicle is in the target's attractive area and
    # the cylinder's repulsion threshold, but far from both.
    p = result.columns(TRUTH_LOG, *XYZ)
    t = logs[TRUTH_LOG + ".time"]
    p0 = columns(_at(logs, TRUTH_LOG, hands_off_s), STATE_LABELS, *XYZ)
    assert (
        3.0 < np.linalg.norm(p0 - target) < scenario.vision_force.attraction_split_distance_m + 0.5
    )
    # It ends at the commanded distance, at rest, never having collided.
    assert m["final_target_distance_m"] == pytest.approx(t_s, abs=0.05)
    assert m["target_reached"] is True
    assert np.linalg.norm(result.columns(TRUTH_LOG, *VELOCITY)[-1]) < 0.02
    assert m["collisions"] == 0
    assert m["min_clearance_m"] >= CLEARANCE_MARGIN_M
    # The field alone did it: the repulsion acted (the cylinder deflected it) and the attraction
    # is zero once inside the safety distance.
    F_rep = logs["vision_force.F_repulsive"][logs["vision_force.F_repulsive.time"] > hands_off_s]
    assert np.max(np.linalg.norm(F_rep, axis=1)) > 0.5
    np.testing.assert_allclose(logs["vision_force.F_attractive"][-1], 0.0)
    # The detour: y grows while the vehicle passes the cylinder (paper: about 43 s).
    cylinder = next(o for o in scenario.obstacles if o.shape == "cylinder")
    passing = (t > hands_off_s) & (np.abs(p[:, 0] - cylinder.position_m[0]) < 0.3)
    assert passing.any()
    assert np.min(p[passing, 1]) > cylinder.position_m[1] + cylinder.radius_m + 0.25
