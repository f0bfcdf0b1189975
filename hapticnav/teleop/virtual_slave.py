"""The virtual slave: a point mass in gravity-less, friction-less space (no Drake import).

Paper, The Virtual Slave, eq. (2)::

    m_v dv_v/dt = F_c + F_V + f_v^m,      f_v^m = b_v (v* - v_v)

We split the master force into its *active* part ``u_m = b_v v*`` (a force source driven by the
master's command) and the damper ``-b_v v_v`` that belongs to the slave (it dissipates and is
never scaled). The passivity supervisor may scale each active force by ``s_i in [0, 1]``::

    m_v dv_v/dt = s_m u_m + s_c F_c + s_V F_V - b_v v_v

Scheme (period h, the inputs and scale factors held over the step): the damper at the step
midpoint (trapezoidal, A-stable for any ``h b_v / m_v``), then the position with the new
velocity (semi-implicit Euler)::

    v+ = ((m_v - h b_v / 2) v + h F_a) / (m_v + h b_v / 2),   F_a = s_m u_m + s_c F_c + s_V F_V
    x+ = x + h v+

With ``v_mid = (v + v+) / 2`` every power is ``force . v_mid`` and the discrete energy balance
is exact to rounding (``m_v (v+ - v) = h (F_a - b_v v_mid)``)::

    KE+ - KE = h (P_m + P_c + P_V - D),   P_i = s_i F_i . v_mid,   D = b_v |v_mid|^2 >= 0

The slave's *port* powers (what its ``port_powers`` output shows) are the physical ones: the
master port carries ``f_v^m = s_m u_m - b_v v_mid`` so ``P_master = f_v^m . v_mid = P_m - D``,
and ``KE+ - KE = h (P_master + P_c + P_V)``.

Safety filter (optional, :mod:`hapticnav.teleop.safety`): given the step's limits
``n_i . v+ <= c_i`` (:meth:`VirtualSlaveDynamics.set_safety_limits`), the new velocity is
projected on them, ``v+ = v_u + c2 F_s``, so ``v_mid`` gains ``c F_s``. ``F_s`` is dissipative
(``D_s = -F_s . v_mid >= 0``) and is counted with the damper: ``D`` below means ``b_v |v_mid|^2
+ D_s``, the master port's power is ``P_m - D`` and the balance above is unchanged.
"""

from dataclasses import dataclass, field

import numpy as np

from hapticnav.common.errors import check_nonnegative, check_positive, check_vector
from hapticnav.teleop import DampedMassStep, dotted, xyz
from hapticnav.teleop.safety import VelocityFilter

#: Order of the active ports in every per-port vector (scaling, powers).
PORT_NAMES = ("master", "coupling", "vision")
#: Columns of one step's results as the ``passivity_supervisor`` hands them to the
#: ``virtual_slave`` (its ``slave_step`` output): the new velocity ``v+`` (m/s), the slave's
#: port powers over the step (W, as its ``port_powers``: the master port including the damper
#: and the safety filter's dissipation) and the safety filter's force ``F_s`` (N).
STEP_LABELS = ["vx", "vy", "vz", "P_master", "P_coupling", "P_vision", "Fsx", "Fsy", "Fsz"]


@dataclass
class VirtualSlaveParams:
    """The point-mass virtual slave (block ``virtual_slave``)."""

    # Update rate, Hz (default 1 kHz).
    rate_hz: float = 1000.0
    # Mass m_v, kg (the paper gives none; the vehicle's 0.75 kg, so that the slave's dynamics
    # are a reference the real vehicle can follow).
    mass_kg: float = 0.75
    # Master damper b_v of eq. (2), N s/m. 3 N s/m gives a 0.25 s time constant with 0.75 kg,
    # and a master force of a few newtons (b_v v_max = 3 N at 1 m/s).
    damping_N_s_per_m: float = 3.0
    # Initial position x_v(0) in W, m (the builder sets the vehicle's initial position).
    initial_position_m: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    # Initial velocity v_v(0) in W, m/s.
    initial_velocity_m_per_s: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])

    def validate(self, prefix: str = "virtual_slave") -> None:
        """Raises ConfigError naming ``prefix.<field>`` for the first bad field."""
        check_positive(dotted(prefix, "rate_hz"), self.rate_hz)
        check_positive(dotted(prefix, "mass_kg"), self.mass_kg)
        check_nonnegative(dotted(prefix, "damping_N_s_per_m"), self.damping_N_s_per_m)
        check_vector(dotted(prefix, "initial_position_m"), self.initial_position_m, 3)
        check_vector(dotted(prefix, "initial_velocity_m_per_s"), self.initial_velocity_m_per_s, 3)


class VirtualSlaveDynamics:
    """The step of the module docstring, with its constants precomputed.

    ``v+ = a v + c2 F_a`` and ``v_mid = a_mid v + c F_a`` with ``a = (m - h b/2)/(m + h b/2)``,
    ``c2 = h / (m + h b/2)``, ``a_mid = (1 + a)/2``, ``c = c2 / 2``.

    Args:
        params: :class:`VirtualSlaveParams`.
        period_s: step h, s (default ``1 / params.rate_hz``).
    """

    def __init__(self, params: VirtualSlaveParams, period_s: float | None = None):
        self.params = params
        h = 1.0 / params.rate_hz if period_s is None else float(period_s)
        step = DampedMassStep(params.mass_kg, params.damping_N_s_per_m, h)
        self.h, self.mass, self.damping = step.h, step.mass, step.damping
        self.a, self.c2 = step.a, step.c2
        self.a_mid = 0.5 * (1.0 + self.a)
        self.c = 0.5 * self.c2
        self.safety = VelocityFilter(self.c2)
        self._v_u = np.zeros(3)
        self._rows = ((0.0,) * 3,) * 3
        self._F_a = self._mid = self._v = (0.0, 0.0, 0.0)
        #: ``F_i . v_mid`` of the last :meth:`midpoint` (master, coupling, vision), W, floats.
        self.power_values = (0.0, 0.0, 0.0)
        #: ``D_s = -F_s . v_mid`` (>= 0) of the last :meth:`midpoint`, W.
        self.safety_dissipation = 0.0

    # The last step's vectors as arrays (the maths keeps them as floats: at 1 kHz numpy's
    # per-call cost is most of the time, see hapticnav.teleop.xyz).
    @property
    def forces(self) -> np.ndarray:
        """The active forces of the last step, rows: scaled master, coupling, vision, N."""
        return np.array(self._rows)

    @property
    def F_a(self) -> np.ndarray:
        """Their sum, N."""
        return np.array(self._F_a)

    @property
    def v_mid(self) -> np.ndarray:
        """``v_mid`` of the last :meth:`midpoint`, m/s."""
        return np.array(self._mid)

    @property
    def powers(self) -> np.ndarray:
        """The active powers ``F_i . v_mid`` of the last step, W."""
        return np.array(self.power_values)

    def set_safety_limits(self, rows) -> None:
        """The safety filter's rows ``[n_x, n_y, n_z, c]`` for the next steps (rows with a zero
        normal are unused; an empty array switches the filter off)."""
        self.safety.set_limits(rows)

    def scaled_rows(self, v_star, F_c, F_V, scaling):
        """``(s_m b_v v*, s_c F_c, s_V F_V)`` as three 3-tuples of floats, N."""
        s_m, s_c, s_V = xyz(scaling)
        b = self.damping * s_m
        ax, ay, az = xyz(v_star)
        cx, cy, cz = xyz(F_c)
        vx, vy, vz = xyz(F_V)
        return (
            (ax * b, ay * b, az * b),
            (cx * s_c, cy * s_c, cz * s_c),
            (vx * s_V, vy * s_V, vz * s_V),
        )

    def scaled_forces(self, v_star, F_c, F_V, scaling) -> np.ndarray:
        """:meth:`scaled_rows` as a 3 x 3 array (rows: master, coupling, vision)."""
        return np.array(self.scaled_rows(v_star, F_c, F_V, scaling))

    def midpoint_rows(self, v, rows) -> tuple[float, float, float]:
        """``v_mid`` for the given active forces (three rows of 3, e.g. :meth:`scaled_rows`),
        as floats; the safety filter (if it has limits) projects the step."""
        (ax, ay, az), (bx, by, bz), (cx, cy, cz) = rows
        Fx, Fy, Fz = ax + bx + cx, ay + by + cy, az + bz + cz
        vx, vy, vz = xyz(v)
        a, c = self.a_mid, self.c
        mx, my, mz = vx * a + c * Fx, vy * a + c * Fy, vz * a + c * Fz
        self.safety_dissipation = 0.0
        if self.safety.has_limits:
            v_u = self._v_u
            v_u[:] = (mx * 2.0 - vx, my * 2.0 - vy, mz * 2.0 - vz)
            F_s = self.safety.project(v, v_u)
            if self.safety.active:
                sx, sy, sz = F_s.tolist()
                mx, my, mz = mx + c * sx, my + c * sy, mz + c * sz
                self.safety_dissipation = -(sx * mx + sy * my + sz * mz)
        self._rows, self._F_a = rows, (Fx, Fy, Fz)
        self._mid, self._v = (mx, my, mz), (vx, vy, vz)
        return self._mid

    def midpoint(self, v, forces: np.ndarray) -> np.ndarray:
        """``v_mid`` for the given active forces (3 x 3 rows), m/s."""
        rows = forces.tolist() if type(forces) is np.ndarray else forces
        return np.array(self.midpoint_rows(v, rows))

    def active_powers(self) -> tuple[float, float, float]:
        """``F_i . v_mid`` of the last :meth:`midpoint` (also left in ``self.power_values``), W."""
        mx, my, mz = self._mid
        p = tuple(fx * mx + fy * my + fz * mz for fx, fy, fz in self._rows)
        self.power_values = p
        return p

    def next_velocity(self) -> tuple[float, float, float]:
        """``v+ = 2 v_mid - v`` of the last :meth:`midpoint` (what :meth:`step_rows` returns
        as the new velocity), m/s, floats."""
        mx, my, mz = self._mid
        vx, vy, vz = self._v
        return mx * 2.0 - vx, my * 2.0 - vy, mz * 2.0 - vz

    def dissipation(self) -> float:
        """``D = b_v |v_mid|^2 + D_s`` of the last :meth:`midpoint` (damper, safety filter), W."""
        mx, my, mz = self._mid
        return self.damping * (mx * mx + my * my + mz * mz) + self.safety_dissipation

    def step_rows(self, x, v, rows):
        """One period with the active forces ``rows`` (as :meth:`scaled_rows`): returns
        ``(x+, v+, D)`` (3-tuples of floats and the dissipation ``D = b_v |v_mid|^2 + D_s``);
        leaves the active powers in ``self.power_values`` and the safety filter's force in
        ``self.safety.force``."""
        self.midpoint_rows(v, rows)
        nx, ny, nz = self.next_velocity()
        px, py, pz = xyz(x)
        h = self.h
        self.active_powers()
        return (nx * h + px, ny * h + py, nz * h + pz), (nx, ny, nz), self.dissipation()

    def step(self, x, v, forces: np.ndarray, x_out, v_out) -> float:
        """Advances one period with the active forces ``forces`` (rows as in ``scaled_forces``).

        Writes ``x+``, ``v+``; leaves the active powers ``F_i . v_mid`` in ``self.powers``;
        returns the dissipation ``D = b_v |v_mid|^2 + D_s`` (damper and safety filter; the
        filter's force is in ``self.safety.force``).
        """
        rows = forces.tolist() if type(forces) is np.ndarray else forces
        x_next, v_next, D = self.step_rows(x, v, rows)
        v_out[:] = v_next
        x_out[:] = x_next
        return D

    def kinetic_energy(self, v) -> float:
        """``0.5 m_v |v|^2``, J."""
        return 0.5 * self.mass * float(np.dot(v, v))
