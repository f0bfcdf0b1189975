"""The passivity supervisor of the virtual slave: an energy tank (no Drake import).

``docs/design.md`` section 3 (after Franken et al. T-RO 2011, Ferraguti et al. T-RO 2015; the
paper's
"passivity-enforcing supervisor" of [28]). The tank holds ``T = x_t^2 / 2`` (J). Over one step
of the virtual slave (period h, see :mod:`hapticnav.teleop.virtual_slave` for the scheme and
``v_mid``)::

    T+ = min( T + h (D + D_c) + E_r - h sum_i max(P_i, 0),  T_max )

- ``D = b_v |v_mid|^2 + D_s``: the slave's damper b_v and, when the safety filter acts, its
  dissipation ``D_s`` (:mod:`hapticnav.teleop.safety`; both always >= 0);
- ``D_c >= 0``: the coupling damper's dissipation ``B_c |v_r - v_v|^2`` if the low-level side
  provides it (optional input; zero otherwise);
- ``E_r``: energy received from the master side in packets over the channel this step;
- ``P_i = s_i F_i . v_mid`` for the active ports i = master (``b_v v*``), coupling (``F_c``),
  vision (``F_V``): a port that injects energy (``P_i > 0``) is paid from the tank; a port that
  takes energy out of the slave is not credited (that energy went to the vehicle or the master,
  crediting it would count it twice);
- above ``T_max`` the surplus is spilled (logged as ``spilled``).

Floor. Before the step, the supervisor checks the unscaled step (all ``s_i = 1``); if it would
leave ``T+ < epsilon`` it scales the injecting ports by a common factor ``lambda in [0, 1)``,
the largest for which ``T+ >= epsilon``. ``T+(lambda)`` is a concave quadratic (``v_mid`` is
affine in the forces), so ``lambda`` is its root, solved in closed form, then *verified* by the
same arithmetic the slave uses (a rounding shortfall backs ``lambda`` off; a port changing the
sign of its power falls back to scaling every port, for which ``lambda = 0`` is always feasible).
Hence, exactly as computed: ``T >= epsilon`` at every step, and::

    T(t) - T(0) = sum_steps h (D + D_c + E_r / h - sum_i max(P_i, 0) - spilled)

and, with ``KE = m_v |v_v|^2 / 2``, the virtual slave + tank is passive::

    KE(t) + T(t) <= KE(0) + T(0) + E_received(t) + integral D_c dt

because ``KE+ - KE = h (sum_i P_i - D)`` and the ports' negative powers only lower the sum.
With ``enabled = false`` the forces pass unscaled and the tank is a ledger only (it may go below
epsilon or negative).

``strategy: tdpa`` selects the time-domain passivity observer/controller of
:mod:`hapticnav.teleop.tdpa` instead, behind the same ports (its ``tdpa_*`` fields below).
"""

import math
from dataclasses import dataclass

import numpy as np

from hapticnav.common.errors import ConfigError, check_choice, check_nonnegative, check_positive
from hapticnav.teleop import dotted
from hapticnav.teleop.virtual_slave import VirtualSlaveDynamics

#: Strategies of the passivity supervisor: the energy tank, or the Hannaford-Ryu time-domain
#: passivity observer + controller (:mod:`hapticnav.teleop.tdpa`), behind the same ports.
STRATEGIES = ("tank", "tdpa")
_RESERVED = ()


@dataclass
class PassivityParams:
    """The energy-tank passivity supervisor (block ``passivity_supervisor``)."""

    # Update rate, Hz; must equal the virtual slave's (default 1 kHz), both update at the
    # same instants from the same values so that the accounting is exact.
    rate_hz: float = 1000.0
    # True: scale the injecting forces to keep T >= min_energy_J; false: forces pass unscaled,
    # the tank is only a ledger.
    enabled: bool = True
    # "tank" (the energy tank of this module) or "tdpa" (time-domain passivity: a windowed
    # Hannaford-Ryu passivity observer and controller, hapticnav/teleop/tdpa.py).
    strategy: str = "tank"
    # Initial tank energy T(0), J: the bounded initial budget (about what the slave needs to
    # accelerate to 1 m/s, 0.375 J, plus margin).
    initial_energy_J: float = 1.0
    # Floor epsilon > 0, J: below it the tank would be singular (x_t = 0).
    min_energy_J: float = 0.01
    # Cap T_max, J: energy above it is spilled (bounds what an active port can be given).
    max_energy_J: float = 2.0
    # Two-layer operation (Franken et al. 2011), on by default: the master is made passive by
    # its local controller (paper, Passivity) through a master-side tank (block
    # master_supervisor, hapticnav/teleop/master_tank.py) at the device's rate, which pays the
    # feedback force's positive work on the handle from the work the handle did against it
    # and forwards only its surplus to the slave side. Without it the master controller is
    # not passive (its feedback gives the handle energy from nowhere) and the slave-side
    # supervisor alone cannot stop a delay-induced oscillation created there
    # (docs/energy.md). false: the paper's slave-side supervisor only.
    master_side: bool = True
    # Master-side tank: initial energy, floor and the level above which its energy is sent to
    # the slave side as packets, J.
    master_initial_energy_J: float = 0.05
    master_min_energy_J: float = 0.001
    master_send_threshold_J: float = 0.1
    # tdpa only: length of the observer's sliding window, s (energy older than this is
    # forgotten; 0 = no window, the plain observer over the whole run). initial_energy_J is the
    # observer's initial credit (it leaves the window like any other entry).
    tdpa_window_s: float = 2.0
    # tdpa only: velocity floor, m/s: below it the passivity controller does not act (its
    # damper alpha = -E / (h |v|^2) would be unbounded); the debt stays in the observer.
    tdpa_velocity_floor_m_per_s: float = 0.005

    def validate(self, prefix: str = "passivity") -> None:
        """Raises ConfigError naming ``prefix.<field>`` for the first bad field."""
        check_positive(dotted(prefix, "rate_hz"), self.rate_hz)
        if not isinstance(self.enabled, bool):
            raise ConfigError(
                f"{dotted(prefix, 'enabled')}: got {self.enabled!r}; allowed: true or false"
            )
        if self.strategy in _RESERVED:
            raise ConfigError(
                f"{dotted(prefix, 'strategy')}: got {self.strategy!r}; allowed: one of "
                f"{list(STRATEGIES)} ({self.strategy!r} is not implemented yet)"
            )
        check_choice(dotted(prefix, "strategy"), self.strategy, STRATEGIES)
        check_positive(dotted(prefix, "min_energy_J"), self.min_energy_J)
        check_positive(dotted(prefix, "initial_energy_J"), self.initial_energy_J)
        check_positive(dotted(prefix, "max_energy_J"), self.max_energy_J)
        if not isinstance(self.master_side, bool):
            raise ConfigError(
                f"{dotted(prefix, 'master_side')}: got {self.master_side!r}; allowed: true or false"
            )
        check_positive(dotted(prefix, "master_min_energy_J"), self.master_min_energy_J)
        for name in ("master_initial_energy_J", "master_send_threshold_J"):
            value = getattr(self, name)
            check_positive(dotted(prefix, name), value)
            if value < self.master_min_energy_J:
                raise ConfigError(
                    f"{dotted(prefix, name)}: got {value!r}; allowed: >= master_min_energy_J = "
                    f"{self.master_min_energy_J!r}"
                )
        check_nonnegative(dotted(prefix, "tdpa_window_s"), self.tdpa_window_s)
        if self.tdpa_window_s * self.rate_hz > 1e5:
            raise ConfigError(
                f"{dotted(prefix, 'tdpa_window_s')}: got {self.tdpa_window_s!r}; allowed: at "
                "most 1e5 periods of the supervisor"
            )
        check_nonnegative(
            dotted(prefix, "tdpa_velocity_floor_m_per_s"), self.tdpa_velocity_floor_m_per_s
        )
        if not self.min_energy_J <= self.initial_energy_J <= self.max_energy_J:
            raise ConfigError(
                f"{dotted(prefix, 'initial_energy_J')}: got {self.initial_energy_J!r}; allowed: "
                f"min_energy_J = {self.min_energy_J!r} <= value <= max_energy_J = "
                f"{self.max_energy_J!r}"
            )


class EnergyTank:
    """The tank's decision and bookkeeping for one step of the virtual slave.

    Args:
        params: :class:`PassivityParams`.
        dynamics: the virtual slave's step (its own instance; same params as the slave's).
    """

    def __init__(self, params: PassivityParams, dynamics: VirtualSlaveDynamics):
        self.params = params
        self.dynamics = dynamics
        self.h = dynamics.h
        self.eps = float(params.min_energy_J)
        self.T_max = float(params.max_energy_J)
        self.enabled = params.enabled
        self._ones = np.ones(3)
        self._s = np.ones(3)
        self._work = np.zeros(3)
        self.scale_events = 0  # how many times decide() had to scale (diagnostics only)

    # -------------------------------------------------------------------------------------
    def evaluate(self, T, v, v_star, F_c, F_V, scaling, D_c, E_r):
        """The step's bookkeeping for a given ``scaling``.

        Returns ``(T_raw, D, injected)`` with ``T_raw = T + h (D + D_c) + E_r - h injected``
        (before the cap); the active powers are left in ``self.dynamics.power_values``.
        """
        dyn = self.dynamics
        dyn.midpoint_rows(v, dyn.scaled_rows(v_star, F_c, F_V, scaling))
        p0, p1, p2 = dyn.active_powers()
        D = dyn.dissipation()
        injected = max(p0, 0.0) + max(p1, 0.0) + max(p2, 0.0)
        T_raw = T + self.h * (D + D_c) + E_r - self.h * injected
        return T_raw, D, injected

    def decide(self, T, v, v_star, F_c, F_V, D_c=0.0, E_r=0.0) -> np.ndarray:
        """Scale factors (3: master, coupling, vision) for this step (a reused array)."""
        return self.plan(T, v, v_star, F_c, F_V, D_c, E_r)[0]

    def plan(self, T, v, v_star, F_c, F_V, D_c=0.0, E_r=0.0):
        """``(scaling, T_raw, D, injected)``: :meth:`decide`'s factors (a reused array) and
        :meth:`evaluate` at them (the active powers left in ``self.dynamics.powers``), the
        step evaluated once when nothing is scaled."""
        s = self._s
        s[:] = 1.0
        unscaled = self.evaluate(T, v, v_star, F_c, F_V, s, D_c, E_r)
        if not self.enabled or unscaled[0] >= self.eps:
            return (s, *unscaled)
        self._scale(T, v, v_star, F_c, F_V, D_c, E_r)
        return (s, *self.evaluate(T, v, v_star, F_c, F_V, s, D_c, E_r))

    def _scale(self, T, v, v_star, F_c, F_V, D_c, E_r) -> None:
        """Sets ``self._s`` to the largest feasible factors, the unscaled step being
        infeasible (its powers in ``self.dynamics.powers``)."""
        s = self._s
        self.scale_events += 1
        powers = self.dynamics.powers.copy()
        mask = powers > 0.0
        lam = self._solve(T, v, v_star, F_c, F_V, D_c, E_r, mask)
        if lam is None:
            mask = np.any(self.dynamics.scaled_forces(v_star, F_c, F_V, self._ones) != 0.0, axis=1)
            lam = self._solve(T, v, v_star, F_c, F_V, D_c, E_r, mask)
        s[:] = 1.0
        s[mask] = 0.0 if lam is None else lam

    def _slack(self, T, v, v_star, F_c, F_V, D_c, E_r, mask, lam) -> float:
        s = self._work
        s[:] = 1.0
        s[mask] = lam
        T_raw, _, _ = self.evaluate(T, v, v_star, F_c, F_V, s, D_c, E_r)
        return T_raw - self.eps

    def _solve(self, T, v, v_star, F_c, F_V, D_c, E_r, mask) -> float | None:
        """Largest verified ``lambda`` in [0, 1] scaling the ports in ``mask``; None if even
        ``lambda = 0`` is infeasible (a port outside ``mask`` changed sign)."""
        if self._slack(T, v, v_star, F_c, F_V, D_c, E_r, mask, 0.0) < 0.0:
            return None
        dyn, h, b = self.dynamics, self.h, self.dynamics.damping
        forces = dyn.scaled_forces(v_star, F_c, F_V, self._ones).copy()
        F_I = forces[mask].sum(axis=0)
        w0 = dyn.a_mid * np.asarray(v, float) + dyn.c * forces[~mask].sum(axis=0)
        w1 = dyn.c * F_I
        q0 = T - self.eps + h * D_c + E_r + h * b * float(w0 @ w0)
        q1 = h * (2.0 * b * float(w0 @ w1) - float(F_I @ w0))
        q2 = h * (b * float(w1 @ w1) - float(F_I @ w1))
        lam = 0.0
        if q2 < 0.0:
            disc = max(q1 * q1 - 4.0 * q2 * q0, 0.0)
            root = math.sqrt(disc)
            lam = (q1 + root) / (-2.0 * q2) if q1 >= 0.0 else 2.0 * q0 / (root - q1)
        elif q1 < 0.0:
            lam = q0 / -q1
        lam = min(max(lam, 0.0), 1.0)
        # Verify with the exact step; back off a rounding shortfall, else bisect.
        for _ in range(3):
            if self._slack(T, v, v_star, F_c, F_V, D_c, E_r, mask, lam) >= 0.0:
                return lam
            lam *= 1.0 - 1e-9
        lo, hi = 0.0, lam
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if self._slack(T, v, v_star, F_c, F_V, D_c, E_r, mask, mid) >= 0.0:
                lo = mid
            else:
                hi = mid
        return lo

    def account(self, T_raw: float) -> tuple[float, float]:
        """Applies the cap: returns ``(T+, spilled energy J)``."""
        if T_raw > self.T_max:
            return self.T_max, T_raw - self.T_max
        return T_raw, 0.0
