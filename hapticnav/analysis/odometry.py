"""Odometry outputs of a run: TUM trajectory files and the odometry figures of ``metrics.json``.

:func:`write_tum_trajectories` writes ``trajectory_truth.tum`` / ``trajectory_estimate.tum``
(``timestamp tx ty tz qx qy qz qw``, readable by ``evo``) and :func:`odometry_metrics` the
figures of ``metrics.json``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hapticnav.diagram.signals import ESTIMATE_LOG, TRUTH_LOG, VO_DIAGNOSTICS_LOG
from hapticnav.systems.visual_odometry import VO_DIAGNOSTICS_LABELS


def _estimate(logs: dict):
    """(times, 13-vectors) of the estimate: the EKF's, or the truth without an EKF."""
    key = ESTIMATE_LOG if ESTIMATE_LOG in logs else TRUTH_LOG
    return logs.get(key + ".time"), logs.get(key)


def write_tum(path: Path, times, states) -> None:
    """Writes ``timestamp tx ty tz qx qy qz qw`` lines (TUM RGB-D format) of 13-vectors."""
    states = np.asarray(states)
    rows = np.column_stack([np.asarray(times), states[:, 4:7], states[:, 1:4], states[:, 0:1]])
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
    return np.asarray(t_est[:n]), np.linalg.norm(est[:n, 4:7] - truth[:n, 4:7], axis=1)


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
    diag = logs.get("odometry.diagnostics")
    if diag is not None and len(diag):
        metrics["odometry_poses_accepted"] = int(diag[-1, 0])
        metrics["odometry_poses_rejected"] = int(diag[-1, 1])
        metrics["odometry_imu_refused"] = int(diag[-1, 2])
    vo = logs.get(VO_DIAGNOSTICS_LOG)
    if vo is not None and len(vo):
        col = {name: i for i, name in enumerate(VO_DIAGNOSTICS_LABELS)}
        metrics["vo_initialisations"] = int(vo[-1, col["n_initialisations"]])
        metrics["vo_reinitialisations"] = max(0, int(vo[-1, col["n_initialisations"]]) - 1)
        metrics["vo_tracking_lost"] = int(vo[-1, col["n_lost"]])
        metrics["vo_relocalisations"] = int(vo[-1, col["n_relocalised"]])
        metrics["vo_keyframes"] = int(vo[-1, col["n_keyframes"]])
        metrics["vo_landmarks"] = int(vo[-1, col["n_landmarks"]])
    return metrics
