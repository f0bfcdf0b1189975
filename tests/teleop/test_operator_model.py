import numpy as np
import pytest

from hapticnav.common.errors import ConfigError
from hapticnav.teleop.operator_model import (
    OperatorModel,
    OperatorParams,
    OperatorSegment,
    segments_from_waypoints,
)


def _params(**kw):
    segments = [
        OperatorSegment(
            t_start_s=1.0, t_end_s=3.0, p_des_start_m=[0, 0, 0], p_des_end_m=[0.04, -0.02, 0]
        ),
        OperatorSegment(t_start_s=3.0, t_end_s=4.0, hand_on=False, haptic_on=False),
    ]
    return OperatorParams(segments=segments, **kw)


def test_schedule_interpolates_and_hands_off():
    model = OperatorModel(_params())
    p, haptic = model.schedule(2.0)  # halfway through the first segment
    np.testing.assert_allclose(p, [0.02, -0.01, 0.0], atol=1e-15)
    assert haptic
    assert model.schedule(3.5) == (None, False)  # hands off, feedback off
    assert model.schedule(0.5) == (None, True)  # outside: hands off, default feedback
    assert model.schedule(4.0)[0] is None  # t_end is exclusive


def test_impedance_force_hand_computed_and_saturated():
    model = OperatorModel(_params(stiffness_N_per_m=200.0, damping_N_s_per_m=8.0))
    out = np.zeros(3)
    f = model.force(np.array([0.02, 0, 0]), [0.01, 0, 0], [0.1, 0, 0], out)
    np.testing.assert_allclose(f, [200 * 0.01 - 8 * 0.1, 0, 0], rtol=1e-14)
    assert np.all(model.force(None, [0.01, 0, 0], [0.1, 0, 0], out) == 0.0)
    f = model.force(np.array([1.0, 1.0, 0]), [0, 0, 0], [0, 0, 0], out)  # 283 N raw
    assert np.linalg.norm(f) == pytest.approx(20.0, rel=1e-14)
    np.testing.assert_allclose(f[0], f[1])


def test_waypoints_helper():
    segs = segments_from_waypoints(
        [(0, [0, 0, 0]), (1, [0.04, 0, 0]), (5, [0.04, 0, 0]), (5, None), (8, None)]
    )
    assert [(s.t_start_s, s.t_end_s, s.hand_on) for s in segs] == [
        (0, 1, True),
        (1, 5, True),
        (5, 8, False),
    ]
    assert segs[0].p_des_end_m == [0.04, 0, 0]
    OperatorParams(segments=segs).validate("operator")


def test_validation_names_the_field():
    bad = _params()
    bad.segments[1].t_start_s = 2.0  # overlaps the first one
    with pytest.raises(ConfigError, match=r"operator\.segments\[1\]\.t_start_s"):
        bad.validate("operator")
    bad = _params(stiffness_N_per_m=-1.0)
    with pytest.raises(ConfigError, match=r"operator\.stiffness_N_per_m: got -1.0"):
        bad.validate("operator")
    bad = _params()
    bad.segments[0].p_des_end_m = [0.0, 1.0]
    with pytest.raises(ConfigError, match=r"segments\[0\]\.p_des_end_m"):
        bad.validate("operator")


def _goal_directed(**kw):
    segments = [
        OperatorSegment(
            t_start_s=1.0,
            t_end_s=3.0,
            p_des_start_m=[0, 0, 0],
            p_des_end_m=[0.04, 0, 0],
            until_pull_N=0.5,
            max_extension_s=2.0,
        ),
    ]
    return OperatorParams(segments=segments, **kw)


def test_a_goal_directed_segment_holds_its_end_target_until_released():
    model = OperatorModel(_goal_directed())
    # Not released: the end target is held through the extension window [3, 5).
    p, haptic = model.schedule(4.0, released=[False])
    np.testing.assert_array_equal(p, [0.04, 0.0, 0.0])
    assert haptic
    assert model.schedule(5.0, released=[False])[0] is None  # the longest extension is over
    # Released (the pull was felt), or no state given: the segment ends at t_end_s.
    assert model.schedule(4.0, released=[True])[0] is None
    assert model.schedule(3.0)[0] is None
    # The decisions: from one reaction time before t_end_s to the end of the extension.
    assert model.deciding(2.85) == []
    assert model.deciding(2.9) == [0]
    assert model.deciding(4.99) == [0]
    assert model.deciding(5.0) == []
    assert model.pulled(0, [0.3, 0.4, 0.0])  # |F| = 0.5 N
    assert not model.pulled(0, [0.3, 0.39, 0.0])


@pytest.mark.parametrize(
    "segment, message",
    [
        (dict(hand_on=False, until_pull_N=0.5, max_extension_s=1.0), "until_pull_N.*hands-off"),
        (dict(until_pull_N=0.5, max_extension_s=0.0), "max_extension_s.*> 0"),
        (dict(until_pull_N=-1.0), "until_pull_N"),
    ],
)
def test_goal_directed_segment_validation(segment, message):
    params = OperatorParams(segments=[OperatorSegment(t_start_s=0.0, t_end_s=1.0, **segment)])
    with pytest.raises(ConfigError, match=message):
        params.validate()


def test_an_extension_may_not_overlap_the_next_segment():
    params = _goal_directed()
    params.segments.append(OperatorSegment(t_start_s=4.0, t_end_s=6.0, hand_on=False))
    with pytest.raises(ConfigError, match=r"segments\[1\].t_start_s.*5.0"):
        params.validate()
