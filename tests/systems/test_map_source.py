"""The ground-truth ``map_source``: the scenario's obstacle surfaces as OBSTACLE cubes."""

import numpy as np
import pytest

from hapticnav.config.scenario import load_scenario
from hapticnav.perception.groundtruth import map_precision_recall
from hapticnav.perception.occupancy import CubeState, OccupancyMap, OccupancyParams
from hapticnav.systems.map_source import GroundTruthMapSource, ground_truth_map
from hapticnav.world.geometry import true_surface_keys


def test_output_is_the_voxelised_room():
    scenario = load_scenario()
    source = GroundTruthMapSource(scenario=scenario)
    assert source.get_name() == "map_source"
    context = source.CreateDefaultContext()
    occupancy = source.GetOutputPort("map").Eval(context)
    assert isinstance(occupancy, OccupancyMap)
    counts = occupancy.counts()
    # Perfect by construction against the evaluation's truth.
    precision, recall = map_precision_recall(occupancy, true_surface_keys(scenario, 0.1))
    assert precision == 1.0 and recall == 1.0
    # Box 0.8 x 0.8 x 2 m: its surface spans the cubes of its outer shell (about 2 * (8*8 +
    # 8*20 * 2) = 768 for 10 cm cubes aligned with the box; boundaries can add a layer).
    box_centers = occupancy.centers(CubeState.OBSTACLE)
    on_box = np.all(np.abs(box_centers - [0.0, -1.5, 1.0]) <= [0.5, 0.5, 1.1], axis=1)
    assert 700 <= on_box.sum() <= 1300
    # Hollow: the box's centre is FREE; a point on its face is OBSTACLE.
    states = occupancy.states_at([[0.0, -1.5, 1.0], [-0.39, -1.5, 1.0]])
    assert states.tolist() == [CubeState.FREE, CubeState.OBSTACLE]
    # Cylinder (r = 0.3 m): surface cubes at the radius, none on the axis.
    cx, cy, cz = scenario.obstacles[1].position_m
    assert occupancy.states_at([[cx + 0.29, cy, cz]])[0] == CubeState.OBSTACLE
    assert occupancy.states_at([[cx, cy, cz]])[0] == CubeState.FREE
    # The target's cube.
    assert counts[CubeState.TARGET] == 1
    np.testing.assert_allclose(
        occupancy.centers(CubeState.TARGET)[0], scenario.target.position_m, atol=0.05 * np.sqrt(3)
    )
    # ... and the exact point, which the vision force attracts to.
    np.testing.assert_allclose(occupancy.target_point(), scenario.target.position_m)
    # Constant: the same version at a later time.
    context.SetTime(10.0)
    assert source.GetOutputPort("map").Eval(context).version == occupancy.version


def test_no_target_and_cube_size():
    scenario = load_scenario(overrides=["target.enabled=false"])
    fine = ground_truth_map(scenario, OccupancyParams(cube_size_m=0.05))
    coarse = ground_truth_map(scenario)
    assert fine.counts()[CubeState.TARGET] == 0
    assert fine.cube_size == 0.05
    # Surface cube counts scale with 1 / cube_size^2.
    ratio = fine.counts()[CubeState.OBSTACLE] / coarse.counts()[CubeState.OBSTACLE]
    assert 3.0 < ratio < 5.0


def test_bad_arguments():
    scenario = load_scenario()
    with pytest.raises(ValueError, match="params"):
        GroundTruthMapSource(scenario=scenario, params=0.1)
    scenario.obstacles[0].shape = "sphere"
    with pytest.raises(ValueError, match=r"obstacles\[0\]\.shape"):
        ground_truth_map(scenario)
