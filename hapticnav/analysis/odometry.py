"""Odometry outputs of a run: TUM trajectory files and the odometry figures of ``metrics.json``.

:func:`write_tum_trajectories` writes ``trajectory_truth.tum`` / ``trajectory_estimate.tum``
(``timestamp tx ty tz qx qy qz qw``, readable by ``evo``) and :func:`odometry_metrics` the
figures of ``metrics.json``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hapticnav.common.labels import STATE_LABELS, XYZ, column_index
from hapticnav.common.run_schema import (
    ESTIMATE_LOG,
    ODOMETRY_DIAGNOSTICS_LABELS,
    ODOMETRY_DIAGNOSTICS_LOG,
    POSE_MEASUREMENT_LABELS,
    TRUTH_LOG,
    VO_DIAGNOSTICS_LABELS,
    VO_DIAGNOSTICS_LOG,
)


def _estimate(logs: dict):
    """(times, 13-vectors) of the estimate: the EKF's, or the truth without an EKF."""
    key = ESTIMATE_LOG if ESTIMATE_LOG in logs else TRUTH_LOG
    return logs.get(key + ".time"), logs.get(key)


def write_tum(path: Path, times, states) -> None:
    """Writes ``timestamp tx ty tz qx qy qz qw`` lines (TUM RGB-D format) of 13-vectors."""
    states = np.asarray(states)
    p = states[:, column_index(STATE_LABELS, *XYZ)]
    q_xyz = states[:, column_index(STATE_LABELS, "qx", "qy", "qz")]
    q_w = states[:, column_index(STATE_LABELS, "qw")]
    rows = np.column_stack([np.asarray(times), p, q_xyz, q_w])
    np.savetxt(path, rows, fmt="%.6f", header="timestamp tx ty tz qx qy qz qw", comments="# ")


def read_tum(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(times (N,), rows (N, 7) [tx ty tz qx qy qz qw]) of a TUM file."""
    data = np.loadtxt(path, comments="#", ndmin=2)
    return data[:, 0], data[:, 1:8]


def write_tum_trajectories(out_dir: Path, logs: dict) -> list[Path]:
    """``trajectory_truth.tum`` and ``trajectory_estimate.tum`` in ``out_dir`` (if logged)."""
    written = []
    truth = logs.get(TRUTH_LOG)
    t_est, est = _estimate(logs)
    if truth is None or est is None or not len(truth) or not len(est):
        return written
    for name, times, states in (
        ("trajectory_truth.tum", logs[TRUTH_LOG + ".time"], truth),
        ("trajectory_estimate.tum", t_est, est),
    ):
        path = Path(out_dir) / name
        write_tum(path, times, states)
        written.append(path)
    return written


def position_errors(logs: dict) -> tuple[np.ndarray, np.ndarray]:
    """(times, |p_est - p_true|) at the logged samples (same logger rate)."""
    truth = logs.get(TRUTH_LOG)
    t_est, est = _estimate(logs)
    n = min(len(truth), len(est))
    position = column_index(STATE_LABELS, *XYZ)
    return np.asarray(t_est[:n]), np.linalg.norm(est[:n, position] - truth[:n, position], axis=1)


def odometry_metrics(logs: dict) -> dict:
    """``odometry_ate_m`` (RMS position error, no alignment: the start pose is known),
    ``odometry_final_error_m``, ``odometry_max_error_m``; with an EKF the pose counts;
    with the VO its (re)initialisations and lost-tracking frames."""
    metrics = {}
    truth = logs.get(TRUTH_LOG)
    _, est = _estimate(logs)
    if truth is None or est is None or not len(truth) or not len(est):
        return metrics
    _, err = position_errors(logs)
    metrics["odometry_ate_m"] = float(np.sqrt(np.mean(err**2)))
    metrics["odometry_final_error_m"] = float(err[-1])
    metrics["odometry_max_error_m"] = float(err.max())
    diag = logs.get(ODOMETRY_DIAGNOSTICS_LOG)
    if diag is not None and len(diag):
        last = dict(zip(ODOMETRY_DIAGNOSTICS_LABELS, diag[-1], strict=True))
        metrics["odometry_poses_accepted"] = int(last["n_accepted"])
        metrics["odometry_poses_rejected"] = int(last["n_rejected"])
        metrics["odometry_imu_refused"] = int(last["n_bad_imu"])
    vo = logs.get(VO_DIAGNOSTICS_LOG)
    if vo is not None and len(vo):
        last = dict(zip(VO_DIAGNOSTICS_LABELS, vo[-1], strict=True))
        metrics["vo_initialisations"] = int(last["n_initialisations"])
        metrics["vo_reinitialisations"] = max(0, int(last["n_initialisations"]) - 1)
        metrics["vo_tracking_lost"] = int(last["n_lost"])
        metrics["vo_relocalisations"] = int(last["n_relocalised"])
        metrics["vo_plane_frames"] = int(last["n_plane_frames"])
        metrics["vo_keyframes"] = int(last["n_keyframes"])
        metrics["vo_landmarks"] = int(last["n_landmarks"])
        metrics["vo_scale_corrections"] = int(last["scale_corrections"])
        metrics["vo_scale_correction"] = float(last["scale_correction"])
        if np.isfinite(last["takeoff_scale"]):
            metrics["vo_takeoff_scale"] = float(last["takeoff_scale"])
        scale = vo_map_scale(logs)
        if np.isfinite(scale):
            metrics["vo_map_scale"] = scale
    return metrics


#: The VO's pose measurements in the logs (the ``visual_odometry`` block's output).
VO_POSE_LOG = "visual_odometry.pose_measurement"


def vo_map_scale(logs: dict) -> float:
    """The scale of the VO's map against the truth over a run: the least-squares ratio of the
    VO's body displacements from its first pose after the first initialisation to the
    truth's at the same capture times (1 for a metric map; a map short by 3 % reads 0.97),
    NaN without the VO's poses or with under 0.5 m of motion. Its error times the distance
    from the start is the position error a map of the wrong scale leaves (docs/odometry.md)."""
    pose, diag = logs.get(VO_POSE_LOG), logs.get(VO_DIAGNOSTICS_LOG)
    truth, t_truth = logs.get(TRUTH_LOG), logs.get(TRUTH_LOG + ".time")
    if pose is None or diag is None or truth is None or not len(pose) or not len(diag):
        return float("nan")
    n_init = diag[:, VO_DIAGNOSTICS_LABELS.index("n_initialisations")]
    if not np.any(n_init >= 1):
        return float("nan")
    t_init = diag[np.argmax(n_init >= 1), VO_DIAGNOSTICS_LABELS.index("capture_s")]
    labels = POSE_MEASUREMENT_LABELS
    seq, valid = pose[:, labels.index("seq")], pose[:, labels.index("valid")]
    t_c = pose[:, labels.index("t_capture")]
    new = np.r_[True, np.diff(seq) != 0] & (valid > 0.5) & (t_c >= t_init)
    if np.count_nonzero(new) < 2:
        return float("nan")
    t_c = t_c[new]
    p_vo = pose[new][:, [labels.index(a) for a in XYZ]]
    position = column_index(STATE_LABELS, *XYZ)
    p_true = np.column_stack([np.interp(t_c, t_truth, truth[:, j]) for j in position])
    d_vo, d_true = p_vo - p_vo[0], p_true - p_true[0]
    if np.max(np.linalg.norm(d_true, axis=1)) < 0.5:
        return float("nan")
    return float(np.sum(d_vo * d_true) / np.sum(d_true * d_true))
