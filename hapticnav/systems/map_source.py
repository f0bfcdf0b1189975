"""The ``map_source`` for ``map_source: ground_truth``: the oracle occupancy map of the room."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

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


class GroundTruthMapSource(LeafSystem):
    """A constant occupancy map of the scenario's obstacles and target (the oracle).

    .. pydrake_system::

        name: map_source
        output_ports:
        - map

    - ``map`` (abstract ``OccupancyMap``): :func:`ground_truth_map` of the scenario, the same
      type and port name as the ``perception`` block's ``map``, so ``vision_force`` takes
      either (scenario ``map_source: ground_truth`` or ``perception``). It never changes
      (``version`` is constant); it is computed once, at construction.

    Used by tests and ablations: the force field and the teleoperation loop with a perfect
    map, and the reference the perception map is scored against.

    Args:
        scenario: a ``hapticnav.config.scenario.Scenario`` (``obstacles``: shape "box" with
            ``size_m`` or "cylinder" with ``radius_m`` and ``length_m``, ``position_m``,
            ``rpy_deg``; ``target.enabled``, ``target.position_m``).
        params: the map parameters (cube size; default :class:`OccupancyParams`, 10 cm).
    """

    def __init__(self, *, scenario, params: OccupancyParams | None = None):
        super().__init__()
        self.set_name("map_source")
        self._map = ground_truth_map(scenario, params)
        self.DeclareAbstractOutputPort(
            "map",
            lambda: AbstractValue.Make(OccupancyMap(self._map.params)),
            self._calc_map,
            prerequisites_of_calc={self.nothing_ticket()},
        )

    @property
    def occupancy_map(self) -> OccupancyMap:
        """The map (the output's value)."""
        return self._map

    def _calc_map(self, context, output):
        output.set_value(self._map)
