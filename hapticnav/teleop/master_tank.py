"""The master-side energy tank of the two-layer approach (no Drake import).

Franken et al. (T-RO 2011) guard *both* ends of a delayed bilateral link with a tank. The
slave-side one is :mod:`hapticnav.teleop.tank`; this is the master side's (sub-model
``master_supervisor`` of the block ``master``, scenario ``passivity.master_side``, on by
default): the local passivity
layer that makes the master controller passive at the device's own rate. It sits between the
master controller's feedback ``f_f`` and the haptic device, and it is the only path by which
the master side exchanges energy with the handle. Over one device step (period h)::

    W = h s f . v_mid(s)          the displayed feedback's work on the handle, J (either sign)

with ``f = sat(f_f)``, ``s in [0, 1]`` the scale of this step and ``v_mid`` the device's step
midpoint (:mod:`hapticnav.teleop.haptic`: the same arithmetic, replicated exactly, so ``W`` is
exactly what the device receives through its feedback port). Power convention: ``W > 0`` is
energy *out of* the master side into the handle, ``W < 0`` energy the operator pushes *into*
the master side against the feedback. The tank is that port's ledger::

    T_m+ = T_m - W + E_budget - sent,      T_m >= epsilon_m

- inflow: the work absorbed from the handle (``-W`` when ``W < 0``, with
  ``master.meter_operator_work``) and the optional power budget ``E_budget = h P_budget``
  while the clutch is engaged (a non-passive source by design; 0 by default);
- outflow: the feedback's positive work on the handle (``W > 0``);
- floor ``epsilon_m``: the feedback is scaled by the largest ``s`` for which
  ``T_m+ >= epsilon_m``. ``W(s)`` is a quadratic in ``s`` (``v_mid(s) = w0 + c s f``), solved
  in closed form, then verified;
- surplus: above ``send_threshold`` the energy leaves as packets to the slave side
  (cumulative output ``energy_packet``, connected to the channel in place of the master's).

So the master side (controller + tank) is passive, lossless with storage ``T_m``, exactly as
computed::

    T_m(t) - T_m(0) = -sum W + E_budget(t) - E_sent(t)

and the energy it gives the handle never exceeds what the handle gave it plus ``T_m(0) -
epsilon_m``. Without the tank (``passivity.master_side: false``) the feedback's positive work
on the handle comes from nowhere: ``hapticnav energy`` then reports ``master_controller`` as
not passive.

With ``enabled = false`` the feedback passes unscaled and every absorbed joule is sent on (the
tank is a ledger of the master side's net creation; it may go negative).
"""

import math

import numpy as np

from hapticnav.teleop import saturated, xyz
from hapticnav.teleop.haptic import HapticDeviceParams
from hapticnav.teleop.tank import PassivityParams


class MasterTank:
    """One tick of the master-side tank at the haptic device's rate and instants.

    Args:
        params: scenario ``passivity`` (``master_*`` fields, ``enabled``).
        device: the haptic device's parameters (mass, damping, rate) for the exact midpoint.
        meter_work: credit the work absorbed from the handle (scenario
            ``master.meter_operator_work``); false: only the budget fills the tank.
    """

    def __init__(self, params: PassivityParams, device: HapticDeviceParams, *, meter_work=True):
        self.enabled = params.enabled
        self.meter_work = bool(meter_work)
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
        self._f = np.zeros(3)
        self.scale_events = 0

    def displayed(self, f_f, display: bool) -> np.ndarray:
        """The force the device would display unscaled: ``f_f`` saturated (zero if off)."""
        self._f[:] = self.displayed_xyz(f_f, display)
        return self._f

    def displayed_xyz(self, f_f, display: bool) -> tuple[float, float, float]:
        """:meth:`displayed` as three floats."""
        if not display:
            return 0.0, 0.0, 0.0
        return saturated(*xyz(f_f), self.max_force)

    def work(self, s: float, f, v_m, f_h) -> float:
        """The displayed feedback's work on the handle over the step, ``h s f . v_mid(s)``, J."""
        fx, fy, fz = xyz(f)
        vx, vy, vz = xyz(v_m)
        hx, hy, hz = xyz(f_h)
        return self._work(s, fx, fy, fz, vx, vy, vz, hx, hy, hz)[0]

    def _work(self, s, fx, fy, fz, vx, vy, vz, hx, hy, hz) -> tuple[float, float, float]:
        """``(W(s), f . w0, |f|^2)`` with ``w0 = a_mid v_m + c f_h`` (scalar maths)."""
        a, c = self.a_mid, self.c
        fw0 = fx * (a * vx + c * hx) + fy * (a * vy + c * hy) + fz * (a * vz + c * hz)
        ff = fx * fx + fy * fy + fz * fz
        return self.h * s * (fw0 + c * s * ff), fw0, ff

    def decide(self, T: float, E_in: float, v_m, f_h, f_f, display: bool) -> float:
        """Scale factor of the feedback for the step starting now (``E_in``: the budget
        energy of this step, J): the largest ``s`` in [0, 1] with ``T - W(s) + E_in >=
        epsilon_m`` (absorbing feedback, ``W <= 0``, is never scaled)."""
        if not self.enabled:
            return 1.0
        f = self.displayed_xyz(f_f, display)
        args = (*f, *xyz(v_m), *xyz(f_h))
        budget = T + E_in - self.eps
        W, p, ff = self._work(1.0, *args)
        if W <= max(budget, 0.0):
            return 1.0
        self.scale_events += 1
        if budget <= 0.0:
            return 0.0
        # h (q s^2 + p s) <= budget with q = c |f|^2 > 0, p = f . w0.
        q = self.c * ff
        B = budget / self.h
        s = (-p + math.sqrt(p * p + 4.0 * q * B)) / (2.0 * q) if q > 0.0 else 1.0
        s = min(max(s, 0.0), 1.0)
        for _ in range(4):
            if self._work(s, *args)[0] <= budget:
                return s
            s *= 1.0 - 1e-9
        return 0.0

    def absorbed(self, work: float) -> float:
        """The work absorbed from the handle that the step credits, J (``-W`` when ``W < 0``
        and ``meter_work``; else 0)."""
        return max(-work, 0.0) if self.meter_work else 0.0

    def step(self, T: float, E_in: float, work: float) -> tuple[float, float, float]:
        """``(T+, paid J, sent J)`` for the step: the budget energy ``E_in`` and the displayed
        feedback's work ``work`` on the handle (``W``; negative: absorbed, credited when
        ``meter_work``)."""
        paid = max(work, 0.0)
        absorbed = self.absorbed(work)
        if not self.enabled:
            return T - paid, paid, E_in + absorbed
        T_raw = T + E_in + absorbed - paid
        sent = max(T_raw - self.threshold, 0.0)
        return T_raw - sent, paid, sent
