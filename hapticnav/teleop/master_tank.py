"""The master-side energy tank of the two-layer approach (no Drake import).

Franken et al. (T-RO 2011) guard *both* ends of a delayed bilateral link with a tank. The
slave-side one is :mod:`hapticnav.teleop.tank`; this is the master side's (block
``master_supervisor``, scenario ``passivity.master_side: true``). It sits between the master
controller's feedback ``f_f`` and the haptic device:

- inflow: the energy the master side meters (``master_controller.energy_packet``, cumulative:
  the operator's work against the displayed feedback plus the optional budget); the increment
  since the last tick enters the tank instead of going straight to the channel;
- outflow: the displayed feedback's *positive* work on the handle, ``h max(s f_f . v_mid, 0)``,
  with ``v_mid`` the device's step midpoint (:mod:`hapticnav.teleop.haptic`: the same
  arithmetic, replicated here exactly, so the tank pays exactly what the device receives);
- floor ``epsilon_m``: the feedback is scaled by ``s in [0, 1]``, the largest value for which
  ``T_m+ >= epsilon_m``. With ``v_mid(s) = w0 + c s f_f`` the work ``h s f_f . v_mid(s)`` is a
  quadratic in s, solved in closed form (then verified);
- surplus: above ``send_threshold`` the energy leaves the tank as packets to the slave side
  (cumulative output ``energy_packet``, connected to the channel in place of the master's).

So the energy the master side gives the handle never exceeds what it absorbed (plus its
initial budget), and the slave side gets what the master side does not need::

    T_m(t) - T_m(0) = E_metered(t) - W_feedback+(t) - E_sent(t),   T_m >= epsilon_m

With ``enabled = false`` the feedback passes unscaled and every metered joule is sent on (the
tank is a ledger of the master side's net creation; it may go negative).
"""

import math

import numpy as np

from hapticnav.teleop.haptic import HapticDeviceParams
from hapticnav.teleop.tank import PassivityParams


class MasterTank:
    """One tick of the master-side tank at the haptic device's rate and instants.

    Args:
        params: scenario ``passivity`` (``master_*`` fields, ``enabled``).
        device: the haptic device's parameters (mass, damping, rate) for the exact midpoint.
    """

    def __init__(self, params: PassivityParams, device: HapticDeviceParams):
        params.validate("passivity")
        device.validate("haptic_device")
        self.enabled = params.enabled
        self.eps = float(params.master_min_energy_J)
        self.threshold = float(params.master_send_threshold_J)
        self.initial = float(params.master_initial_energy_J)
        m, b = device.handle_mass_kg, device.damping_N_s_per_m
        self.h = h = 1.0 / device.rate_hz
        a = (m - 0.5 * h * b) / (m + 0.5 * h * b)
        c2 = h / (m + 0.5 * h * b)
        self.a_mid = 0.5 * (1.0 + a)
        self.c = 0.5 * c2
        self.max_force = float(device.max_force_N)
        self._w0 = np.zeros(3)
        self._f = np.zeros(3)
        self.scale_events = 0

    def displayed(self, f_f, display: bool) -> np.ndarray:
        """The force the device would display unscaled: ``f_f`` saturated (zero if off)."""
        f = self._f
        if not display:
            f[:] = 0.0
            return f
        f[:] = f_f
        norm = math.sqrt(float(f @ f))
        if norm > self.max_force:
            f *= self.max_force / norm
        return f

    def work(self, s: float, f: np.ndarray, v_m, f_h) -> float:
        """The displayed feedback's work on the handle over the step, ``h s f . v_mid(s)``, J."""
        w0 = self._w0
        np.multiply(v_m, self.a_mid, out=w0)
        w0 += self.c * np.asarray(f_h, float)
        return self.h * s * (float(f @ w0) + self.c * s * float(f @ f))

    def decide(self, T: float, E_in: float, v_m, f_h, f_f, display: bool) -> float:
        """Scale factor of the feedback for the step starting now."""
        if not self.enabled:
            return 1.0
        f = self.displayed(f_f, display)
        budget = T + E_in - self.eps
        if self.work(1.0, f, v_m, f_h) <= max(budget, 0.0):
            return 1.0
        self.scale_events += 1
        if budget <= 0.0:
            return 0.0
        # h (q s^2 + p s) <= budget with q = c |f|^2 > 0, p = f . w0.
        q = self.c * float(f @ f)
        p = float(f @ self._w0)
        B = budget / self.h
        s = (-p + math.sqrt(p * p + 4.0 * q * B)) / (2.0 * q) if q > 0.0 else 1.0
        s = min(max(s, 0.0), 1.0)
        for _ in range(4):
            if self.work(s, f, v_m, f_h) <= budget:
                return s
            s *= 1.0 - 1e-9
        return 0.0

    def step(self, T: float, E_in: float, work: float) -> tuple[float, float, float]:
        """``(T+, paid J, sent J)`` for the step: inflow ``E_in``, the feedback's ``work``."""
        paid = max(work, 0.0)
        T_raw = T + E_in - paid
        if not self.enabled:
            return T - paid, paid, E_in
        sent = max(T_raw - self.threshold, 0.0)
        return T_raw - sent, paid, sent
