"""The ``passivity_supervisor`` with the time-domain passivity strategy (``strategy: tdpa``)."""

from __future__ import annotations

from pydrake.systems.framework import BasicVector

from hapticnav.systems.slave_supervisor import SlaveSupervisor
from hapticnav.teleop.tdpa import TimeDomainPassivity
from hapticnav.teleop.virtual_slave import VirtualSlaveDynamics


class TimeDomainPassivitySupervisor(SlaveSupervisor):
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
        - slave_step
        - tank_energy
        - port_powers
        - dissipated_power
        - received_power
        - injected_power
        - spilled_power
        - energy_counters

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
    - ``energy_counters`` (4): those flows cumulative over the run, J (``spilled``: the
      entries that left the window).
    - every other port: as the tank's.

    Args:
        params: scenario ``passivity`` (``strategy: tdpa``; ``tdpa_window_s``,
            ``tdpa_velocity_floor_m_per_s``, ``initial_energy_J`` as the initial credit).
        slave_params: the virtual slave's parameters (mass, damper, rate), for the exact step.
    """

    _strategy = "tdpa"
    _other = "the tank is hapticnav.systems.passivity.PassivitySupervisor"

    def _declare_strategy_state(self, params, slave_params) -> None:
        self._pc = TimeDomainPassivity(params, VirtualSlaveDynamics(slave_params))
        self._slave_dynamics = self._pc.dynamics
        self._ring = self.DeclareDiscreteState(self._pc.initial_ring())
        self._index = self.DeclareDiscreteState(1)

    @property
    def controller(self) -> TimeDomainPassivity:
        """The wrapped maths."""
        return self._pc

    def _expiring(self, context) -> float:
        if not self._pc.window:
            return 0.0
        k = int(context.get_discrete_state(self._index)[0])
        return float(context.get_discrete_state(self._ring)[k])

    def _calc_scaling(self, context, output: BasicVector):
        E, v, v_star, F_c, F_V, D_c, E_r = self._inputs(context)
        output.SetFromVector(
            self._pc.decide(E, self._expiring(context), v, v_star, F_c, F_V, D_c, E_r)
        )

    def _calc_slave_step(self, context, output: BasicVector):
        E, v, v_star, F_c, F_V, D_c, E_r = self._inputs(context)
        base = E - self._expiring(context)
        scaling = self._scaling.Eval(context)
        _, D, _ = self._pc.evaluate(base, v, v_star, F_c, F_V, scaling, D_c, E_r)
        output.SetFromVector(self._step_values(D))

    def _update(self, context, discrete_state):
        E, v, v_star, F_c, F_V, D_c, E_r = self._inputs(context)
        expiring = self._expiring(context)
        scaling = self._scaling.Eval(context)
        pc = self._pc
        base = E - expiring
        E_next, D, injected = pc.evaluate(base, v, v_star, F_c, F_V, scaling, D_c, E_r)
        if pc.window:
            k = int(context.get_discrete_state(self._index)[0])
            discrete_state.get_mutable_vector(self._ring)[k] = E_next - base
            discrete_state.get_mutable_vector(self._index)[0] = (k + 1) % pc.window
        self._write_ledger(
            discrete_state,
            E_next=E_next,
            E_r=E_r,
            powers=pc.dynamics.powers,
            D=D,
            D_c=D_c,
            injected=injected,
            spilled_J=expiring,
        )
