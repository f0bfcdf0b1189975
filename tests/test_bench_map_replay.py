"""benchmarks/bench_map_replay.py: its count of the map's phantoms (OBSTACLE cubes in free
space) against the scenario's true surfaces."""

import numpy as np
import pytest

from hapticnav.config.scenario import Scenario
from hapticnav.perception.occupancy import CubeState
from hapticnav.world.geometry import true_surface_keys
from hapticnav.world.oracle import ground_truth_map


def test_phantoms_are_the_obstacle_cubes_more_than_a_cube_from_every_surface(benchmark_module):
    module = benchmark_module("bench_map_replay")
    scenario = Scenario()
    occupancy = ground_truth_map(scenario)  # every true surface cube, OBSTACLE
    surface = true_surface_keys(scenario, occupancy.cube_size, both_sides=True)
    assert module.phantom_cubes(occupancy, surface) == 0
    # One cube off the surface is within the precision's tolerance; two cubes off is not.
    cylinder = next(o for o in scenario.obstacles if o.shape == "cylinder")
    y, z = cylinder.position_m[1], cylinder.position_m[2]
    keys = true_surface_keys(scenario, occupancy.cube_size)
    row = keys[(keys[:, 1] == int(np.floor(y / 0.1))) & (keys[:, 2] == int(np.floor(z / 0.1)))]
    front = row[np.argmin(row[:, 0])]  # the cylinder's surface cube facing -x on its axis' row
    near = occupancy.key_centers(front - [1, 0, 0])
    far = occupancy.key_centers(
        np.array([front - [2, 0, 0], front - [8, 0, 0], front - [8, 0, -1]])
    )
    occupancy.set_state(near, CubeState.OBSTACLE)
    assert module.phantom_cubes(occupancy, surface) == 0
    occupancy.set_state(far, CubeState.OBSTACLE)
    assert module.phantom_cubes(occupancy, surface) == 3
    occupancy.set_state(far[1:], CubeState.OCCUPIED)  # OCCUPIED cubes do not repel: not counted
    assert module.phantom_cubes(occupancy, surface) == 1


def test_replay_poses_take_out_one_part_of_the_estimates_error(benchmark_module):
    module = benchmark_module("bench_map_replay")
    truth = np.array([1.0, 0, 0, 0, 1.0, 2.0, 3.0] + [0.0] * 6)
    half = np.sqrt(0.5)
    estimate = np.array([half, 0, 0, half, 1.1, 2.2, 3.3] + [0.5] * 6)
    sigma = (0.01, 0.002)
    state, s = module.replay_poses(estimate, truth, sigma, "estimate")
    assert np.array_equal(state, estimate) and s == sigma
    state, s = module.replay_poses(estimate, truth, sigma, "truth")
    assert np.array_equal(state, truth) and s == (0.0, 0.0)  # an exact pose: no sigma
    state, s = module.replay_poses(estimate, truth, sigma, "true-position")
    assert np.array_equal(state[4:7], truth[4:7]) and np.array_equal(state[:4], estimate[:4])
    assert s == sigma
    state, s = module.replay_poses(estimate, truth, sigma, "true-attitude")
    assert np.array_equal(state[:4], truth[:4]) and np.array_equal(state[4:7], estimate[4:7])
    assert np.array_equal(estimate[:4], [half, 0, 0, half])  # the logged rows are not touched
    with pytest.raises(ValueError, match="true-position"):
        module.replay_poses(estimate, truth, sigma, "mocap")
