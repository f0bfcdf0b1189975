"""The ``passivity_supervisor`` with the time-domain passivity strategy (``strategy: tdpa``)."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from hapticnav.errors import ConfigError
from hapticnav.teleop.tank import PassivityParams
from hapticnav.teleop.tdpa import TimeDomainPassivity
from hapticnav.teleop.virtual_slave import VirtualSlaveDynamics, VirtualSlaveParams


class TimeDomainPassivitySupervisor(LeafSystem):
    """Windowed Hannaford-Ryu passivity observer + controller on the virtual slave's ports.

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

    Same ports, rate, instants and meaning as
    :class:`hapticnav.systems.passivity.PassivitySupervisor` (the energy tank), so the builder
    swaps one for the other on ``passivity.strategy``. The maths is
    :mod:`hapticnav.teleop.tdpa`::

        E_obs(k+1) = sum_{last W steps} [ h (D + D_c) + E_r - h sum_i max(P_i, 0) ]
        PC: if E_obs(k+1) < 0 with s = 1 and |v_mid| >= v_floor, scale the injecting ports
            so that E_obs(k+1) = 0

    - ``tank_energy`` (1): the observed energy ``E_obs`` over the window, J.
    - ``spilled_power`` (1): the entry that left the window this step over h, W (negative if it
      was a debt). Ledger: ``E+ - E = h (dissipated + received - injected - spilled)``.
    - every other port: as the tank's.

    Args:
        params: scenario ``passivity`` (``strategy: tdpa``; ``tdpa_window_s``,
            ``tdpa_velocity_floor_m_per_s``, ``initial_energy_J`` as the initial credit).
        slave_params: the virtual slave's parameters (mass, damper, rate), for the exact step.
    """

    def __init__(self, *, params: PassivityParams, slave_params: VirtualSlaveParams):
        super().__init__()
        self.set_name("passivity_supervisor")
        params.validate("passivity")
        if params.strategy != "tdpa":
            raise ConfigError(
                f"passivity.strategy: got {params.strategy!r}; allowed: 'tdpa' for this system "
                "(the tank is hapticnav.systems.passivity.PassivitySupervisor)"
            )
        if params.rate_hz != slave_params.rate_hz:
            raise ConfigError(
                f"passivity.rate_hz: got {params.rate_hz!r}; allowed: equal to "
                f"virtual_slave.rate_hz = {slave_params.rate_hz!r} (same instants, exact ledger)"
            )
        self._pc = TimeDomainPassivity(params, VirtualSlaveDynamics(slave_params))
        self._v_v = self.DeclareVectorInputPort("v_v", 3)
        self._v_star = self.DeclareVectorInputPort("v_star", 3)
        self._F_c = self.DeclareVectorInputPort("F_c", 3)
        self._F_V = self.DeclareVectorInputPort("F_V", 3)
        self._packet = self.DeclareVectorInputPort("energy_packet", 1)
        self._coupling_dissipation = self.DeclareVectorInputPort("coupling_dissipation", 1)
        self._E = self.DeclareDiscreteState([float(params.initial_energy_J)])
        self._ring = self.DeclareDiscreteState(self._pc.initial_ring())
        self._index = self.DeclareDiscreteState(1)
        self._seen = self.DeclareDiscreteState(1)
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
        self.DeclareForcedDiscreteUpdateEvent(self._update)
        self._zero3 = np.zeros(3)

    @property
    def controller(self) -> TimeDomainPassivity:
        """The wrapped maths."""
        return self._pc

    def _expiring(self, context) -> float:
        if not self._pc.window:
            return 0.0
        k = int(context.get_discrete_state(self._index)[0])
        return float(context.get_discrete_state(self._ring)[k])

    def _inputs(self, context):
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

    def _calc_scaling(self, context, output: BasicVector):
        E, v, v_star, F_c, F_V, D_c, E_r = self._inputs(context)
        output.SetFromVector(
            self._pc.decide(E, self._expiring(context), v, v_star, F_c, F_V, D_c, E_r)
        )

    def _update(self, context, discrete_state):
        E, v, v_star, F_c, F_V, D_c, E_r = self._inputs(context)
        expiring = self._expiring(context)
        scaling = self._scaling.Eval(context)
        pc = self._pc
        base = E - expiring
        E_next, D, injected = pc.evaluate(base, v, v_star, F_c, F_V, scaling, D_c, E_r)
        h = pc.h
        if pc.window:
            k = int(context.get_discrete_state(self._index)[0])
            discrete_state.get_mutable_vector(self._ring)[k] = E_next - base
            discrete_state.get_mutable_vector(self._index)[0] = (k + 1) % pc.window
        discrete_state.get_mutable_vector(self._E)[0] = E_next
        discrete_state.get_mutable_vector(self._seen)[0] += E_r
        discrete_state.get_mutable_vector(self._powers).set_value(pc.dynamics.powers)
        discrete_state.get_mutable_vector(self._dissipated)[0] = D + D_c
        discrete_state.get_mutable_vector(self._received)[0] = E_r / h
        discrete_state.get_mutable_vector(self._injected)[0] = injected
        discrete_state.get_mutable_vector(self._spilled)[0] = expiring / h
