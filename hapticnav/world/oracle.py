"""The oracle occupancy map of a scenario (no Drake): what a perfect perception would map."""

from __future__ import annotations

import numpy as np

from hapticnav.perception.occupancy import CubeState, OccupancyMap, OccupancyParams
from hapticnav.world.geometry import obstacle_pose, true_surface_keys


def ground_truth_map(scenario, params: OccupancyParams | None = None) -> OccupancyMap:
    """The scenario's obstacles voxelised as OBSTACLE, the target's cube as TARGET.

    OBSTACLE cubes are the obstacles' *surface* cubes at ``params.cube_size_m``
    (:func:`hapticnav.world.geometry.true_surface_keys`: box faces, cylinder side and caps), as a
    perfect perception would map them; the inside of an obstacle stays FREE (the vision force
    acts from the surface). With ``scenario.target.enabled`` the cube containing
    ``target.position_m`` is TARGET (no IGNORED cubes: there are no observation rays).
    """
    params = params if params is not None else OccupancyParams()
    if not isinstance(params, OccupancyParams):
        raise ValueError(f"params must be OccupancyParams; got {type(params)}")
    occupancy = OccupancyMap(params)
    for i, obstacle in enumerate(scenario.obstacles):
        if obstacle.shape not in ("box", "cylinder"):
            raise ValueError(
                f"scenario.obstacles[{i}].shape must be 'box' or 'cylinder'; got {obstacle.shape!r}"
            )
        obstacle_pose(obstacle)  # checks position_m / rpy_deg
    keys = true_surface_keys(scenario, occupancy.cube_size)
    if len(keys):
        occupancy.set_state(occupancy.key_centers(keys), CubeState.OBSTACLE, 0.0)
    if scenario.target.enabled:
        target = np.asarray(scenario.target.position_m, dtype=float)
        occupancy.set_target(target, np.zeros((0, 3)), np.zeros((0, 3)), 0.0)
    return occupancy
