"""The ``operator``: a scripted passive human holding the haptic device."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from hapticnav.systems.held import declare_held_outputs, declare_periodic_update
from hapticnav.teleop.operator_model import OperatorModel, OperatorParams


class Operator(LeafSystem):
    """A passive hand impedance towards a scheduled hand target (paper, Passivity: "the human
    operator is assumed to be passive").

    .. pydrake_system::

        name: operator
        input_ports:
        - p_m
        - v_m
        output_ports:
        - f_h
        - haptic_on
        - clutch

    At every tick ``t_k`` (period ``1 / params.rate_hz``, default 2.5 kHz) it evaluates the
    schedule of :class:`~hapticnav.teleop.operator_model.OperatorParams` and::

        f_h = sat( K_h (p_des(t_k) - p_m) - B_h v_m )    hand on
        f_h = 0                                          hand off

    - ``p_m``, ``v_m`` (3 each): handle position (m) and velocity (m/s), master frame = W.
    - ``f_h`` (3): the hand's force on the handle, N (held between ticks: the device sees the
      force computed from the previous tick's handle state, a 0.4 ms lag at 2.5 kHz).
    - ``haptic_on`` (1): 1.0 while the force feedback is displayed, 0.0 otherwise (the paper's
      "haptic control state", Figs. 10-12).
    - ``clutch`` (1): the dead-man switch, 1.0 while the hand holds the handle.

    Args:
        params: the schedule and the impedance (scenario ``operator``).
    """

    def __init__(self, *, params: OperatorParams):
        super().__init__()
        self.set_name("operator")
        self._model = OperatorModel(params)
        self._p_m = self.DeclareVectorInputPort("p_m", 3)
        self._v_m = self.DeclareVectorInputPort("v_m", 3)
        p_des, haptic = self._model.schedule(0.0)
        self._f_h_state, self._haptic_state, self._clutch_state = declare_held_outputs(
            self,
            f_h=3,
            haptic_on=[1.0 if haptic else 0.0],
            clutch=[0.0 if p_des is None else 1.0],
        )
        declare_periodic_update(self, params.rate_hz, self._update)
        self._f = np.zeros(3)
        self._flags = np.zeros(2)

    @property
    def model(self) -> OperatorModel:
        """The wrapped maths."""
        return self._model

    def _update(self, context, discrete_state):
        p_des, haptic = self._model.schedule(context.get_time())
        self._model.force(p_des, self._p_m.Eval(context), self._v_m.Eval(context), self._f)
        flags = self._flags
        flags[0] = 1.0 if haptic else 0.0
        flags[1] = 0.0 if p_des is None else 1.0
        discrete_state.set_value(self._f_h_state, self._f)
        discrete_state.set_value(self._haptic_state, flags[0:1])
        discrete_state.set_value(self._clutch_state, flags[1:2])
