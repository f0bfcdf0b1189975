"""The master side: the Omega.6-like haptic device and the master law (no Drake import).

Device (sub-model ``haptic_device`` of the block ``master``): three actuated translational axes,
each a handle mass with viscous damping (paper, Experiments: "three of which are translational
actuated axes")::

    m_h dv_m/dt = f_h + f_f,displayed - b_h v_m,     dp_m/dt = v_m

inside a finite workspace W_H, a ball of radius ``workspace_radius_m`` (~80 mm, the Omega.6's
usable translational range is about 160 mm across). The displayed feedback is saturated to the
device's force limit (~12 N, the Omega.6's continuous translational force).

Scheme (period h, inputs held over the step): semi-implicit Euler with the damper at the step
midpoint, i.e. velocity first, then position with the *new* velocity::

    v+ = ((m_h - h b_h / 2) v + h (f_h + f_f)) / (m_h + h b_h / 2)
    p+ = p + h v+

then the workspace clamp: if ``|p+| > R``, ``p+ <- R p+/|p+|`` and the outward radial component
of ``v+`` is removed (a perfectly plastic wall). With ``v_mid = (v + v+) / 2`` (before the clamp)
the kinetic-energy balance is exact to rounding::

    KE+ - KE = h (f_h . v_mid + f_f . v_mid - b_h |v_mid|^2) - E_wall

Master law (sub-model ``master_controller``; paper, The Master System)::

    v* = alpha p_m              (zero when the clutch / dead-man is released)
    f_f = sat_{f_max}( k_f (v_v / alpha - p_m) )

with ``alpha = v_max / p_max`` in 1/s (``docs/design.md`` section 3: the paper prints v_max /
f_max, which is not
dimensionally a speed per metre; we use the maximum speed over the workspace radius).

The master side also meters the energy it sends to the slave's tank (``docs/design.md`` section 3):
cumulatively, ``E_sent += h (max(-f_f,displayed . v_m, 0) + P_budget engaged)`` — the mechanical
work the operator does against the feedback (the energy absorbed by the master controller's
port) plus an optional bounded power budget while the hand holds the handle.
"""

import math
from dataclasses import dataclass, field

import numpy as np

from hapticnav.common.errors import ConfigError, check_nonnegative, check_positive, check_vector
from hapticnav.teleop import DampedMassStep, dotted, saturated, xyz


@dataclass
class HapticDeviceParams:
    """The Omega.6-like master device (sub-model ``haptic_device`` of the block ``master``)."""

    # Update rate, Hz (paper, Experiments: "The local controller runs ... at about 2.5 kHz"):
    # the ``master`` block's substep.
    rate_hz: float = 2500.0
    # Effective translational mass of the handle m_h, kg (not in the paper; a delta-type
    # device with gravity compensation, assumed).
    handle_mass_kg: float = 0.2
    # Viscous damping of the handle b_h, N s/m (the device's own friction plus the local
    # controller's damping; assumed).
    damping_N_s_per_m: float = 2.0
    # Radius of the ball-shaped workspace W_H about the centre, m (the Omega.6's, about +-80 mm).
    workspace_radius_m: float = 0.08
    # Force limit on the displayed feedback f_f, N (Omega.6: ~12 N continuous).
    max_force_N: float = 12.0
    # Initial handle position, m (inside the workspace).
    initial_position_m: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])

    def validate(self, prefix: str = "haptic_device") -> None:
        """Raises ConfigError naming ``prefix.<field>`` for the first bad field."""
        check_positive(dotted(prefix, "rate_hz"), self.rate_hz)
        check_positive(dotted(prefix, "handle_mass_kg"), self.handle_mass_kg)
        check_nonnegative(dotted(prefix, "damping_N_s_per_m"), self.damping_N_s_per_m)
        check_positive(dotted(prefix, "workspace_radius_m"), self.workspace_radius_m)
        check_positive(dotted(prefix, "max_force_N"), self.max_force_N)
        check_vector(dotted(prefix, "initial_position_m"), self.initial_position_m, 3)
        norm = math.sqrt(sum(float(v) ** 2 for v in self.initial_position_m))
        if norm > self.workspace_radius_m:
            raise ConfigError(
                f"{dotted(prefix, 'initial_position_m')}: got {self.initial_position_m!r}; "
                f"allowed: a point within workspace_radius_m = {self.workspace_radius_m!r}"
            )


@dataclass
class MasterParams:
    """The master controller (sub-model ``master_controller`` of the block ``master``)."""

    # Update rate, Hz (the device's local loop: paper, Experiments, "about 2.5 kHz"): the
    # substep of the ``master`` block (hand, device, law, tank), equal to haptic_device.rate_hz
    # and operator.rate_hz.
    rate_hz: float = 2500.0
    # Rate of the ``master`` block's event, Hz: each event runs rate_hz / event_rate_hz
    # substeps of 1 / rate_hz s (an integer >= 1). 500 Hz: 5 substeps, at instants shared with
    # the 1 kHz channel it reads v_v from and that reads its v* and packets (v_v is held
    # 2 ms instead of 1 ms); rate_hz gives one substep per event.
    event_rate_hz: float = 500.0
    # Maximum commanded speed of the virtual slave v_max, m/s (paper: "the maximum velocity
    # imposed by the user"; 1 m/s suits a 7 x 9 m indoor capture area).
    max_speed_m_per_s: float = 1.0
    # Master displacement that commands v_max, m (p_max; the workspace radius of the device).
    max_position_m: float = 0.08
    # Feedback stiffness k_f, N/m ("a proportional gain in units of a spring"). 150 N/m gives
    # the 12 N limit at the full 80 mm stroke when the slave does not move.
    feedback_stiffness_N_per_m: float = 150.0
    # Saturation of f_f, N (the device's force limit, ~12 N).
    max_force_N: float = 12.0
    # Meter the operator's work against the displayed feedback into the energy packets.
    meter_operator_work: bool = True
    # Power budget added to the packets while the clutch is engaged, W (0: only metered work).
    # A rate-control master holding a constant displacement does no work, so a vehicle fighting
    # drag needs a budget; keep it small (it bounds the energy growth rate of the slave side).
    energy_budget_power_W: float = 0.0

    def validate(self, prefix: str = "master") -> None:
        """Raises ConfigError naming ``prefix.<field>`` for the first bad field."""
        check_positive(dotted(prefix, "rate_hz"), self.rate_hz)
        check_positive(dotted(prefix, "event_rate_hz"), self.event_rate_hz)
        ratio = self.rate_hz / self.event_rate_hz
        if round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-9 * ratio:
            raise ConfigError(
                f"{dotted(prefix, 'event_rate_hz')}: got {self.event_rate_hz!r}; allowed: "
                f"rate_hz = {self.rate_hz!r} divided by an integer >= 1 (e.g. 500, 2500)"
            )
        check_positive(dotted(prefix, "max_speed_m_per_s"), self.max_speed_m_per_s)
        check_positive(dotted(prefix, "max_position_m"), self.max_position_m)
        check_nonnegative(
            dotted(prefix, "feedback_stiffness_N_per_m"), self.feedback_stiffness_N_per_m
        )
        check_positive(dotted(prefix, "max_force_N"), self.max_force_N)
        if not isinstance(self.meter_operator_work, bool):
            raise ConfigError(
                f"{dotted(prefix, 'meter_operator_work')}: got {self.meter_operator_work!r}; "
                "allowed: true or false"
            )
        check_nonnegative(dotted(prefix, "energy_budget_power_W"), self.energy_budget_power_W)

    @property
    def alpha(self) -> float:
        """Velocity scaling alpha = v_max / p_max, 1/s."""
        return self.max_speed_m_per_s / self.max_position_m

    @property
    def substeps(self) -> int:
        """Substeps of 1 / rate_hz per event of the ``master`` block (validated params)."""
        return int(round(self.rate_hz / self.event_rate_hz))


def check_substep_rates(operator, device: HapticDeviceParams, master: MasterParams) -> None:
    """Raises ConfigError when ``operator.rate_hz`` or ``master.rate_hz`` differs from
    ``haptic_device.rate_hz`` (the ``master`` block steps hand, device, law and tank in one
    substep; ``operator``: an ``OperatorParams``)."""
    for name, value in (("operator.rate_hz", operator.rate_hz), ("master.rate_hz", master.rate_hz)):
        if value != device.rate_hz:
            raise ConfigError(
                f"{name}: got {value!r}; allowed: haptic_device.rate_hz = {device.rate_hz!r} "
                "(the master block steps hand, device, law and tank in one substep)"
            )


class HapticDeviceModel:
    """One step of the device dynamics (see the module docstring for the scheme).

    Args:
        params: :class:`HapticDeviceParams`.
        period_s: step h, s (default ``1 / params.rate_hz``).
    """

    def __init__(self, params: HapticDeviceParams, period_s: float | None = None):
        self.params = params
        h = 1.0 / params.rate_hz if period_s is None else float(period_s)
        step = DampedMassStep(params.handle_mass_kg, params.damping_N_s_per_m, h)
        self.h, self.mass, self.damping = step.h, step.mass, step.damping
        self._a, self._c = step.a, step.c2
        self.radius = params.workspace_radius_m
        self.max_force = params.max_force_N
        # The last step's displayed feedback and midpoint velocity, 3-tuples.
        self.v_mid = (0.0, 0.0, 0.0)
        self.f_displayed = (0.0, 0.0, 0.0)

    def step(self, p, v, f_h, f_f, display: bool, p_out, v_out) -> tuple[float, float, float]:
        """Advances one period; writes p+, v+ into ``p_out``, ``v_out``.

        Returns ``(P_operator, P_feedback, P_dissipated)`` in W over the step: the operator's
        and the displayed feedback's power ``f . v_mid`` and the damper + wall loss, so that
        ``KE+ - KE = h (P_operator + P_feedback - P_dissipated)`` to rounding. The displayed
        (saturated, possibly zeroed) feedback is left in ``self.f_displayed``, the step's
        midpoint velocity in ``self.v_mid``.
        """
        p_next, v_next, p_op, p_fb, p_diss = self.step_xyz(p, v, f_h, f_f, display)
        p_out[:] = p_next
        v_out[:] = v_next
        return p_op, p_fb, p_diss

    def step_xyz(self, p, v, f_h, f_f, display: bool):
        """:meth:`step` on 3-tuples of floats (or arrays): returns ``(p+, v+, P_operator,
        P_feedback, P_dissipated)`` with ``p+``, ``v+`` tuples, and sets ``f_displayed`` and
        ``v_mid`` as :meth:`step` does. (The ``master`` block's substeps run on tuples: at
        2.5 kHz numpy's per-call cost on 3-vectors dominates the arithmetic.)"""
        hx, hy, hz = xyz(f_h)
        if display:
            fx, fy, fz = saturated(*xyz(f_f), self.max_force)
        else:
            fx = fy = fz = 0.0
        self.f_displayed = (fx, fy, fz)
        vx, vy, vz = xyz(v)
        a, c = self._a, self._c
        # v+ = a v + c (f_h + f_displayed)
        nx = a * vx + c * (hx + fx)
        ny = a * vy + c * (hy + fy)
        nz = a * vz + c * (hz + fz)
        mx, my, mz = 0.5 * (vx + nx), 0.5 * (vy + ny), 0.5 * (vz + nz)
        self.v_mid = (mx, my, mz)
        p_op = hx * mx + hy * my + hz * mz
        p_fb = fx * mx + fy * my + fz * mz
        p_diss = self.damping * (mx * mx + my * my + mz * mz)
        h = self.h
        qx, qy, qz = xyz(p)
        qx, qy, qz = qx + h * nx, qy + h * ny, qz + h * nz
        r = math.sqrt(qx * qx + qy * qy + qz * qz)
        if r > self.radius:
            ke_before_clamp = 0.5 * self.mass * (nx * nx + ny * ny + nz * nz)
            k = self.radius / r
            qx, qy, qz = qx * k, qy * k, qz * k
            ux, uy, uz = qx / self.radius, qy / self.radius, qz / self.radius
            radial = nx * ux + ny * uy + nz * uz
            if radial > 0.0:
                nx, ny, nz = nx - radial * ux, ny - radial * uy, nz - radial * uz
                ke_after = 0.5 * self.mass * (nx * nx + ny * ny + nz * nz)
                p_diss += (ke_before_clamp - ke_after) / h
        return (qx, qy, qz), (nx, ny, nz), p_op, p_fb, p_diss


class MasterLaw:
    """The master controller's maths (see the module docstring).

    Args:
        params: :class:`MasterParams`.
        period_s: step h for the energy metering, s (default ``1 / params.rate_hz``).
    """

    def __init__(self, params: MasterParams, period_s: float | None = None):
        self.params = params
        self.h = 1.0 / params.rate_hz if period_s is None else float(period_s)
        self.alpha = params.alpha
        self.k_f = params.feedback_stiffness_N_per_m
        self.max_force = params.max_force_N
        self.budget = params.energy_budget_power_W
        self.meter = params.meter_operator_work

    def velocity_command(self, p_m, engaged: bool, out: np.ndarray) -> np.ndarray:
        """``v* = alpha p_m`` (zero when the clutch is released), into ``out``."""
        out[:] = self.velocity_command_xyz(p_m, engaged)
        return out

    def velocity_command_xyz(self, p_m, engaged: bool) -> tuple[float, float, float]:
        """:meth:`velocity_command` as a 3-tuple."""
        if not engaged:
            return 0.0, 0.0, 0.0
        x, y, z = xyz(p_m)
        alpha = self.alpha
        return x * alpha, y * alpha, z * alpha

    def feedback_force(self, p_m, v_v, out: np.ndarray) -> np.ndarray:
        """``f_f = sat(k_f (v_v / alpha - p_m))``, into ``out``."""
        out[:] = self.feedback_force_xyz(p_m, v_v)
        return out

    def feedback_force_xyz(self, p_m, v_v) -> tuple[float, float, float]:
        """:meth:`feedback_force` as a 3-tuple."""
        px, py, pz = xyz(p_m)
        vx, vy, vz = xyz(v_v)
        g, k = 1.0 / self.alpha, self.k_f
        return saturated((vx * g - px) * k, (vy * g - py) * k, (vz * g - pz) * k, self.max_force)

    def metered_energy(self, f_f_displayed, v_m, engaged: bool) -> float:
        """Energy (J, >= 0) the master side puts into the packets over one period."""
        energy = 0.0
        if self.meter:
            fx, fy, fz = xyz(f_f_displayed)
            vx, vy, vz = xyz(v_m)
            energy = max(-(fx * vx + fy * vy + fz * vz), 0.0) * self.h
        if engaged:
            energy += self.budget * self.h
        return energy
