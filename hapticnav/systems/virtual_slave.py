"""The ``virtual_slave``: the point mass whose state is the vehicle's reference."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from hapticnav.systems.held import declare_held_outputs, declare_periodic_update
from hapticnav.teleop.safety import MAX_PLANES
from hapticnav.teleop.virtual_slave import STEP_LABELS, VirtualSlaveDynamics, VirtualSlaveParams


class VirtualSlave(LeafSystem):
    """Point mass in gravity-less, friction-less space driven by eq. (2).

    .. pydrake_system::

        name: virtual_slave
        input_ports:
        - v_star
        - F_c (optional)
        - F_V (optional)
        - scaling (optional)
        - safety_limits (optional)
        - supervised_step (optional)
        output_ports:
        - x_v
        - v_v
        - a_v
        - kinetic_energy
        - port_powers
        - safety_force

    Paper, The Virtual Slave::

        m_v dv_v/dt = s_m b_v v* + s_c F_c + s_V F_V - b_v v_v     (= F_c + F_V + f_v^m at s = 1)

    with the supervisor's scale factors ``s = (s_m, s_c, s_V)`` on the active parts of the three
    ports (the damper ``-b_v v_v`` of ``f_v^m`` is never scaled). Integrated at
    ``params.rate_hz`` (default 1 kHz) by the scheme of :mod:`hapticnav.teleop.virtual_slave`:
    damper at the step midpoint, position with the new velocity; every power uses
    ``v_mid = (v + v+) / 2`` so that ``KE+ - KE = h sum(port_powers)`` to rounding.

    - ``v_star`` (3): the master's velocity command as received over the channel, m/s.
    - ``F_c`` (3, optional): the coupling force from the low-level controller, N; unconnected
      = 0 (a free slave).
    - ``F_V`` (3, optional): the vision force of eq. (1), N; unconnected = 0.
    - ``scaling`` (3, optional): the passivity supervisor's factors in [0, 1] for (master,
      coupling, vision); unconnected = 1 (no supervisor).
    - ``safety_limits`` (``4 MAX_PLANES``, optional): the ``safety_filter``'s rows
      ``[n_x, n_y, n_z, c]`` (:mod:`hapticnav.teleop.safety`): the new velocity is projected on
      ``n_i . v+ <= c_i``; unconnected = no filter (the paper's eq. (2) alone).
    - ``supervised_step`` (9, optional): the ``passivity_supervisor``'s ``slave_step``, this
      step as the supervisor's copy of these dynamics computed it from the same inputs and
      the same state (``v+``, the port powers, the safety force: the numbers the step below
      gives, to the bit); when connected the slave applies it (``x+ = x + h v+``) and reads
      none of the other inputs; unconnected = the slave steps its own dynamics.
    - ``x_v``, ``v_v`` (3 each): position (m) and velocity (m/s) in W, the vehicle's reference.
    - ``a_v`` (3): the acceleration of the last step, ``(v+ - v) / h``, m/s^2: the reference's
      acceleration feed-forward for the low-level controller (without it the vehicle lags while
      the slave accelerates and runs ahead while it brakes, and the coupling force of that
      tracking error pushes the slave past where the field stopped it).
    - ``kinetic_energy`` (1): ``m_v |v_v|^2 / 2``, J.
    - ``port_powers`` (3): over the last step, W, positive into the slave:
      ``[f_v^m . v_mid, s_c F_c . v_mid, s_V F_V . v_mid]`` with
      ``f_v^m = s_m b_v v* - b_v v_mid`` (the master port including its damper; the safety
      filter's dissipation is counted with the damper: ``- D_s``).
    - ``safety_force`` (3): the safety filter's force ``F_s`` over the last step, N (zero when
      it does not limit); it only ever takes kinetic energy out of the slave.

    Wire it with the ``passivity_supervisor`` (same rate, same instants): the supervisor's
    ``scaling`` output (computed from this block's state and the same inputs) feeds ``scaling``
    here, and its ``slave_step`` feeds ``supervised_step`` (the step is then computed once a
    tick, in the supervisor's copy); this block's outputs depend on its state only (``x_v``,
    ``v_v``, ``a_v`` are state output ports; the others, read by the loggers, computed ports
    of one state group), so there is no algebraic loop.

    Args:
        params: mass, damper, rate, initial state (scenario ``virtual_slave``).
    """

    def __init__(self, *, params: VirtualSlaveParams):
        super().__init__()
        self.set_name("virtual_slave")
        self._dyn = VirtualSlaveDynamics(params)
        self._v_star = self.DeclareVectorInputPort("v_star", 3)
        self._F_c = self.DeclareVectorInputPort("F_c", 3)
        self._F_V = self.DeclareVectorInputPort("F_V", 3)
        self._scaling = self.DeclareVectorInputPort("scaling", 3)
        self._limits = self.DeclareVectorInputPort("safety_limits", 4 * MAX_PLANES)
        self._supervised = self.DeclareVectorInputPort("supervised_step", len(STEP_LABELS))
        v0 = np.asarray(params.initial_velocity_m_per_s, float)
        self._x, self._v, self._a = declare_held_outputs(
            self, x_v=params.initial_position_m, v_v=v0, a_v=3
        )
        # What only the loggers read, [kinetic energy, port powers (3), safety force (3)]: one
        # state group written once a step, published by computed ports.
        self._energy = self.DeclareDiscreteState(np.r_[self._dyn.kinetic_energy(v0), np.zeros(6)])
        for name, where in (
            ("kinetic_energy", slice(0, 1)),
            ("port_powers", slice(1, 4)),
            ("safety_force", slice(4, 7)),
        ):
            self.DeclareVectorOutputPort(
                name,
                where.stop - where.start,
                lambda context, output, where=where: self._calc_energy(context, output, where),
                {self.discrete_state_ticket(self._energy)},
            )
        declare_periodic_update(self, params.rate_hz, self._update)
        self._zero3 = (0.0, 0.0, 0.0)
        self._ones3 = (1.0, 1.0, 1.0)
        self._rate = 1.0 / self._dyn.h
        # Output buffers (set_value copies them into the state).
        self._x_next, self._v_next, self._a_next = np.zeros(3), np.zeros(3), np.zeros(3)
        self._energy_next = np.zeros(7)

    @property
    def dynamics(self) -> VirtualSlaveDynamics:
        """The wrapped maths."""
        return self._dyn

    def set_state(self, context, *, x_v, v_v=(0.0, 0.0, 0.0)) -> None:
        """Sets the slave's position and velocity (and its kinetic energy) in ``context``."""
        v_v = np.asarray(v_v, float)
        context.get_mutable_discrete_state(self._x).SetFromVector(np.asarray(x_v, float))
        context.get_mutable_discrete_state(self._v).SetFromVector(v_v)
        energy = context.get_mutable_discrete_state(self._energy)
        energy.SetAtIndex(0, self._dyn.kinetic_energy(v_v))

    def _update(self, context, discrete_state):
        if self._supervised.HasValue(context):
            self._apply(self._supervised.Eval(context).tolist(), discrete_state)
            return
        dyn = self._dyn
        F_c = self._F_c.Eval(context) if self._F_c.HasValue(context) else self._zero3
        F_V = self._F_V.Eval(context) if self._F_V.HasValue(context) else self._zero3
        s = self._scaling.Eval(context) if self._scaling.HasValue(context) else self._ones3
        if self._limits.HasValue(context):
            dyn.set_safety_limits(self._limits.Eval(context))
        rows = dyn.scaled_rows(self._v_star.Eval(context), F_c, F_V, s)
        # The update's discrete_state starts as a copy of the context's.
        v = discrete_state.get_value(self._v).tolist()
        x_next, v_next, D = dyn.step_rows(discrete_state.get_value(self._x), v, rows)
        nx, ny, nz = v_next
        rate = self._rate
        p0, p1, p2 = dyn.power_values
        self._x_next[:] = x_next
        self._v_next[:] = v_next
        self._a_next[:] = ((nx - v[0]) * rate, (ny - v[1]) * rate, (nz - v[2]) * rate)
        energy = self._energy_next
        energy[0] = 0.5 * dyn.mass * (nx * nx + ny * ny + nz * nz)
        energy[1:4] = (p0 - D, p1, p2)
        energy[4:7] = dyn.safety.force
        discrete_state.set_value(self._x, self._x_next)
        discrete_state.set_value(self._v, self._v_next)
        discrete_state.set_value(self._a, self._a_next)
        discrete_state.set_value(self._energy, energy)

    def _apply(self, step, discrete_state) -> None:
        """The step ``[v+, port powers, F_s]`` (floats) computed by the supervisor's copy of
        the dynamics: the same arithmetic as :meth:`VirtualSlaveDynamics.step_rows` from
        ``v+`` on."""
        nx, ny, nz, p0, p1, p2, sx, sy, sz = step
        vx, vy, vz = discrete_state.get_value(self._v).tolist()
        px, py, pz = discrete_state.get_value(self._x).tolist()
        h, rate = self._dyn.h, self._rate
        self._x_next[:] = (nx * h + px, ny * h + py, nz * h + pz)
        self._v_next[:] = (nx, ny, nz)
        self._a_next[:] = ((nx - vx) * rate, (ny - vy) * rate, (nz - vz) * rate)
        self._energy_next[:] = (
            0.5 * self._dyn.mass * (nx * nx + ny * ny + nz * nz),
            p0,
            p1,
            p2,
            sx,
            sy,
            sz,
        )
        discrete_state.set_value(self._x, self._x_next)
        discrete_state.set_value(self._v, self._v_next)
        discrete_state.set_value(self._a, self._a_next)
        discrete_state.set_value(self._energy, self._energy_next)

    def _calc_energy(self, context, output, where: slice) -> None:
        output.SetFromVector(context.get_discrete_state(self._energy).get_value()[where])
