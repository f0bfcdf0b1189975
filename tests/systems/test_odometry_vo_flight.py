"""The visual odometry in the closed loop on Drake-rendered images (the spiral scenario's start).

The spiral scenario at half the paper's resolution (376 x 240 px), cut after the take-off: the
vehicle waits 1.5 s on the floor (static frames), takes off, the VO initialises with the EKF's
IMU-propagated scale and tracks; the controller flies on the EKF's estimate throughout.
Documented bound: the estimate stays within 3 cm of the truth, and the VO's poses within 3 cm
and 1 deg of the truth at their capture instants.
"""

import math

import numpy as np

from hapticnav.analysis.logs import columns
from hapticnav.analysis.odometry import odometry_metrics
from hapticnav.common.labels import QUATERNION, STATE_LABELS, XYZ
from hapticnav.common.rotation import quat_to_rotation, rotation_angle_rad
from hapticnav.common.run_schema import POSE_MEASUREMENT_LABELS, TRUTH_LOG, VO_DIAGNOSTICS_LABELS
from hapticnav.config.resources import SCENARIOS_DIR
from hapticnav.config.scenario import load_scenario
from hapticnav.odometry.vo import STATUS_CODES
from hapticnav.simulation.run import simulate_logs


def test_vo_initialises_and_tracks_in_the_loop():
    scenario = load_scenario(
        SCENARIOS_DIR / "spiral.yaml",
        overrides=[
            "duration_s=4.5",
            "scripted_reference.wait_s=1.5",
            "camera.width_px=376",
            "camera.height_px=240",
            "logging.rate_hz=100",
        ],
    )
    _, logs = simulate_logs(scenario)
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
