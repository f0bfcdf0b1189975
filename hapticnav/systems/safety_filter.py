"""The ``safety_filter``: the passive velocity limit of the virtual slave towards the nearest
mapped obstacles and the room's walls (the geofence)."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem

from hapticnav.perception.occupancy import CubeState, OccupancyMap
from hapticnav.systems.held import declare_periodic_update
from hapticnav.teleop.safety import MAX_PLANES, SafetyParams, SafetyPlanes, limits_from_planes


class SafetyFilter(LeafSystem):
    """Half-spaces ``n_i . v_v <= gamma max(d_i - d_safe, 0)`` for the virtual slave.

    .. pydrake_system::

        name: safety_filter
        input_ports:
        - map (optional)
        - x_v
        output_ports:
        - safety_limits
        - min_barrier

    The maths is :mod:`hapticnav.teleop.safety`. At ``params.rate_hz`` (default 100 Hz) the
    planes are recomputed from the map's OBSTACLE cubes nearest to the slave and from the
    geofence (the room's walls, floor and ceiling); between refreshes the limits are evaluated
    at the slave's current position, so the barrier is exact for a plane at the slave's rate.

    - ``map`` (abstract, optional): an ``OccupancyMap`` (anything with ``centers(state)``);
      unconnected = the geofence alone.
    - ``x_v`` (3): the virtual slave's position, m (its state output: no algebraic loop).
    - ``safety_limits`` (``4 MAX_PLANES``): rows ``[n_x, n_y, n_z, c]``, the limit
      ``n . v <= c`` (m/s) towards each surface; unused rows are zero. Connect it to both
      ``virtual_slave.safety_limits`` and ``passivity_supervisor.safety_limits``.
    - ``min_barrier`` (1): the smallest ``d_i - d_safe`` over the planes in use, m (inf-free:
      ``activation_distance_m`` when none is near).

    Args:
        params: scenario ``safety``.
        room_size_m: the room's inner size (the geofence), or None.
        cube_size_m: the map's cube edge, m.
        yaw_rad: the vehicle's held yaw, rad.
    """

    def __init__(self, *, params: SafetyParams, room_size_m=None, cube_size_m=0.1, yaw_rad=0.0):
        super().__init__()
        self.set_name("safety_filter")
        self._planes = SafetyPlanes(
            params, room_size_m=room_size_m, cube_size_m=cube_size_m, yaw_rad=yaw_rad
        )
        self._activation = float(params.activation_distance_m)
        self._map = self.DeclareAbstractInputPort("map", AbstractValue.Make(OccupancyMap()))
        self._x = self.DeclareVectorInputPort("x_v", 3)
        self._state = self.DeclareDiscreteState(4 * MAX_PLANES)
        self.DeclareVectorOutputPort("safety_limits", 4 * MAX_PLANES, self._calc_limits)
        self.DeclareVectorOutputPort("min_barrier", 1, self._calc_min_barrier)
        declare_periodic_update(self, params.rate_hz, self._update)
        self._empty = np.zeros((0, 3))
        self._key = None
        self._obstacles = self._empty
        self._rows = np.zeros((MAX_PLANES, 4))

    @property
    def planes(self) -> SafetyPlanes:
        """The wrapped maths."""
        return self._planes

    def _obstacle_centers(self, context) -> np.ndarray:
        if not self._map.HasValue(context):
            return self._empty
        occupancy = self._map.Eval(context)
        if not hasattr(occupancy, "centers"):
            return self._empty
        size = len(occupancy) if hasattr(occupancy, "__len__") else None
        key = (type(occupancy), getattr(occupancy, "version", None), size)
        if key[1] is None or key != self._key:
            centers = occupancy.centers(CubeState.OBSTACLE)
            self._obstacles = np.asarray(centers, float).reshape(-1, 3)
            self._key = key
        return self._obstacles

    def _load(self, context) -> None:
        self._planes.planes[:] = context.get_discrete_state(self._state).get_value().reshape(-1, 4)

    def _update(self, context, discrete_state):
        planes = self._planes.update(self._x.Eval(context), self._obstacle_centers(context))
        discrete_state.get_mutable_vector(self._state).set_value(planes.reshape(-1))

    def _calc_limits(self, context, output: BasicVector):
        planes = context.get_discrete_state().get_value(self._state).reshape(-1, 4)
        rows = limits_from_planes(planes, self._x.Eval(context), self._planes.gamma, self._rows)
        output.SetFromVector(rows.reshape(-1))

    def _calc_min_barrier(self, context, output: BasicVector):
        self._load(context)
        h = self._planes.barriers(self._x.Eval(context))
        output.SetAtIndex(0, float(min(np.min(h), self._activation)))
