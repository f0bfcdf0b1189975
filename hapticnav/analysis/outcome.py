"""Whether a run met the experiment's outcome targets (no Drake).

A run's ``status`` says how the simulation ended (``completed``: it reached its duration with
no monitor stopping it); it says nothing of the task. The paper's experiment ends with the
vehicle stopped at the target's safety distance (Experiments: 50 cm in front of the target),
so a run that completes with the vehicle metres away, or that hit an obstacle, completed and
failed its task. :func:`missed_targets` names every target a run's ``metrics.json`` figures
miss; ``metrics.json`` carries the stop's verdict as ``target_reached``.
"""

from __future__ import annotations

import math

#: The final distance to the target may differ from the safety distance by this much, m.
STOP_TOLERANCE_M = 0.05
#: Least clearance to any obstacle or wall, m.
MIN_CLEARANCE_M = 0.10
#: The map's precision and recall at the end of the inspection.
MIN_MAP_PRECISION = 0.9
MIN_MAP_RECALL = 0.5
#: The odometry's ATE bound when the vehicle flies on its own odometry (vision only), m.
MAX_ATE_M = 0.05
#: The target's localisation error bound, m (a target never localised misses it).
MAX_TARGET_ERROR_M = 0.10


def target_reached(final_distance_m: float, safety_distance_m: float) -> bool:
    """Whether the vehicle ended ``safety_distance_m +- STOP_TOLERANCE_M`` from the target."""
    return bool(abs(final_distance_m - safety_distance_m) <= STOP_TOLERANCE_M)


def _fmt(value) -> str:
    return "-" if value is None else f"{value:.3f}"


def missed_targets(
    metrics: dict,
    *,
    safety_distance_m: float,
    judge_ate: bool = False,
    judge_map: bool = True,
    judge_target: bool | None = None,
) -> list[str]:
    """One short phrase per outcome target ``metrics`` (a run's ``metrics.json``) misses; an
    empty list for a run that met them all. A figure that is absent misses its target.

    The targets: status ``completed``, no collision, clearance >= :data:`MIN_CLEARANCE_M`, the
    final distance within :data:`STOP_TOLERANCE_M` of ``safety_distance_m``; with
    ``judge_map`` the map's precision and recall (a run on the oracle map has neither); with
    ``judge_target`` (default: as ``judge_map``; the camera's localisation of the target) the
    target error <= :data:`MAX_TARGET_ERROR_M`; with ``judge_ate`` (the vehicle's own
    odometry) the ATE <= :data:`MAX_ATE_M`.
    """
    if judge_target is None:
        judge_target = judge_map
    missed = []
    status = metrics.get("status")
    if status != "completed":
        missed.append(str(status))
    collisions = metrics.get("collisions")
    if collisions != 0:
        missed.append(f"{'?' if collisions is None else collisions} contact samples")
    clearance = metrics.get("min_clearance_m")
    if not (clearance is not None and clearance >= MIN_CLEARANCE_M):
        missed.append(f"clearance {_fmt(clearance)} m")
    final = metrics.get("final_target_distance_m")
    if not (
        final is not None and math.isfinite(final) and target_reached(final, safety_distance_m)
    ):
        missed.append(f"final distance {_fmt(final)} m")
    if judge_map:
        precision, recall = metrics.get("map_precision"), metrics.get("map_recall")
        if not (precision is not None and precision >= MIN_MAP_PRECISION):
            missed.append(f"precision {_fmt(precision)}")
        if not (recall is not None and recall >= MIN_MAP_RECALL):
            missed.append(f"recall {_fmt(recall)}")
    if judge_target:
        error = metrics.get("target_error_m")
        if not (error is not None and math.isfinite(error) and error <= MAX_TARGET_ERROR_M):
            missed.append(f"target error {_fmt(error)} m")
    if judge_ate:
        ate = metrics.get("odometry_ate_m")
        if not (ate is not None and ate <= MAX_ATE_M):
            missed.append(f"ATE {_fmt(ate)} m")
    return missed
