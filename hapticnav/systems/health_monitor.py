"""A health monitor block: ``health_camera``, ``health_visual_odometry``, ``health_ekf``,
``health_divergence``."""

from __future__ import annotations

from collections.abc import Callable

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem


class _CheckHolder:
    """The check object (its memory) held by reference in abstract state."""

    def __init__(self, check=None):
        self.check = check
        self.cause: str | None = None


class HealthMonitor(LeafSystem):
    """Ends the run when its check names a failure.

    .. pydrake_system::

        name: health_monitor
        input_ports:
        - (one per watched signal, named by the caller)

    At ``rate_hz`` it reads its inputs and calls ``evaluate(check, t, inputs)`` with a fresh
    ``make_check()`` object of :mod:`hapticnav.health.checks` (created at initialisation and
    held in abstract state); a cause (one line) ends the simulation:
    ``EventStatus.ReachedTermination(self, cause)``, so ``Simulator.AdvanceTo`` returns with
    this system and the cause, the context stays at the time it stopped and the run writes
    what it logged, with the monitor's :attr:`kind` ("failed" or "diverged") as its status.
    An unconnected optional input is given as None. No output port.

    Args:
        name: the subsystem's name.
        kind: what a failure makes of the run ("failed" or "diverged").
        rate_hz: the monitor's rate, Hz.
        inputs: ``[(port_name, size or AbstractValue model, optional)]``.
        make_check: a new check object.
        evaluate: ``(check, t, {port_name: value or None}) -> cause or None``.
    """

    def __init__(
        self,
        *,
        name: str,
        kind: str,
        rate_hz: float,
        inputs: list,
        make_check: Callable[[], object],
        evaluate: Callable,
    ):
        super().__init__()
        self.set_name(name)
        self.kind = kind
        self._make_check = make_check
        self._evaluate = evaluate
        self._ports = []
        for port_name, model, optional in inputs:
            if isinstance(model, int):
                port = self.DeclareVectorInputPort(port_name, model)
            else:
                port = self.DeclareAbstractInputPort(port_name, model)
            self._ports.append((port_name, port, optional))
        self._holder = self.DeclareAbstractState(AbstractValue.Make(_CheckHolder()))
        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
        period = 1.0 / rate_hz
        self.DeclarePeriodicUnrestrictedUpdateEvent(
            period_sec=period, offset_sec=period, update=self._update
        )

    def _initialize(self, context, state):
        state.get_mutable_abstract_state(self._holder).set_value(_CheckHolder(self._make_check()))

    def _update(self, context, state):
        holder = context.get_abstract_state(self._holder).get_value()
        if holder.check is None:  # a context that skipped initialisation
            holder = _CheckHolder(self._make_check())
            state.get_mutable_abstract_state(self._holder).set_value(holder)
        values = {}
        for port_name, port, optional in self._ports:
            if optional and not port.HasValue(context):
                values[port_name] = None
            else:
                values[port_name] = port.Eval(context)
        cause = self._evaluate(holder.check, context.get_time(), values)
        holder.cause = cause
        # Write the (mutated) holder into the new state: the update's output state is what the
        # simulator keeps, so a change only made to the context's copy would be lost.
        state.get_mutable_abstract_state(self._holder).set_value(holder)
        if cause:
            return EventStatus.ReachedTermination(self, cause)
        return EventStatus.DidNothing()

    def cause(self, context) -> str | None:
        """The cause this monitor named in ``context`` (None: none yet)."""
        return self.GetMyContextFromRoot(context).get_abstract_state(self._holder).get_value().cause
