"""The ``master``: the hand impedance, the haptic device, the master law and the master tank."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from hapticnav.systems.held import declare_periodic_update
from hapticnav.teleop.haptic import (
    HapticDeviceModel,
    HapticDeviceParams,
    MasterLaw,
    MasterParams,
    check_substep_rates,
)
from hapticnav.teleop.master_tank import MasterTank
from hapticnav.teleop.operator_model import OperatorModel, OperatorParams
from hapticnav.teleop.tank import PassivityParams

#: Columns of the master tank's ``energy_counters`` output, cumulative J.
COUNTER_LABELS = ["budget", "absorbed", "paid"]

# The block's state group besides its held outputs: the law's force and meter, the hand's
# latched flags, the handle (its state and the last event's means) and the tank.
_F_F, _METER, _FLAGS = slice(0, 3), slice(3, 4), slice(4, 6)
_F_H, _P_M, _V_M = slice(6, 9), slice(9, 12), slice(12, 15)
_ENGAGED, _KE = slice(15, 16), slice(16, 17)
_PORT_POWERS, _DISSIPATED = slice(17, 19), slice(19, 20)
_TANK = slice(20, 23 + len(COUNTER_LABELS))  # [T, s, feedback work power, counters]
_SIDE_SIZE = _TANK.stop


class Master(LeafSystem):
    """The master side of the paper's Fig. 9 in one block: the passive hand impedance, the
    Omega.6-like device, the master law and the master-side tank, each its own pure model,
    stepped together at the device's rate (paper, Experiments: "about 2.5 kHz").

    .. pydrake_system::

        name: master
        input_ports:
        - p_des
        - hand_on
        - haptic_on
        - v_v
        - p_m (device_input only)
        - v_m (device_input only)
        - f_h (device_input only, optional)
        output_ports:
        - v_star
        - f_f
        - metered_energy
        - f_f_out
        - energy_packet
        - f_h
        - p_m
        - v_m
        - clutch_engaged
        - kinetic_energy
        - port_powers
        - dissipated_power
        - tank_energy
        - scaling
        - feedback_work_power
        - energy_counters

    Every event (period ``1 / master.event_rate_hz``, default 500 Hz) runs ``N =
    master.substeps`` substeps of ``h = 1 / master.rate_hz`` (default 5 of 0.4 ms) with the
    inputs held, each substep exactly one tick of the four sub-models as separate 2.5 kHz
    blocks would run it (each reads the others' values of the previous substep):

    - hand (:class:`~hapticnav.teleop.operator_model.OperatorModel`, logged as ``operator``):
      ``f_h = sat(K_h (p_des - p_m) - B_h v_m)`` while ``hand_on``, else 0; it also latches
      ``hand_on`` (the clutch) and ``haptic_on`` for the next substep;
    - device (:class:`~hapticnav.teleop.haptic.HapticDeviceModel`, ``haptic_device``): one
      step of the handle under ``f_h`` and ``f_f_out`` (displayed if ``haptic_on``);
    - law (:class:`~hapticnav.teleop.haptic.MasterLaw`, ``master_controller``): ``v* = alpha
      p_m`` (0 while the clutch is released), ``f_f = sat(k_f (v_v / alpha - p_m))`` and its
      energy meter;
    - tank (:class:`~hapticnav.teleop.master_tank.MasterTank`, ``master_supervisor``, with
      ``passivity.master_side``): the scale ``s`` of the feedback, ``f_f_out = s sat(f_f)``,
      and its ledger ``T_m+ = T_m - W + h P_budget - sent``. Without it ``f_f_out = f_f``.

    Before the first event the hand is off and the feedback on (the latch's initial state).

    Inputs (sampled once per event):

    - ``p_des`` (3): the hand target, m (the ``operator``'s intent; absent with
      ``device_input``).
    - ``hand_on`` (1): at or above 0.5 the hand holds the handle (the dead-man / clutch).
    - ``haptic_on`` (1): below 0.5 the feedback is not displayed.
    - ``v_v`` (3): the virtual slave's velocity from the channel, m/s.
    - with ``device_input``: ``p_m``, ``v_m`` (3 each) the device's handle state and
      ``f_h`` (3, optional, N; unconnected = 0) the hand's force, from a real device.

    Outputs (written at the end of each event; ``v_star``, ``f_f_out`` and ``energy_packet``,
    which other blocks read at their rates, are state output ports, the others computed ports
    reading the block's one other state group, for the loggers):

    - ``v_star``, ``f_f`` (3 each), ``metered_energy`` (1, J cumulative): the law's command,
      feedback force and energy meter (logged as ``master_controller.v_star``, ``.f_f``,
      ``.energy_packet``).
    - ``f_f_out`` (3): the feedback for the device (to a real one with ``device_input``), N:
      ``f_f`` without the tank; with it, the scaled force of the event's last substep.
    - ``energy_packet`` (1): the cumulative energy sent to the slave side, J (the tank's with
      ``passivity.master_side``, else ``metered_energy``): to the channel.
    - hand and device (not with ``device_input``): ``f_h`` (3, N), ``p_m``, ``v_m`` (3 each),
      ``clutch_engaged`` (1), ``kinetic_energy`` (1, J, at the event's end), ``port_powers``
      (2: operator, feedback) and ``dissipated_power`` (1), W: the mean of the event's substeps,
      so ``KE+ - KE = N h (sum(port_powers) - dissipated_power)`` over an event to rounding.
    - tank (with ``passivity.master_side``): ``tank_energy`` (1, J), ``scaling`` (1, ``s`` of
      the last substep), ``feedback_work_power`` (1, W, the positive work paid over the event
      per second), ``energy_counters`` (3, cumulative J, :data:`COUNTER_LABELS`); with
      ``energy_packet`` they close ``T_m = T_m(0) + budget + absorbed - paid - sent`` exactly.

    Args:
        operator: the hand impedance (scenario ``operator``; its schedule is the ``operator``
            block's).
        device: the simulated device (scenario ``haptic_device``).
        master: the law, its rate and the event rate (scenario ``master``).
        passivity: scenario ``passivity``: the tank when ``master_side``; None: no tank.
        device_input: True: a real device (``p_m``, ``v_m``, ``f_h`` inputs) replaces the
            simulated hand and device.
    """

    def __init__(
        self,
        *,
        operator: OperatorParams,
        device: HapticDeviceParams,
        master: MasterParams,
        passivity: PassivityParams | None = None,
        device_input: bool = False,
    ):
        super().__init__()
        self.set_name("master")
        if not device_input:
            check_substep_rates(operator, device, master)
        self._n = master.substeps
        self._hand = OperatorModel(
            OperatorParams(
                rate_hz=operator.rate_hz,
                stiffness_N_per_m=operator.stiffness_N_per_m,
                damping_N_s_per_m=operator.damping_N_s_per_m,
                max_force_N=operator.max_force_N,
            )
        )
        self._device = HapticDeviceModel(device)
        self._law = MasterLaw(master)
        tanked = passivity is not None and passivity.master_side
        self._tank = (
            MasterTank(passivity, device, meter_work=master.meter_operator_work) if tanked else None
        )
        self._budget_J = float(master.energy_budget_power_W) * self._law.h
        self._device_input = bool(device_input)

        if not device_input:
            self._p_des = self.DeclareVectorInputPort("p_des", 3)
        self._hand_on = self.DeclareVectorInputPort("hand_on", 1)
        self._haptic_on = self.DeclareVectorInputPort("haptic_on", 1)
        self._v_v = self.DeclareVectorInputPort("v_v", 3)
        if device_input:
            self._p_m_in = self.DeclareVectorInputPort("p_m", 3)
            self._v_m_in = self.DeclareVectorInputPort("v_m", 3)
            self._f_h_in = self.DeclareVectorInputPort("f_h", 3)
        # Held (state output ports): what other blocks read at their rates. Everything else
        # the block keeps (the law's force and meter, the hand's latched flags, the handle,
        # the tank) is one state group, written once an event and published by computed ports
        # (read by the loggers).
        initial = np.zeros(_SIDE_SIZE)
        initial[_FLAGS] = (1.0, 0.0)  # [haptic_on, clutch]: off until the first event
        initial[_ENGAGED] = 1.0
        if not device_input:
            initial[_P_M] = device.initial_position_m
        if tanked:
            initial[_TANK][0:2] = (self._tank.initial, 1.0)
        self._v_star_state = self._declare_held("v_star", 3)
        self._side = self.DeclareDiscreteState(initial)
        self._declare_side_output("f_f", _F_F)
        self._declare_side_output("metered_energy", _METER)
        self._f_out_state = self._declare_held("f_f_out", 3)
        self._sent_state = self._declare_held("energy_packet", 1)
        if not device_input:
            for name, where in (
                ("f_h", _F_H),
                ("p_m", _P_M),
                ("v_m", _V_M),
                ("clutch_engaged", _ENGAGED),
                ("kinetic_energy", _KE),
                ("port_powers", _PORT_POWERS),
                ("dissipated_power", _DISSIPATED),
            ):
                self._declare_side_output(name, where)
        if tanked:
            for name, where in (
                ("tank_energy", slice(_TANK.start, _TANK.start + 1)),
                ("scaling", slice(_TANK.start + 1, _TANK.start + 2)),
                ("feedback_work_power", slice(_TANK.start + 2, _TANK.start + 3)),
                ("energy_counters", slice(_TANK.start + 3, _TANK.stop)),
            ):
                self._declare_side_output(name, where)
        declare_periodic_update(self, master.event_rate_hz, self._update)
        # Write buffers (set_value copies them into the state).
        self._v_star_next, self._f_out_next = np.zeros(3), np.zeros(3)
        self._sent_next, self._side_next = np.zeros(1), np.zeros(_SIDE_SIZE)

    def _declare_held(self, name: str, size: int):
        index = self.DeclareDiscreteState(size)
        self.DeclareStateOutputPort(name, index)
        return index

    def _declare_side_output(self, name: str, where: slice) -> None:
        self.DeclareVectorOutputPort(
            name,
            where.stop - where.start,
            lambda context, output: self._calc_side(context, output, where),
            {self.discrete_state_ticket(self._side)},
        )

    def _calc_side(self, context, output, where: slice) -> None:
        output.SetFromVector(context.get_discrete_state(self._side).get_value()[where])

    @property
    def hand(self) -> OperatorModel:
        """The hand impedance's maths."""
        return self._hand

    @property
    def device(self) -> HapticDeviceModel:
        """The device's maths."""
        return self._device

    @property
    def law(self) -> MasterLaw:
        """The master law's maths."""
        return self._law

    @property
    def tank(self) -> MasterTank | None:
        """The master tank's maths (None without ``passivity.master_side``)."""
        return self._tank

    @property
    def substeps(self) -> int:
        """Substeps per event."""
        return self._n

    def _update(self, context, discrete_state):
        # The substeps run on Python floats and 3-tuples (see HapticDeviceModel.step_xyz);
        # the state is read once and written once per event.
        xd = context.get_discrete_state()
        hand_in = self._hand_on.Eval(context)[0] >= 0.5
        haptic_in = 1.0 if self._haptic_on.Eval(context)[0] >= 0.5 else 0.0
        v_v = tuple(self._v_v.Eval(context).tolist())
        law, device, tank, hand = self._law, self._device, self._tank, self._hand
        side = xd.get_value(self._side).tolist()
        vs = tuple(xd.get_value(self._v_star_state).tolist())
        sent = xd.get_value(self._sent_state).tolist()[0]
        ff = tuple(side[_F_F])
        (meter,) = side[_METER]
        haptic, clutch = side[_FLAGS]
        (engaged,) = side[_ENGAGED]
        if tank is not None:
            T, s, _, budget, absorbed, paid_total = side[_TANK]
        simulated = not self._device_input
        if simulated:
            p, v, f_h = tuple(side[_P_M]), tuple(side[_V_M]), tuple(side[_F_H])
            p_des = tuple(self._p_des.Eval(context).tolist()) if hand_in else None
        else:
            p = tuple(self._p_m_in.Eval(context).tolist())
            v = tuple(self._v_m_in.Eval(context).tolist())
            f_h = (0.0, 0.0, 0.0)
            if self._f_h_in.HasValue(context):
                f_h = tuple(self._f_h_in.Eval(context).tolist())
            # The device's own clutch and display: no latch between hand and device.
            haptic = haptic_in
            clutch = engaged = 1.0 if hand_in else 0.0
        h = law.h
        p_op = p_fb = p_diss = paid_sum = 0.0
        f_out = ff
        for _ in range(self._n):
            display = haptic >= 0.5
            is_engaged = engaged >= 0.5
            # Tank: the scale of this substep's feedback (from the previous substep's values).
            if tank is not None:
                E_in = self._budget_J if is_engaged else 0.0
                s = tank.decide(T, E_in, v, f_h, ff, display)
                saturated_ff = x, y, z = tank.displayed_xyz(ff, True)
                f_out = (x * s, y * s, z * s)
            else:
                f_out = ff
            # Law: the energy meter over the substep (through the displayed feedback).
            if display:
                meter += law.metered_energy(ff, v, is_engaged)
            elif is_engaged:
                meter += law.budget * h
            if tank is not None:
                work = tank.work(s, saturated_ff if display else (0.0, 0.0, 0.0), v, f_h)
                T, paid, sent_step = tank.step(T, E_in, work)
                sent += sent_step
                paid_sum += paid
                budget += E_in
                absorbed += tank.absorbed(work)
                paid_total += paid
            vs = law.velocity_command_xyz(p, is_engaged)
            ff_next = law.feedback_force_xyz(p, v_v)
            if simulated:
                # Hand (at the previous substep's handle state) and device.
                f_h_next = hand.force_xyz(p_des, p, v)
                p, v, a, b, c = device.step_xyz(p, v, f_h, f_out, display)
                p_op += a
                p_fb += b
                p_diss += c
                f_h = f_h_next
                engaged = clutch
                haptic, clutch = haptic_in, 1.0 if hand_in else 0.0
            ff = ff_next
        if tank is None:
            f_out = ff  # the law's newest force, for the next event
        out = self._side_next
        out[:] = side  # what this event does not change (the handle's means with a real device)
        out[_F_F] = ff
        out[_METER] = meter
        out[_FLAGS] = haptic, clutch
        out[_P_M] = p
        out[_V_M] = v
        if simulated:
            n = self._n
            out[_F_H] = f_h
            out[_ENGAGED] = engaged
            out[_KE] = 0.5 * device.mass * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
            out[_DISSIPATED] = p_diss / n
            out[_PORT_POWERS] = p_op / n, p_fb / n
        if tank is not None:
            out[_TANK] = T, s, paid_sum / (self._n * h), budget, absorbed, paid_total
        discrete_state.set_value(self._side, out)
        self._v_star_next[:] = vs
        discrete_state.set_value(self._v_star_state, self._v_star_next)
        self._f_out_next[:] = f_out
        discrete_state.set_value(self._f_out_state, self._f_out_next)
        self._sent_next[0] = sent if tank is not None else meter
        discrete_state.set_value(self._sent_state, self._sent_next)
