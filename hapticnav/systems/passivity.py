"""The ``passivity_supervisor``: the virtual slave's energy tank (and the strategy factory)."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from hapticnav.common.errors import ConfigError
from hapticnav.teleop.tank import EnergyTank, PassivityParams
from hapticnav.teleop.virtual_slave import VirtualSlaveDynamics, VirtualSlaveParams


class _SlaveSupervisor(LeafSystem):
    """What every ``passivity_supervisor`` strategy shares: the checks, the six inputs, the
    energy and ledger states, the seven outputs and the periodic (and forced) update at the
    virtual slave's instants. A subclass declares its own extra state in
    :meth:`_declare_strategy_state` and computes ``scaling`` and the step."""

    _strategy = ""
    _other = ""

    def __init__(self, *, params: PassivityParams, slave_params: VirtualSlaveParams):
        super().__init__()
        self.set_name("passivity_supervisor")
        params.validate("passivity")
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
        self._h = 1.0 / slave_params.rate_hz  # the step, s
        self._E = self.DeclareDiscreteState([float(params.initial_energy_J)])
        self._declare_strategy_state(params, slave_params)
        self._seen = self.DeclareDiscreteState(1)  # cumulative packet energy credited, J
        self._powers = self.DeclareDiscreteState(3)
        self._dissipated = self.DeclareDiscreteState(1)
        self._received = self.DeclareDiscreteState(1)
        self._injected = self.DeclareDiscreteState(1)
        self._spilled = self.DeclareDiscreteState(1)
        self._scaling = self.DeclareVectorOutputPort("scaling", 3, self._calc_scaling)
        self.DeclareStateOutputPort("tank_energy", self._E)
        self.DeclareStateOutputPort("port_powers", self._powers)
        self.DeclareStateOutputPort("dissipated_power", self._dissipated)
        self.DeclareStateOutputPort("received_power", self._received)
        self.DeclareStateOutputPort("injected_power", self._injected)
        self.DeclareStateOutputPort("spilled_power", self._spilled)
        self.DeclarePeriodicDiscreteUpdateEvent(
            period_sec=1.0 / params.rate_hz, offset_sec=0.0, update=self._update
        )
        # The same step on demand (CalcForcedDiscreteVariableUpdate), e.g. in tests.
        self.DeclareForcedDiscreteUpdateEvent(self._update)
        self._zero3 = np.zeros(3)

    def _declare_strategy_state(self, params, slave_params) -> None:
        raise NotImplementedError

    def _calc_scaling(self, context, output: BasicVector):
        raise NotImplementedError

    def _update(self, context, discrete_state):
        raise NotImplementedError

    def _inputs(self, context):
        """``(E, v_v, v_star, F_c, F_V, D_c, E_r)`` at this tick (unconnected inputs: 0)."""
        F_c = self._F_c.Eval(context) if self._F_c.HasValue(context) else self._zero3
        F_V = self._F_V.Eval(context) if self._F_V.HasValue(context) else self._zero3
        D_c = 0.0
        if self._coupling_dissipation.HasValue(context):
            D_c = max(float(self._coupling_dissipation.Eval(context)[0]), 0.0)
        E_r = 0.0
        if self._packet.HasValue(context):
            seen = context.get_discrete_state(self._seen)[0]
            E_r = max(float(self._packet.Eval(context)[0]) - seen, 0.0)
        E = context.get_discrete_state(self._E)[0]
        return E, self._v_v.Eval(context), self._v_star.Eval(context), F_c, F_V, D_c, E_r

    def _write_ledger(self, discrete_state, *, E_next, E_r, powers, D, D_c, injected, spilled_W):
        """Stores the step's energy and its ledger entries (W, over the step ``h``)."""
        h = self._h
        discrete_state.get_mutable_vector(self._E)[0] = E_next
        discrete_state.get_mutable_vector(self._seen)[0] += E_r
        discrete_state.get_mutable_vector(self._powers).set_value(powers)
        discrete_state.get_mutable_vector(self._dissipated)[0] = D + D_c
        discrete_state.get_mutable_vector(self._received)[0] = E_r / h
        discrete_state.get_mutable_vector(self._injected)[0] = injected
        discrete_state.get_mutable_vector(self._spilled)[0] = spilled_W


class PassivitySupervisor(_SlaveSupervisor):
    """Energy tank that meters every port of the virtual slave and scales the active forces.

    .. pydrake_system::

        name: passivity_supervisor
        input_ports:
        - v_v
        - v_star
        - F_c (optional)
        - F_V (optional)
        - energy_packet (optional)
        - coupling_dissipation (optional)
        output_ports:
        - scaling
        - tank_energy
        - port_powers
        - dissipated_power
        - received_power
        - injected_power
        - spilled_power

    The maths is :mod:`hapticnav.teleop.tank` (DESIGN.md section 1)::

        T+ = min( T + h (D + D_c) + E_r - h sum_i max(P_i, 0), T_max ),   T >= epsilon

    It runs at the virtual slave's rate and instants and holds its own copy of the slave's step
    (same parameters): from the slave's pre-update velocity and the same held inputs it knows
    the step's ``v_mid`` and every power *exactly*. ``scaling`` is the one direct-feedthrough
    output: the factors the slave applies in the step starting now (connect it to
    ``virtual_slave.scaling``; the slave's outputs are state, so there is no algebraic loop).
    Every other output is state and describes the last completed step.

    - ``v_v`` (3): the virtual slave's velocity (its state output), m/s.
    - ``v_star``, ``F_c``, ``F_V`` (3 each): the same signals the virtual slave receives;
      unconnected ``F_c`` / ``F_V`` = 0 (connect them if and only if the slave's are).
    - ``energy_packet`` (1, optional): cumulative energy delivered by the channel, J; the
      increase since the last tick is the received energy ``E_r``; unconnected = none.
    - ``coupling_dissipation`` (1, optional): the coupling damper's dissipation
      ``B_c |v_r - v_v|^2`` (W, negative values are clipped to 0); unconnected = 0.
    - ``scaling`` (3): ``(s_master, s_coupling, s_vision)`` in [0, 1] for the current step.
    - ``tank_energy`` (1): T, J.
    - ``port_powers`` (3): the active ports' powers ``s_i F_i . v_mid`` over the last step, W
      (master = ``s_m b_v v* . v_mid``, without the slave's damper).
    - ``dissipated_power`` (1): ``D + D_c``, W. ``received_power`` (1): ``E_r / h``, W.
      ``injected_power`` (1): ``sum_i max(P_i, 0)``, W. ``spilled_power`` (1): lost above T_max.
      Ledger: ``T+ - T = h (dissipated + received - injected - spilled)`` to rounding.

    Args:
        params: tank parameters (scenario ``passivity``).
        slave_params: the virtual slave's parameters (mass, damper, rate), for the exact step.
    """

    _strategy = "tank"
    _other = "use MakePassivitySupervisor to select the strategy"

    def _declare_strategy_state(self, params, slave_params) -> None:
        self._tank = EnergyTank(params, VirtualSlaveDynamics(slave_params))

    @property
    def tank(self) -> EnergyTank:
        """The wrapped maths."""
        return self._tank

    def _calc_scaling(self, context, output: BasicVector):
        output.SetFromVector(self._tank.decide(*self._inputs(context)))

    def _update(self, context, discrete_state):
        T, v, v_star, F_c, F_V, D_c, E_r = self._inputs(context)
        scaling = self._scaling.Eval(context)
        tank = self._tank
        T_raw, D, injected = tank.evaluate(T, v, v_star, F_c, F_V, scaling, D_c, E_r)
        T_next, spilled = tank.account(T_raw)
        self._write_ledger(
            discrete_state,
            E_next=T_next,
            E_r=E_r,
            powers=tank.dynamics.powers,
            D=D,
            D_c=D_c,
            injected=injected,
            spilled_W=spilled / tank.h,
        )


def MakePassivitySupervisor(*, params: PassivityParams, slave_params: VirtualSlaveParams):
    """The ``passivity_supervisor`` of ``params.strategy``: the energy tank
    (:class:`PassivitySupervisor`) or the time-domain passivity observer/controller
    (:class:`hapticnav.systems.passivity_tdpa.TimeDomainPassivitySupervisor`); same ports."""
    params.validate("passivity")
    if params.strategy == "tdpa":
        from hapticnav.systems.passivity_tdpa import TimeDomainPassivitySupervisor

        return TimeDomainPassivitySupervisor(params=params, slave_params=slave_params)
    return PassivitySupervisor(params=params, slave_params=slave_params)
