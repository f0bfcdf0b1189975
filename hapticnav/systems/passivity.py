"""The ``passivity_supervisor``: the virtual slave's energy tank."""

from __future__ import annotations

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, ValueProducer

from hapticnav.systems.passivity_tdpa import TimeDomainPassivitySupervisor
from hapticnav.systems.slave_supervisor import SlaveSupervisor
from hapticnav.teleop.tank import EnergyTank, PassivityParams
from hapticnav.teleop.virtual_slave import VirtualSlaveDynamics, VirtualSlaveParams


class PassivitySupervisor(SlaveSupervisor):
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
        - safety_limits (optional)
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

    The maths is :mod:`hapticnav.teleop.tank` (``docs/design.md`` section 3)::

        T+ = min( T + h (D + D_c) + E_r - h sum_i max(P_i, 0), T_max ),   T >= epsilon

    It runs at the virtual slave's rate and instants and holds its own copy of the slave's step
    (same parameters): from the slave's pre-update velocity and the same held inputs it knows
    the step's ``v_mid`` and every power *exactly*. ``scaling`` is the one direct-feedthrough
    output: the factors the slave applies in the step starting now (connect it to
    ``virtual_slave.scaling``; the slave's outputs depend on its state only, so there is no
    algebraic loop).
    ``slave_step`` is computed with it. Every other output describes the last completed step:
    a slice of one state group written once a step (the level and its ledger; published by
    computed ports, read at the loggers' and the health monitors' rates).

    - ``v_v`` (3): the virtual slave's velocity (its state output), m/s.
    - ``v_star``, ``F_c``, ``F_V`` (3 each): the same signals the virtual slave receives;
      unconnected ``F_c`` / ``F_V`` = 0 (connect them if and only if the slave's are).
    - ``energy_packet`` (1, optional): cumulative energy delivered by the channel, J; the
      increase since the last tick is the received energy ``E_r``; unconnected = none.
    - ``coupling_dissipation`` (1, optional): the coupling damper's dissipation
      ``B_c |v_r - v_v|^2`` (W, negative values are clipped to 0); unconnected = 0.
    - ``safety_limits`` (optional): the same safety-filter rows the virtual slave receives
      (connect them if and only if the slave's are); the filter's dissipation is credited
      with the damper's (``dissipated_power``).
    - ``scaling`` (3): ``(s_master, s_coupling, s_vision)`` in [0, 1] for the current step.
    - ``slave_step`` (9, ``teleop.virtual_slave.STEP_LABELS``): the step its copy of the slave's
      dynamics takes at these factors: ``v+`` (3), the slave's port powers (3) and the safety
      filter's force (3), the numbers the slave's own step would compute from the same inputs
      (connect it to ``virtual_slave.supervised_step``: the slave then applies it instead of
      stepping the same maths again).
    - ``tank_energy`` (1): T, J.
    - ``port_powers`` (3): the active ports' powers ``s_i F_i . v_mid`` over the last step, W
      (master = ``s_m b_v v* . v_mid``, without the slave's damper).
    - ``dissipated_power`` (1): ``D + D_c``, W. ``received_power`` (1): ``E_r / h``, W.
      ``injected_power`` (1): ``sum_i max(P_i, 0)``, W. ``spilled_power`` (1): lost above T_max.
      Ledger: ``T+ - T = h (dissipated + received - injected - spilled)`` to rounding.
    - ``energy_counters`` (4): the same flows, cumulative over the run, J: ``credited`` (the
      sum of ``h (D + D_c)``), ``received``, ``injected``, ``spilled``; updated at every step
      with the level, so ``T = T(0) + credited + received - injected - spilled`` to rounding
      whatever the rate it is sampled at.

    Args:
        params: tank parameters (scenario ``passivity``).
        slave_params: the virtual slave's parameters (mass, damper, rate), for the exact step.
    """

    _strategy = "tank"
    _other = "use MakePassivitySupervisor to select the strategy"

    def _declare_strategy_state(self, params, slave_params) -> None:
        self._tank = EnergyTank(params, VirtualSlaveDynamics(slave_params))
        self._slave_dynamics = self._tank.dynamics
        # The step's plan (scaling, T_raw, D, injected, powers, slave step, D_c, E_r) from
        # the step's inputs, once per step for the scaling and slave_step outputs and the
        # update.
        self._plan = self.DeclareCacheEntry(
            "plan",
            ValueProducer(allocate=lambda: AbstractValue.Make(()), calc=self._calc_plan),
            {self.all_input_ports_ticket(), self.xd_ticket()},
        )

    @property
    def tank(self) -> EnergyTank:
        """The wrapped maths."""
        return self._tank

    def _calc_plan(self, context, value):
        inputs = self._read_inputs(context)
        s, T_raw, D, injected = self._tank.plan(*inputs)
        step = self._step_values(D)
        powers = self._tank.dynamics.power_values
        value.set_value((s.copy(), T_raw, D, injected, powers, step, inputs[5], inputs[6]))

    def _calc_scaling(self, context, output: BasicVector):
        output.SetFromVector(self._plan.Eval(context)[0])

    def _calc_slave_step(self, context, output: BasicVector):
        output.SetFromVector(self._plan.Eval(context)[5])

    def _update(self, context, discrete_state):
        _, T_raw, D, injected, powers, _, D_c, E_r = self._plan.Eval(context)
        T_next, spilled = self._tank.account(T_raw)
        self._write_ledger(
            discrete_state,
            E_next=T_next,
            E_r=E_r,
            powers=powers,
            D=D,
            D_c=D_c,
            injected=injected,
            spilled_J=spilled,
        )


def MakePassivitySupervisor(*, params: PassivityParams, slave_params: VirtualSlaveParams):
    """The ``passivity_supervisor`` of ``params.strategy``: the energy tank
    (:class:`PassivitySupervisor`) or the time-domain passivity observer/controller
    (:class:`hapticnav.systems.passivity_tdpa.TimeDomainPassivitySupervisor`); same ports."""
    if params.strategy == "tdpa":
        return TimeDomainPassivitySupervisor(params=params, slave_params=slave_params)
    return PassivitySupervisor(params=params, slave_params=slave_params)
