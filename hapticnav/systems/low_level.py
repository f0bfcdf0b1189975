"""The ``low_level_controller``: tracks the virtual slave with the underactuated vehicle."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from hapticnav.config.scenario import LowLevelControllerParams
from hapticnav.control.flight import (
    CascadedFlightController,
    PositionIntegral,
    VehicleProperties,
    coupling_force,
    ground_idle,
    on_the_ground,
)


class LowLevelController(LeafSystem):
    """Position loop -> attitude and collective thrust -> four rotor thrusts; yields F_c.

    .. pydrake_system::

        name: low_level_controller
        input_ports:
        - vehicle_state
        - x_desired
        - v_desired
        - a_desired (optional)
        output_ports:
        - rotor_thrusts
        - F_c

    The maths is :class:`hapticnav.control.flight.CascadedFlightController` (a geometric
    attitude loop on SO(3) under a PD position loop, yaw held at ``yaw_rad``; a PID with a
    finite ``position_integral_time_s``, whose integral term
    :class:`~hapticnav.control.flight.PositionIntegral` is discrete state, clamped): like the AscTec
    autopilot of the paper's vehicle it regulates attitude and total thrust, and here also the
    position (paper, Low-Level Control: "track the desired state of the virtual slave").

    It also yields the viscoelastic coupling force to the virtual slave (paper, Fig. 9)::

        F_c = K_c (x_r - x_v) + B_c (v_r - v_v)    [N, in W]

    with x_r, v_r the vehicle's position and velocity and x_v, v_v the desired ones (the virtual
    slave's state).

    On the floor (the reference and the estimated altitude both within
    :data:`~hapticnav.control.flight.GROUND_MARGIN_M` of the vehicle's resting height,
    :func:`~hapticnav.control.flight.on_the_ground`) every rotor idles at
    ``params.ground_idle_thrust_fraction`` of its hover thrust
    (:func:`~hapticnav.control.flight.ground_idle`; no moments) and the integral term holds:
    the floor carries the rest of the weight and holds the attitude, as a flight stack idles
    its rotors on the ground, so that a vehicle waiting for its take-off stands still whatever
    its estimate's errors.

    Both outputs are discrete state updated at ``params.rate_hz`` (default 500 Hz), so they are
    held between updates and never recomputed at plant steps.

    - ``vehicle_state`` (13): free-body state ``[q_wxyz, p_WB, w_WB, v_WB]`` (the plant's state
      output for the vehicle, or an estimator's output in the same layout).
    - ``x_desired``, ``v_desired`` (3 each): reference position (m) and velocity (m/s) in W.
    - ``a_desired`` (3, optional): feed-forward acceleration, m/s^2; unconnected means zero.
    - ``rotor_thrusts`` (4): rotor thrust commands in N, in [0, max_rotor_thrust_N].
    - ``F_c`` (3): the coupling force, N.

    Args:
        params: rates and gains (scenario ``low_level_controller``).
        vehicle: mass, inertia, arm length, moment ratio, rotor saturation (from the plant).
        yaw_rad: the held yaw.
    """

    def __init__(
        self,
        *,
        params: LowLevelControllerParams,
        vehicle: VehicleProperties,
        yaw_rad: float = 0.0,
    ):
        super().__init__()
        self._control = CascadedFlightController(
            vehicle=vehicle,
            position_wn=params.position_natural_frequency_rad_per_s,
            position_zeta=params.position_damping_ratio,
            attitude_wn=params.attitude_natural_frequency_rad_per_s,
            attitude_zeta=params.attitude_damping_ratio,
            max_tilt_rad=np.radians(params.max_tilt_deg),
            yaw_rad=yaw_rad,
        )
        self._integral = PositionIntegral(
            position_wn=params.position_natural_frequency_rad_per_s,
            integral_time_s=params.position_integral_time_s,
            band=params.position_integral_band_m,
            max_accel=params.position_integral_max_m_per_s2,
            dt=1.0 / params.rate_hz,
        )
        fraction = params.ground_idle_thrust_fraction
        self._rest_height = vehicle.rest_height_m
        # The rotor thrusts on the floor, N (None: no ground idle).
        self._idle = (
            ground_idle(self._control.hover_thrusts(), fraction) if fraction < 1.0 else None
        )
        self._K_c = params.coupling_stiffness_N_per_m
        self._B_c = params.coupling_damping_N_s_per_m
        self._state = self.DeclareVectorInputPort("vehicle_state", 13)
        self._x_d = self.DeclareVectorInputPort("x_desired", 3)
        self._v_d = self.DeclareVectorInputPort("v_desired", 3)
        self._a_d = self.DeclareVectorInputPort("a_desired", 3)
        initial = np.concatenate([self._control.hover_thrusts(), np.zeros(3)])
        self._thrusts = self.DeclareDiscreteState(BasicVector(initial[:4]))
        self._F_c = self.DeclareDiscreteState(3)
        # The position loop's integral term a_i (m/s^2), when it has one.
        self._a_i = self.DeclareDiscreteState(3) if self._integral.active else None
        self.DeclareStateOutputPort("rotor_thrusts", self._thrusts)
        self.DeclareStateOutputPort("F_c", self._F_c)
        self.DeclarePeriodicDiscreteUpdateEvent(
            period_sec=1.0 / params.rate_hz, offset_sec=0.0, update=self._update
        )
        self._zero3 = np.zeros(3)

    @property
    def controller(self) -> CascadedFlightController:
        """The wrapped maths."""
        return self._control

    def _update(self, context, discrete_state):
        state = self._state.Eval(context)
        x_d = self._x_d.Eval(context)
        v_d = self._v_d.Eval(context)
        a_d = self._a_d.Eval(context) if self._a_d.HasValue(context) else self._zero3
        grounded = self._idle is not None and on_the_ground(
            float(x_d[2]), float(state[6]), self._rest_height
        )
        if grounded:
            thrusts = self._idle  # and the integral term holds
        elif self._a_i is None:
            thrusts = self._control.compute(state, x_d, v_d, a_d)
        else:
            a_i = context.get_discrete_state(self._a_i).get_value()
            thrusts = self._control.compute(state, x_d, v_d, a_d, a_i)
            discrete_state.set_value(self._a_i, self._integral.step(a_i, x_d, state[4:7]))
        discrete_state.set_value(self._thrusts, thrusts)
        discrete_state.set_value(
            self._F_c, coupling_force(state[4:7], state[10:13], x_d, v_d, self._K_c, self._B_c)
        )
