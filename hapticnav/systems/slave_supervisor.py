"""What both ``passivity_supervisor`` strategies share (the energy tank of
:mod:`hapticnav.systems.passivity` and the time-domain passivity controller of
:mod:`hapticnav.systems.passivity_tdpa`): the base LeafSystem and the strategy factory."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from hapticnav.common.errors import ConfigError
from hapticnav.systems.held import declare_periodic_update
from hapticnav.teleop.safety import MAX_PLANES
from hapticnav.teleop.tank import PassivityParams
from hapticnav.teleop.virtual_slave import STEP_LABELS, VirtualSlaveParams

#: Columns of the ``energy_counters`` output, cumulative J: the dissipation credited
#: (``h (D + D_c)`` per step), the energy received in packets (``E_r``), paid to the injecting
#: ports (``h sum_i max(P_i, 0)``) and spilled (above ``T_max``; TDPA: the entries that left
#: the window).
COUNTER_LABELS = ["credited", "received", "injected", "spilled"]
#: The ledger state group's output ports and their slices: ``[T, seen, port powers (3),
#: dissipated, received, injected, spilled, counters (4)]`` (``seen``: the cumulative packet
#: energy credited, J).
_LEDGER_PORTS = {
    "tank_energy": (0, 1),
    "port_powers": (2, 5),
    "dissipated_power": (5, 6),
    "received_power": (6, 7),
    "injected_power": (7, 8),
    "spilled_power": (8, 9),
    "energy_counters": (9, 9 + len(COUNTER_LABELS)),
}
_LEDGER_SIZE = 9 + len(COUNTER_LABELS)


class SlaveSupervisor(LeafSystem):
    """What every ``passivity_supervisor`` strategy shares: the checks, the six inputs, the
    energy and ledger states, the eight outputs and the periodic (and forced) update at the
    virtual slave's instants. A subclass declares its own extra state in
    :meth:`_declare_strategy_state` and computes ``scaling`` and the step."""

    _strategy = ""
    _other = ""

    def __init__(self, *, params: PassivityParams, slave_params: VirtualSlaveParams):
        super().__init__()
        self.set_name("passivity_supervisor")
        if params.strategy != self._strategy:
            raise ConfigError(
                f"passivity.strategy: got {params.strategy!r}; allowed: {self._strategy!r} for "
                f"this system ({self._other})"
            )
        if params.rate_hz != slave_params.rate_hz:
            raise ConfigError(
                f"passivity.rate_hz: got {params.rate_hz!r}; allowed: equal to "
                f"virtual_slave.rate_hz = {slave_params.rate_hz!r} (same instants, exact ledger)"
            )
        self._v_v = self.DeclareVectorInputPort("v_v", 3)
        self._v_star = self.DeclareVectorInputPort("v_star", 3)
        self._F_c = self.DeclareVectorInputPort("F_c", 3)
        self._F_V = self.DeclareVectorInputPort("F_V", 3)
        self._packet = self.DeclareVectorInputPort("energy_packet", 1)
        self._coupling_dissipation = self.DeclareVectorInputPort("coupling_dissipation", 1)
        # The safety filter's limits, as the virtual slave receives them: the supervisor's copy
        # of the slave's step projects the same way, so its powers stay exact.
        self._limits = self.DeclareVectorInputPort("safety_limits", 4 * MAX_PLANES)
        self._h = 1.0 / slave_params.rate_hz  # the step, s
        # The step's inputs, read once per step by the scaling output and by the update.
        self._step_inputs = self.DeclareCacheEntry(
            "step inputs",
            ValueProducer(allocate=lambda: AbstractValue.Make(()), calc=self._calc_inputs),
            {self.all_input_ports_ticket(), self.xd_ticket()},
        )
        self._scaling = self.DeclareVectorOutputPort("scaling", 3, self._calc_scaling)
        # The step its copy of the slave's dynamics computed at these factors (the slave's
        # outputs of the step, STEP_LABELS): the virtual slave takes it instead of stepping
        # the same maths on the same inputs again.
        self.DeclareVectorOutputPort("slave_step", len(STEP_LABELS), self._calc_slave_step)
        # The tank's level and ledger in one state group (one write a step), published by
        # computed output ports (read at the loggers' and monitors' rates): the level, the
        # packet energy credited so far, the last step's flows (W) and every flow's cumulative
        # energy (J, COUNTER_LABELS), updated at each step with the same numbers as the level,
        # so that E = E(0) + credited + received - injected - spilled to rounding at any log
        # rate.
        initial = np.zeros(_LEDGER_SIZE)
        initial[0] = float(params.initial_energy_J)
        self._ledger_state = self.DeclareDiscreteState(initial)
        ledger_ticket = {self.discrete_state_ticket(self._ledger_state)}
        for name, (start, stop) in _LEDGER_PORTS.items():
            self.DeclareVectorOutputPort(
                name, stop - start, self._ledger_output(start, stop), ledger_ticket
            )
        self._declare_strategy_state(params, slave_params)
        declare_periodic_update(self, params.rate_hz, self._update)
        self._ledger = np.zeros(_LEDGER_SIZE)

    def _ledger_output(self, start: int, stop: int):
        return lambda context, output: self._calc_ledger(context, output, start, stop)

    def _calc_ledger(self, context, output: BasicVector, start: int, stop: int) -> None:
        output.SetFromVector(context.get_discrete_state(self._ledger_state).get_value()[start:stop])

    def _declare_strategy_state(self, params, slave_params) -> None:
        """Declares the strategy's state and sets ``self._slave_dynamics`` (its copy of the
        slave's step)."""
        raise NotImplementedError

    def _calc_scaling(self, context, output: BasicVector):
        raise NotImplementedError

    def _calc_slave_step(self, context, output: BasicVector):
        raise NotImplementedError

    def _step_values(self, D: float) -> np.ndarray:
        """The ``slave_step`` row of the slave dynamics' last evaluation (``D``: its
        dissipation), a new array."""
        dyn = self._slave_dynamics
        p0, p1, p2 = dyn.power_values
        fx, fy, fz = dyn.safety.force.tolist()
        return np.array((*dyn.next_velocity(), p0 - D, p1, p2, fx, fy, fz))

    def _update(self, context, discrete_state):
        raise NotImplementedError

    def _inputs(self, context):
        """``(E, v_v, v_star, F_c, F_V, D_c, E_r)`` at this tick (unconnected inputs: 0), the
        vectors as lists of floats; computed once per step (a cache entry). The safety limits
        are given to the supervisor's copy of the slave's step when they are computed."""
        return self._step_inputs.Eval(context)

    def _calc_inputs(self, context, value):
        value.set_value(self._read_inputs(context))

    def _read_inputs(self, context):
        """:meth:`_inputs` read from the ports and the state."""
        F_c = self._F_c.Eval(context).tolist() if self._F_c.HasValue(context) else [0.0] * 3
        F_V = self._F_V.Eval(context).tolist() if self._F_V.HasValue(context) else [0.0] * 3
        if self._limits.HasValue(context):
            self._slave_dynamics.set_safety_limits(self._limits.Eval(context))
        D_c = 0.0
        if self._coupling_dissipation.HasValue(context):
            D_c = max(float(self._coupling_dissipation.Eval(context)[0]), 0.0)
        E, seen = context.get_discrete_state(self._ledger_state).get_value()[0:2].tolist()
        E_r = 0.0
        if self._packet.HasValue(context):
            E_r = max(float(self._packet.Eval(context)[0]) - seen, 0.0)
        v_v, v_star = self._v_v.Eval(context).tolist(), self._v_star.Eval(context).tolist()
        return E, v_v, v_star, F_c, F_V, D_c, E_r

    def _write_ledger(self, discrete_state, *, E_next, E_r, powers, D, D_c, injected, spilled_J):
        """Stores the step's energy, its ledger entries (W, over the step ``h``) and adds the
        step's flows (J) to the cumulative counters."""
        h = self._h
        # On floats, the state read and written once (numpy's per-call cost is most of the
        # time for a dozen numbers at 1 kHz; the same elementwise sums).
        # (discrete_state starts as a copy of the context's.)
        previous = discrete_state.get_value(self._ledger_state).tolist()
        seen = previous[1]
        credited, received, paid, spilled = previous[9:]
        p0, p1, p2 = powers
        dissipated = D + D_c
        out = self._ledger
        out[:] = (
            E_next,
            seen + E_r if E_r != 0.0 else seen,
            p0,
            p1,
            p2,
            dissipated,
            E_r / h,
            injected,
            spilled_J / h,
            h * dissipated + credited,
            E_r + received,
            h * injected + paid,
            spilled_J + spilled,
        )
        discrete_state.set_value(self._ledger_state, out)
