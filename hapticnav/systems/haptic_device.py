"""The ``haptic_device``: an Omega.6-like master with a finite workspace and force limit."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from hapticnav.systems.held import declare_held_outputs, declare_periodic_update
from hapticnav.teleop.haptic import HapticDeviceModel, HapticDeviceParams


class HapticDevice(LeafSystem):
    """Three actuated translational axes: handle mass, damping, workspace clamp, force limit.

    .. pydrake_system::

        name: haptic_device
        input_ports:
        - f_h
        - f_f
        - haptic_on (optional)
        - clutch (optional)
        output_ports:
        - p_m
        - v_m
        - clutch_engaged
        - kinetic_energy
        - port_powers
        - dissipated_power

    Dynamics (paper, Experiments: Omega.6, "the local controller runs ... at about 2.5 kHz")::

        m_h dv_m/dt = f_h + f_f,displayed - b_h v_m,   |p_m| <= R (~80 mm),  |f_f,displayed| <= 12 N

    integrated at ``params.rate_hz`` by the semi-implicit scheme of
    :mod:`hapticnav.teleop.haptic` (damper at the step midpoint, then position with the new
    velocity, then the workspace clamp that removes the outward velocity at the wall).

    - ``f_h`` (3): the operator's force, N.
    - ``f_f`` (3): the master controller's feedback force, N; saturated to ``max_force_N``.
    - ``haptic_on`` (1, optional): below 0.5 the feedback is not displayed; unconnected = on.
    - ``clutch`` (1, optional): the dead-man switch (1 = hand on); unconnected = engaged.
    - ``p_m``, ``v_m`` (3 each): handle position (m) and velocity (m/s), master frame = W.
    - ``clutch_engaged`` (1): the clutch, sampled at this block's tick (for the master).
    - ``kinetic_energy`` (1): ``m_h |v_m|^2 / 2``, J.
    - ``port_powers`` (2): ``[f_h . v_mid, f_f,displayed . v_mid]`` over the last step, W
      (positive into the device).
    - ``dissipated_power`` (1): damper ``b_h |v_mid|^2`` plus the wall's loss over the last step,
      W; ``KE+ - KE = h (sum(port_powers) - dissipated_power)`` to rounding.

    Args:
        params: mass, damping, workspace, force limit, rate (scenario ``haptic_device``).
    """

    def __init__(self, *, params: HapticDeviceParams):
        super().__init__()
        self.set_name("haptic_device")
        self._model = HapticDeviceModel(params)
        self._f_h = self.DeclareVectorInputPort("f_h", 3)
        self._f_f = self.DeclareVectorInputPort("f_f", 3)
        self._haptic_on = self.DeclareVectorInputPort("haptic_on", 1)
        self._clutch = self.DeclareVectorInputPort("clutch", 1)
        (self._p, self._v, self._engaged, self._ke, self._powers, self._dissipated) = (
            declare_held_outputs(
                self,
                p_m=params.initial_position_m,
                v_m=3,
                clutch_engaged=[1.0],
                kinetic_energy=1,
                port_powers=2,
                dissipated_power=1,
            )
        )
        declare_periodic_update(self, params.rate_hz, self._update)
        self._p_next = np.zeros(3)
        self._v_next = np.zeros(3)
        self._pp = np.zeros(2)
        self._ke_diss = np.zeros(2)
        self._engaged_value = np.ones(1)

    @property
    def model(self) -> HapticDeviceModel:
        """The wrapped maths."""
        return self._model

    def _update(self, context, discrete_state):
        display = True
        if self._haptic_on.HasValue(context):
            display = self._haptic_on.Eval(context)[0] >= 0.5
        engaged = 1.0
        if self._clutch.HasValue(context):
            engaged = 1.0 if self._clutch.Eval(context)[0] >= 0.5 else 0.0
        xd = context.get_discrete_state()
        model = self._model
        p_op, p_fb, p_diss = model.step(
            xd.get_value(self._p),
            xd.get_value(self._v),
            self._f_h.Eval(context),
            self._f_f.Eval(context),
            display,
            self._p_next,
            self._v_next,
        )
        self._pp[0] = p_op
        self._pp[1] = p_fb
        v = self._v_next
        self._ke_diss[0] = 0.5 * model.mass * float(v @ v)
        self._ke_diss[1] = p_diss
        self._engaged_value[0] = engaged
        discrete_state.set_value(self._p, self._p_next)
        discrete_state.set_value(self._v, v)
        discrete_state.set_value(self._engaged, self._engaged_value)
        discrete_state.set_value(self._ke, self._ke_diss[0:1])
        discrete_state.set_value(self._powers, self._pp)
        discrete_state.set_value(self._dissipated, self._ke_diss[1:2])
