"""The visual odometry in the closed loop on Drake-rendered images (the spiral scenario's start).

The spiral scenario at half the paper's resolution (376 x 240 px), cut after the take-off: the
vehicle waits 1.5 s on the floor (static frames), takes off, the VO initialises with the EKF's
IMU-propagated scale and tracks; the controller flies on the EKF's estimate throughout.
Documented bound: the estimate stays within 3 cm of the truth, and the VO's poses within 3 cm
and 1 deg of the truth at their capture instants.
"""

import math

import numpy as np
import pytest

from hapticnav.analysis.logs import columns
from hapticnav.analysis.odometry import odometry_metrics
from hapticnav.common.labels import QUATERNION, STATE_LABELS, XYZ
from hapticnav.common.rotation import quat_to_rotation, rotation_angle_rad
from hapticnav.common.run_schema import POSE_MEASUREMENT_LABELS, TRUTH_LOG, VO_DIAGNOSTICS_LABELS
from hapticnav.config.resources import SCENARIOS_DIR
from hapticnav.config.scenario import load_scenario
from hapticnav.odometry.vo import STATUS_CODES
from hapticnav.simulation.run import simulate_logs


def _spiral_start(*overrides):
    scenario = load_scenario(
        SCENARIOS_DIR / "spiral.yaml",
        overrides=[
            "duration_s=4.5",
            "scripted_reference.wait_s=1.5",
            "camera.width_px=376",
            "camera.height_px=240",
            "logging.rate_hz=100",
            *overrides,
        ],
    )
    return simulate_logs(scenario)[1]


def _creep(logs, since_s, until_s):
    """The truth's displacement from ``since_s`` to ``until_s`` (3,), m."""
    t, truth = logs[TRUTH_LOG + ".time"], logs[TRUTH_LOG]
    xyz = columns(truth, STATE_LABELS, *XYZ)
    return xyz[np.searchsorted(t, until_s)] - xyz[np.searchsorted(t, since_s)]


def test_the_vehicle_stands_still_on_the_floor_until_it_takes_off():
    """At ground idle the floor holds the vehicle, so the VO's static frames (the start pose
    while the image shows no translation) are true. Hovering at its contact point, the vehicle
    follows its estimate's errors, which the static frames hide: it creeps up unseen, and the
    EKF learns the climb as an accelerometer bias (the spiral's seed 1: 5.5 mm in 2 s, the map
    9 % short)."""
    idle = _spiral_start("random_seed=1", "duration_s=1.5")
    t, truth = idle[TRUTH_LOG + ".time"], idle[TRUTH_LOG]
    xyz = columns(truth[t <= 1.4], STATE_LABELS, *XYZ)
    assert np.all(np.abs(xyz[:, :2] - xyz[0, :2]) < 1e-5)  # no slide
    assert np.all(np.abs(xyz[:, 2] - xyz[0, 2]) < 1.5e-3)  # the contact's compliance
    assert np.all(np.abs(_creep(idle, 0.6, 1.4)) < 5e-5)  # settled: no creep
    hovering = _spiral_start(
        "random_seed=1", "duration_s=1.5", "low_level_controller.ground_idle_thrust_fraction=1"
    )
    assert _creep(hovering, 0.6, 1.4)[2] > 1e-3


@pytest.mark.parametrize("settled", [False, True])
def test_a_vehicle_started_settled_on_its_contact_does_not_sink(settled):
    """Released at its resting height (``plant.start_settled=false``), the vehicle sinks into
    the discrete contact at ground idle (0.86 mm over 0.5 s: an acceleration the IMU measures
    and the image does not show); started where it settles (the default,
    :func:`contact_sag_m`), it stays within 0.03 mm."""
    from hapticnav.systems import quadrotor

    scenario = load_scenario(
        overrides=["duration_s=0.6", "logging.rate_hz=100", f"plant.start_settled={settled}"]
    )
    assert scenario.plant.start_settled is settled
    sag = quadrotor.contact_sag_m(scenario)
    assert 5e-4 < sag < 1.5e-3, sag
    logs = simulate_logs(scenario)[1]
    z = columns(logs[TRUTH_LOG], STATE_LABELS, "z")
    z0 = scenario.vehicle.initial_position_m[2]
    if settled:
        assert z[0] == pytest.approx(z0 - sag, abs=1e-9)
        assert np.ptp(z) < 3e-5, np.ptp(z)
    else:
        assert z[0] == pytest.approx(z0, abs=1e-9)
        assert z[0] - z[-1] > 0.8 * sag, (z[0] - z[-1], sag)


def test_vo_initialises_and_tracks_in_the_loop():
    logs = _spiral_start()
    col = {name: i for i, name in enumerate(VO_DIAGNOSTICS_LABELS)}
    diag = logs["visual_odometry.diagnostics"]
    frames = diag[np.r_[True, np.diff(diag[:, col["frames"]]) > 0]]
    status = frames[:, col["status"]]
    on_floor = frames[:, col["capture_s"]] < 1.4
    assert np.all(status[on_floor & (frames[:, col["frames"]] > 0)] == STATUS_CODES["static"])
    assert frames[-1, col["n_initialisations"]] == 1
    assert frames[-1, col["n_lost"]] == 0
    assert status[-1] == STATUS_CODES["tracking"]
    # The VO's body poses against the truth at their capture instants.
    z = logs["visual_odometry.pose_measurement"]
    valid, seq = columns(z, POSE_MEASUREMENT_LABELS, "valid", "seq").T
    fresh = (valid > 0.5) & np.r_[True, np.diff(seq) > 0]
    truth_t = logs[TRUTH_LOG + ".time"]
    truth = logs[TRUTH_LOG]
    errors = []
    for row in z[fresh]:
        t_capture = columns(row, POSE_MEASUREMENT_LABELS, "t_capture")
        i = int(np.argmin(np.abs(truth_t - t_capture)))
        if abs(truth_t[i] - t_capture) < 1e-6:
            p_error = columns(row, POSE_MEASUREMENT_LABELS, *XYZ) - columns(
                truth[i], STATE_LABELS, *XYZ
            )
            R_measured = quat_to_rotation(columns(row, POSE_MEASUREMENT_LABELS, *QUATERNION))
            R_truth = quat_to_rotation(columns(truth[i], STATE_LABELS, *QUATERNION))
            errors.append((np.linalg.norm(p_error), rotation_angle_rad(R_measured, R_truth)))
    errors = np.array(errors)
    assert len(errors) > 10
    assert errors[:, 0].max() < 0.03, errors[:, 0].max()
    assert errors[:, 1].max() < math.radians(1.0)
    m = odometry_metrics(logs)
    assert m["odometry_max_error_m"] < 0.03, m
    assert m["vo_reinitialisations"] == 0
    # Tracked on the map throughout: no frame needed plane tracking (counted in both).
    assert m["vo_plane_frames"] == 0 and frames[-1, col["n_plane_frames"]] == 0
    # The vehicle did take off (on the estimate).
    assert columns(truth[-1], STATE_LABELS, "z") > 0.5
