"""The run folder's schema: names, column labels and units of the logged signals its readers
look up (no Drake import).

A run folder's ``logs.npz`` holds each logged signal under ``subsystem.port`` (its sample times
under ``subsystem.port.time``) and ``signals.json`` its column labels and unit. The readers of a
run folder (``analysis/``, ``plots/``, ``export/``, the API) take the names and labels of the
signals they read from here, so reading a run folder does not import the diagram; the blocks
(``systems/``) size their ports from these labels and the wiring (``diagram/``) logs under these
names with these units.
"""

from __future__ import annotations

from hapticnav.common.labels import STATE_LABELS

__all__ = [
    "BIAS_LABELS",
    "ESTIMATE_LOG",
    "IMU_LABELS",
    "IMU_UNIT",
    "ODOMETRY_DIAGNOSTICS_LABELS",
    "ODOMETRY_DIAGNOSTICS_LOG",
    "ODOMETRY_DIAGNOSTICS_UNIT",
    "PERCEPTION_DIAGNOSTICS_LABELS",
    "PERCEPTION_DIAGNOSTICS_LOG",
    "PERCEPTION_DIAGNOSTICS_UNIT",
    "POSE_MEASUREMENT_LABELS",
    "POSE_MEASUREMENT_UNIT",
    "SIGMA_LABELS",
    "SIGMA_UNIT",
    "STATE_LABELS",
    "STATE_UNIT",
    "TARGET_ESTIMATE_LABELS",
    "TARGET_ESTIMATE_LOG",
    "TARGET_ESTIMATE_UNIT",
    "TRUTH_LOG",
    "VO_DIAGNOSTICS_LABELS",
    "VO_DIAGNOSTICS_LOG",
    "VO_DIAGNOSTICS_UNIT",
]

# ---------------------------------------------------------------- the vehicle's state
#: The plant's state (labels :data:`STATE_LABELS`) and the odometry's estimate of it.
TRUTH_LOG = "plant.vehicle_state"
ESTIMATE_LOG = "odometry.vehicle_state_estimate"
STATE_UNIT = "SI (quaternion, m, rad/s, m/s)"

# ---------------------------------------------------------------- odometry
#: Layout of a pose measurement (``pose_measurement`` ports of every pose source, logged as
#: ``<source>.pose_measurement``): capture time s, q_WB (w, x, y, z), p_WB m, position std m,
#: attitude std rad, valid (0/1), sequence number (increments with each new measurement).
POSE_MEASUREMENT_LABELS = [
    "t_capture",
    "qw",
    "qx",
    "qy",
    "qz",
    "x",
    "y",
    "z",
    "sigma_p",
    "sigma_th",
    "valid",
    "seq",
]
POSE_MEASUREMENT_UNIT = "s, 1, m, m, rad, 1, count"

#: Entries of ``odometry.diagnostics``.
ODOMETRY_DIAGNOSTICS_LOG = "odometry.diagnostics"
ODOMETRY_DIAGNOSTICS_LABELS = [
    "n_accepted",
    "n_rejected",
    "n_bad_imu",
    "last_chi2",
    "sigma_position_m",
    "bax",
    "bay",
    "baz",
    "bgx",
    "bgy",
    "bgz",
    "last_capture_s",
]
ODOMETRY_DIAGNOSTICS_UNIT = "count, m, m/s^2, rad/s, s"

#: Labels of ``odometry.sigma`` (stds of the error state).
SIGMA_LABELS = [
    f"{block}{axis}" for block in ("p", "v", "th", "ba", "bg") for axis in ("x", "y", "z")
]
SIGMA_UNIT = "m, m/s, rad, m/s^2, rad/s"

#: Column labels of ``imu.imu_measurement`` (specific force m/s^2, angular rate rad/s, in B).
IMU_LABELS = ["fx", "fy", "fz", "wx", "wy", "wz"]
#: Column labels of ``imu.bias`` (true accelerometer then gyroscope bias, in B).
BIAS_LABELS = ["bax", "bay", "baz", "bgx", "bgy", "bgz"]
IMU_UNIT = "m/s^2, rad/s"

#: Entries of ``visual_odometry.diagnostics`` (status code: see ``odometry.vo.STATUS_CODES``;
#: ``takeoff_scale`` is the take-off's scale fit, applied or refused, NaN until it is made).
VO_DIAGNOSTICS_LOG = "visual_odometry.diagnostics"
VO_DIAGNOSTICS_LABELS = [
    "capture_s",
    "status",
    "n_tracked",
    "n_refound",
    "n_inliers",
    "reprojection_rms_px",
    "n_landmarks",
    "n_keyframes",
    "n_initialisations",
    "n_lost",
    "n_relocalised",
    "ms",
    "n_candidates",
    "scale_corrections",
    "scale_correction",
    "n_plane_frames",
    "takeoff_scale",
    "frames",
]
VO_DIAGNOSTICS_UNIT = "1"

# ---------------------------------------------------------------- perception
#: Entries of ``perception.target_estimate``.
TARGET_ESTIMATE_LOG = "perception.target_estimate"
TARGET_ESTIMATE_LABELS = ["x", "y", "z", "valid", "n_rays"]
TARGET_ESTIMATE_UNIT = "m, m, m, 1, count"

#: Entries of ``perception.diagnostics`` (counts; times in s and ms). ``image_time_s`` is the
#: capture time of the last processed image and ``pose_time_s`` the time its pose was sampled
#: (equal by construction: see ``systems.perception.Perception``).
PERCEPTION_DIAGNOSTICS_LOG = "perception.diagnostics"
PERCEPTION_DIAGNOSTICS_LABELS = [
    "image_time_s",
    "pose_time_s",
    "n_corners",
    "n_pairs_tried",
    "n_tracked",
    "n_ransac_inliers",
    "n_inliers",
    "n_points",
    "n_counted",
    "map_updated",
    "baseline_m",
    "target_detected",
    "target_inliers",
    "n_occupied",
    "n_obstacle",
    "n_ignored",
    "n_target",
    "ms_total",
    "ms_corners",
    "ms_matching",
    "ms_target",
    "frames",
    "cpu_ms_total",
    "target_searched",
    "target_roi",
    "n_pose_refused",
    "pose_sigma_position_m",
    "pose_sigma_attitude_rad",
    "n_carved",
    "n_mesh_triangles",
]
PERCEPTION_DIAGNOSTICS_UNIT = "s, count, m, ms (see labels)"
