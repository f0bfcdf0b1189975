"""hapticnav.analysis.outcome: a run that completed is judged on its task (the stop at the
target's safety distance, no collision, the clearance, the map, the ATE on its own odometry)."""

import pytest

from hapticnav.analysis.outcome import STOP_TOLERANCE_M, missed_targets, target_reached

T_S = 0.5


def _metrics(**changes):
    m = {
        "status": "completed",
        "collisions": 0,
        "min_clearance_m": 0.3,
        "final_target_distance_m": 0.49,
        "map_precision": 0.95,
        "map_recall": 0.7,
        "odometry_ate_m": 0.03,
        "target_error_m": 0.02,
    }
    m.update(changes)
    return m


@pytest.mark.parametrize(
    ("distance_m", "reached"),
    [(T_S, True), (T_S - 0.049, True), (T_S + 0.049, True), (T_S + 0.051, False),
     (T_S - 0.051, False), (4.725, False)],
)  # fmt: skip
def test_the_target_is_reached_only_at_the_safety_distance(distance_m, reached):
    assert target_reached(distance_m, T_S) is reached
    assert STOP_TOLERANCE_M == 0.05


def test_a_run_that_met_every_target_misses_none():
    assert missed_targets(_metrics(), safety_distance_m=T_S, judge_ate=True) == []


def test_a_completed_run_far_from_the_target_is_not_a_success():
    """The vision-only seed-1 run: completed, no collision, 4.725 m from the target."""
    missed = missed_targets(
        _metrics(final_target_distance_m=4.725, map_precision=0.890), safety_distance_m=T_S
    )
    assert missed == ["final distance 4.725 m", "precision 0.890"]


@pytest.mark.parametrize(
    ("changes", "phrase"),
    [
        ({"status": "failed"}, "failed"),
        ({"collisions": 3}, "3 contact samples"),
        ({"min_clearance_m": 0.05}, "clearance 0.050 m"),
        ({"map_recall": 0.4}, "recall 0.400"),
        ({"final_target_distance_m": float("nan")}, "final distance nan m"),
        ({"final_target_distance_m": None}, "final distance - m"),
        ({"odometry_ate_m": 0.06}, "ATE 0.060 m"),
        ({"odometry_ate_m": None}, "ATE - m"),
        ({"target_error_m": 0.141}, "target error 0.141 m"),
        ({"target_error_m": float("nan")}, "target error nan m"),
        ({"target_error_m": None}, "target error - m"),
    ],
)
def test_each_missed_target_is_named(changes, phrase):
    assert missed_targets(_metrics(**changes), safety_distance_m=T_S, judge_ate=True) == [phrase]


def test_the_ate_and_the_map_are_judged_only_when_asked():
    m = _metrics(odometry_ate_m=0.2, map_precision=None, map_recall=None, target_error_m=None)
    assert missed_targets(m, safety_distance_m=T_S, judge_map=False) == []
    # The target follows the map unless asked on its own (a room's map is not judged, the
    # camera's target is).
    missed = missed_targets(m, safety_distance_m=T_S, judge_map=False, judge_target=True)
    assert missed == ["target error - m"]
