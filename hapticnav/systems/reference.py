"""The ``reference``: a scripted reference trajectory (``reference_source: scripted``)."""

from __future__ import annotations

from pydrake.systems.framework import LeafSystem

from hapticnav.control.trajectory import ScriptedLoop


class ScriptedReference(LeafSystem):
    """Outputs a scripted reference position, velocity and acceleration.

    .. pydrake_system::

        name: reference
        output_ports:
        - x_desired
        - v_desired
        - a_desired

    The path is :class:`hapticnav.control.trajectory.ScriptedLoop` (take-off, one elliptic loop
    through
    the room at constant speed, landing). Outputs are discrete state updated at ``rate_hz`` (the
    controller's rate), so the path is evaluated once per controller step.

    Args:
        path: the path.
        rate_hz: update rate in Hz.
    """

    def __init__(self, *, path: ScriptedLoop, rate_hz: float):
        super().__init__()
        self._path = path
        p0, v0, a0 = path.evaluate(0.0)
        self._x = self.DeclareDiscreteState(p0)
        self._v = self.DeclareDiscreteState(v0)
        self._a = self.DeclareDiscreteState(a0)
        self.DeclareStateOutputPort("x_desired", self._x)
        self.DeclareStateOutputPort("v_desired", self._v)
        self.DeclareStateOutputPort("a_desired", self._a)
        self.DeclarePeriodicDiscreteUpdateEvent(
            period_sec=1.0 / rate_hz, offset_sec=0.0, update=self._update
        )

    def _update(self, context, discrete_state):
        p, v, a = self._path.evaluate(context.get_time())
        discrete_state.set_value(self._x, p)
        discrete_state.set_value(self._v, v)
        discrete_state.set_value(self._a, a)
