"""The ``vision_force``: the virtual force field of eq. (1) from the occupancy map."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from hapticnav.perception.occupancy import CubeState, OccupancyMap
from hapticnav.systems.held import declare_held_outputs, declare_periodic_update
from hapticnav.teleop.forcefield import ForceField, VisionForceParams


def _map_model_value() -> AbstractValue:
    """The abstract port's model: an empty ``OccupancyMap`` (any object with
    ``centers(state)`` is accepted on the port)."""
    return AbstractValue.Make(OccupancyMap())


class VisionForce(LeafSystem):
    """Mean sigmoid repulsion of the OBSTACLE cubes within d_t plus the TARGET's attraction.

    .. pydrake_system::

        name: vision_force
        input_ports:
        - map (optional)
        - p_WR
        output_ports:
        - F_V
        - F_repulsive
        - F_attractive
        - n_obstacles_acting

    Eq. (1) as :mod:`hapticnav.teleop.forcefield` reads it (``docs/design.md`` section 3)::

        F_V = (1/n) sum_{|r_ro,i| < d_t} f_o(p_r, p_o,i) + f_T(p_r, p_T)

    evaluated at ``params.rate_hz`` (default 100 Hz), vectorised over the map's cubes.

    - ``map`` (abstract, optional): a ``hapticnav.perception.occupancy.OccupancyMap`` (any object
      with ``centers(state) -> (N, 3)`` works); OBSTACLE cubes repel; the target attracts: the
      map's ``target_point()`` (the localised target) when it has one, else the mean of the
      TARGET cubes' centres. Unconnected = an empty map (no force). The cube centres are
      re-read when the map's ``version`` or size changes (a map without ``version`` is re-read
      at every tick).
    - ``p_WR`` (3): the vehicle's position in W, m.
    - ``F_V`` (3): the total vision force, N, in W. ``F_repulsive``, ``F_attractive`` (3 each):
      its two terms. ``n_obstacles_acting`` (1): n, the OBSTACLE cubes within d_t. All held
      between ticks.

    Walls and unmapped surfaces are not in eq. (1): the ``safety_filter`` (the geofence and a
    velocity limit towards the nearest OBSTACLE cubes) acts on the virtual slave beside it.

    Args:
        params: gains, distances and sigmoid shapes (scenario ``vision_force``).
    """

    def __init__(self, *, params: VisionForceParams):
        super().__init__()
        self.set_name("vision_force")
        self._field = ForceField(params)
        self._map = self.DeclareAbstractInputPort("map", _map_model_value())
        self._p = self.DeclareVectorInputPort("p_WR", 3)
        self._F, self._F_rep, self._F_att, self._n = declare_held_outputs(
            self, F_V=3, F_repulsive=3, F_attractive=3, n_obstacles_acting=1
        )
        declare_periodic_update(self, params.rate_hz, self._update)
        self._empty = np.zeros((0, 3))
        self._key = None
        self._cached = (self._empty, None)

    def _query(self, occupancy):
        # Drake may hand us a fresh clone of the same map at every tick (a ConstantValueSource's
        # output is recomputed when time moves): reuse the arrays while the map's type, version
        # and size are unchanged, instead of letting each clone rebuild its cache.
        size = len(occupancy) if hasattr(occupancy, "__len__") else None
        key = (type(occupancy), getattr(occupancy, "version", None), size)
        if key[1] is None or key != self._key:
            obstacles = np.asarray(occupancy.centers(CubeState.OBSTACLE), float).reshape(-1, 3)
            point = occupancy.target_point() if hasattr(occupancy, "target_point") else None
            if point is not None:
                target = np.asarray(point, float).reshape(3)
            else:
                targets = np.asarray(occupancy.centers(CubeState.TARGET), float).reshape(-1, 3)
                target = targets.mean(axis=0) if len(targets) else None
            self._key, self._cached = key, (obstacles, target)
        return self._cached

    @property
    def force_field(self) -> ForceField:
        """The wrapped maths."""
        return self._field

    def _update(self, context, discrete_state):
        obstacles, target = self._empty, None
        if self._map.HasValue(context):
            occupancy = self._map.Eval(context)
            if hasattr(occupancy, "centers"):
                obstacles, target = self._query(occupancy)
        F, F_rep, F_att, n = self._field(self._p.Eval(context), obstacles, target)
        discrete_state.get_mutable_vector(self._F).set_value(F)
        discrete_state.get_mutable_vector(self._F_rep).set_value(F_rep)
        discrete_state.get_mutable_vector(self._F_att).set_value(F_att)
        discrete_state.get_mutable_vector(self._n)[0] = n
