"""The ``map_source`` for ``map_source: ground_truth``: the oracle occupancy map of the room."""

from __future__ import annotations

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from hapticnav.perception.occupancy import OccupancyMap, OccupancyParams
from hapticnav.world.oracle import ground_truth_map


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
