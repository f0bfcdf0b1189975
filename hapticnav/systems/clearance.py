"""The ``clearance_monitor``: ground-truth clearance from SceneGraph's signed distances."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import GeometryId, QueryObject
from pydrake.systems.framework import LeafSystem


class ClearanceMonitor(LeafSystem):
    """Minimum signed distance between the vehicle's collision box and any obstacle or wall.

    .. pydrake_system::

        name: clearance_monitor
        input_ports:
        - geometry_query
        output_ports:
        - clearance

    At ``rate_hz`` it asks SceneGraph for the signed distances of all geometry pairs closer than
    ``max_distance_m`` and keeps those between a vehicle geometry and an obstacle or wall; the
    floor is excluded (the vehicle takes off from it and lands on it, so floor contact is not a
    collision). Distances beyond ``max_distance_m`` are reported as ``max_distance_m``.

    ``clearance`` (3): ``[current clearance m, minimum so far m, number of updates with
    penetration (clearance < 0)]``, held as discrete state.

    Args:
        vehicle_ids: collision geometries of the vehicle.
        excluded_ids: geometries not counted (the floor).
        rate_hz: update rate, Hz.
        max_distance_m: distance cut-off, m.
    """

    def __init__(
        self,
        *,
        vehicle_ids: list[GeometryId],
        excluded_ids: list[GeometryId],
        rate_hz: float,
        max_distance_m: float,
    ):
        super().__init__()
        self._vehicle = set(vehicle_ids)
        self._excluded = set(excluded_ids)
        self._max = float(max_distance_m)
        self._query = self.DeclareAbstractInputPort("geometry_query", _query_model())
        self._state = self.DeclareDiscreteState(np.array([self._max, self._max, 0.0]))
        self.DeclareStateOutputPort("clearance", self._state)
        self.DeclarePeriodicDiscreteUpdateEvent(
            period_sec=1.0 / rate_hz, offset_sec=0.0, update=self._update
        )

    def _update(self, context, discrete_state):
        query = self._query.Eval(context)
        d = self._max
        for pair in query.ComputeSignedDistancePairwiseClosestPoints(self._max):
            a, b = pair.id_A, pair.id_B
            if (a in self._vehicle) == (b in self._vehicle):
                continue
            other = b if a in self._vehicle else a
            if other in self._excluded:
                continue
            d = min(d, pair.distance)
        old = context.get_discrete_state(self._state).get_value()
        discrete_state.set_value(
            self._state, np.array([d, min(old[1], d), old[2] + (1.0 if d < 0.0 else 0.0)])
        )


def _query_model():
    return AbstractValue.Make(QueryObject())
