import numpy as np
import pytest
from pydrake.common.value import AbstractValue

from hapticnav.perception.occupancy import CubeState, OccupancyMap
from hapticnav.systems.vision_force import VisionForce
from hapticnav.teleop.forcefield import VisionForceParams, sigmoid


class DuckMap:
    """A tiny stand-in with the OccupancyMap query API."""

    def __init__(self, obstacles, target):
        self._c = {2: np.asarray(obstacles, float).reshape(-1, 3),
                   4: np.asarray(target, float).reshape(-1, 3)}  # fmt: skip
        self.version = 0
        self.cube_size = 0.1

    def centers(self, state):
        return self._c.get(int(state), np.zeros((0, 3)))


@pytest.mark.parametrize("kind", ["occupancy", "duck"])
def test_field_from_map(kind, step):
    params = VisionForceParams()
    vf = VisionForce(params=params)
    assert vf.get_name() == "vision_force"
    c = vf.CreateDefaultContext()
    obstacle, target = np.array([0.05, 0.05, 0.05]), np.array([3.05, 0.05, 0.05])
    if kind == "occupancy":
        m = OccupancyMap()
        m.set_state(obstacle[None], CubeState.OBSTACLE)
        m.set_state(target[None], CubeState.TARGET)
        np.testing.assert_allclose(m.centers(CubeState.OBSTACLE), obstacle[None])
    else:
        m = DuckMap(obstacle, target)
    vf.GetInputPort("map").FixValue(c, AbstractValue.Make(m))
    p = obstacle + [0.0, 0.6, 0.0]  # 0.6 m from the obstacle, 3.05 m from the target
    vf.GetInputPort("p_WR").FixValue(c, p)
    step(vf, c)
    F_rep = vf.GetOutputPort("F_repulsive").Eval(c)
    np.testing.assert_allclose(F_rep, [0, sigmoid(0.6, 15.0, params.repulsive_shape), 0])
    r = p - target
    d = np.linalg.norm(r)
    F_att = vf.GetOutputPort("F_attractive").Eval(c)
    assert params.safety_distance_m < d < params.attraction_split_distance_m  # the near branch
    k_a = params.attractive_gain_N
    np.testing.assert_allclose(F_att, -sigmoid(d, k_a, params.near_attractive_shape) * r / d)
    np.testing.assert_allclose(vf.GetOutputPort("F_V").Eval(c), F_rep + F_att)
    assert vf.GetOutputPort("n_obstacles_acting").Eval(c)[0] == 1.0


def test_attracts_to_the_localised_target_point_not_the_cube_centre(step):
    params = VisionForceParams()
    vf = VisionForce(params=params)
    c = vf.CreateDefaultContext()
    m = OccupancyMap()
    target = np.array([4.49, 0.7, 1.2])  # its cube's centre is (4.45, 0.75, 1.25)
    m.set_target(target, np.zeros((0, 3)), np.zeros((0, 3)), 0.0)
    np.testing.assert_allclose(m.target_point(), target)
    vf.GetInputPort("map").FixValue(c, AbstractValue.Make(m))
    p = target + [-2.0, 0.0, 0.0]
    vf.GetInputPort("p_WR").FixValue(c, p)
    step(vf, c)
    F_att = vf.GetOutputPort("F_attractive").Eval(c)
    # Exactly along +x, towards the point (the cube centre would tilt it by ~2 deg).
    expected = sigmoid(2.0, params.attractive_gain_N, params.near_attractive_shape)
    np.testing.assert_allclose(F_att, [expected, 0.0, 0.0], atol=1e-12)
    # A copy keeps the point; clearing the target drops it.
    np.testing.assert_allclose(m.copy().target_point(), target)
    m.clear_target()
    assert m.target_point() is None


def test_unconnected_map_is_empty(step):
    vf = VisionForce(params=VisionForceParams())
    c = vf.CreateDefaultContext()
    vf.GetInputPort("p_WR").FixValue(c, [0.0, 0.0, 0.0])
    step(vf, c)
    assert np.all(vf.GetOutputPort("F_V").Eval(c) == 0.0)


def test_map_changes_are_seen(step):
    vf = VisionForce(params=VisionForceParams())
    c = vf.CreateDefaultContext()
    m = OccupancyMap()
    m.set_state(np.array([[0.05, 0.05, 0.05]]), CubeState.OBSTACLE)
    vf.GetInputPort("map").FixValue(c, AbstractValue.Make(m))
    vf.GetInputPort("p_WR").FixValue(c, [0.05, 0.55, 0.05])
    step(vf, c)
    assert vf.GetOutputPort("n_obstacles_acting").Eval(c)[0] == 1.0
    m.set_state(np.array([[0.05, 1.05, 0.05]]), CubeState.OBSTACLE)  # version moves
    vf.GetInputPort("map").FixValue(c, AbstractValue.Make(m))
    step(vf, c)
    assert vf.GetOutputPort("n_obstacles_acting").Eval(c)[0] == 2.0
    assert abs(vf.GetOutputPort("F_repulsive").Eval(c)[1]) < 1e-12  # symmetric: cancels
