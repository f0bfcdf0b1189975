"""The ``master_controller``: velocity command, force feedback and the master's energy meter."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from hapticnav.systems.held import declare_held_outputs, declare_periodic_update
from hapticnav.teleop.haptic import MasterLaw, MasterParams


class MasterController(LeafSystem):
    """Position-to-velocity master law with position-error force feedback.

    .. pydrake_system::

        name: master_controller
        input_ports:
        - p_m
        - v_m
        - v_v
        - clutch_engaged (optional)
        - haptic_on (optional)
        output_ports:
        - v_star
        - f_f
        - energy_packet

    Paper, The Master System, with ``alpha = v_max / p_max`` (``docs/design.md`` section 3)::

        v* = alpha p_m   (0 while the clutch is released)
        f_f = sat_{f_max}( k_f (v_v / alpha - p_m) )

    and the master side's energy meter for the slave's tank (``docs/design.md`` section 3)::

        E_sent += h ( max(-f_f,displayed . v_m, 0) + P_budget engaged )

    i.e. the work the operator does against the displayed feedback (the energy entering the
    master controller through the device) plus an optional bounded power budget. The law
    alone is not passive: when ``f_f`` pushes the handle along its motion it gives the handle
    energy nothing paid for. The master-side tank (``master_supervisor``,
    ``passivity.master_side``, the default) sits between ``f_f`` and the device, meters that
    port exactly and sends the packets instead; ``energy_packet`` is then only logged.

    - ``p_m``, ``v_m`` (3 each): the device's handle position (m) and velocity (m/s).
    - ``v_v`` (3): the virtual slave's velocity as received over the channel, m/s.
    - ``clutch_engaged`` (1, optional): below 0.5 the command is zero; unconnected = engaged.
    - ``haptic_on`` (1, optional): below 0.5 the feedback is not displayed, so no work is
      metered through it; unconnected = on. (``f_f`` is output either way.)
    - ``v_star`` (3): the velocity command, m/s (held between ticks).
    - ``f_f`` (3): the feedback force, N (held between ticks).
    - ``energy_packet`` (1): cumulative energy sent to the slave side, J (non-decreasing; the
      channel cuts it into packets, see :mod:`hapticnav.teleop.channel`).

    Args:
        params: gains, limits, rate (scenario ``master``).
    """

    def __init__(self, *, params: MasterParams):
        super().__init__()
        self.set_name("master_controller")
        self._law = MasterLaw(params)
        self._p_m = self.DeclareVectorInputPort("p_m", 3)
        self._v_m = self.DeclareVectorInputPort("v_m", 3)
        self._v_v = self.DeclareVectorInputPort("v_v", 3)
        self._clutch = self.DeclareVectorInputPort("clutch_engaged", 1)
        self._haptic_on = self.DeclareVectorInputPort("haptic_on", 1)
        self._v_star, self._f_f, self._energy = declare_held_outputs(
            self, v_star=3, f_f=3, energy_packet=1
        )
        declare_periodic_update(self, params.rate_hz, self._update)
        self._vs = np.zeros(3)
        self._ff = np.zeros(3)
        self._e = np.zeros(1)

    @property
    def law(self) -> MasterLaw:
        """The wrapped maths."""
        return self._law

    def _update(self, context, discrete_state):
        engaged = True
        if self._clutch.HasValue(context):
            engaged = self._clutch.Eval(context)[0] >= 0.5
        displayed = True
        if self._haptic_on.HasValue(context):
            displayed = self._haptic_on.Eval(context)[0] >= 0.5
        p_m = self._p_m.Eval(context)
        law = self._law
        xd = context.get_discrete_state()
        energy = 0.0
        if displayed:
            energy = law.metered_energy(xd.get_value(self._f_f), self._v_m.Eval(context), engaged)
        elif engaged:
            energy = law.budget * law.h
        law.velocity_command(p_m, engaged, self._vs)
        law.feedback_force(p_m, self._v_v.Eval(context), self._ff)
        self._e[0] = xd.get_value(self._energy)[0] + energy
        discrete_state.set_value(self._v_star, self._vs)
        discrete_state.set_value(self._f_f, self._ff)
        discrete_state.set_value(self._energy, self._e)
