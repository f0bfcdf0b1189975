"""Time-domain passivity of the virtual slave: a windowed passivity observer and controller.

The second strategy of the ``passivity_supervisor`` (scenario ``passivity.strategy: tdpa``),
after Hannaford & Ryu, "Time-domain passivity control of haptic interfaces" (IEEE T-RA 2002)
and Ryu, Kwon & Hannaford (IEEE T-RA 2004, the windowed observer). No Drake import.

Passivity observer (PO). Per step k of the virtual slave (period h, the same ``v_mid`` and
powers as :mod:`hapticnav.teleop.tank`), the energy the slave side may still give out::

    e_k = h (D + D_c) + E_r - h sum_i max(P_i, 0)          (this step's net flow, J)
    E_obs(k+1) = sum of e_j over the last W steps            (W = round(window_s / h))

i.e. what the slave dissipated and received from the master side minus what its active ports
injected, over a sliding window: old surplus is forgotten, so it cannot license a burst of
active behaviour later (the classic PO is ``window_s = 0``: the sum over the whole run). The
initial credit ``initial_energy_J`` enters as the oldest entry of the first window.

Passivity controller (PC). If the step, unmodified, would leave ``E_obs < 0``, the PC removes
the excess energy the Hannaford-Ryu way — dissipating exactly ``-E_obs`` in this step — but
through the supervisor's ports: instead of an added damper ``alpha = -E_obs / (h |v_mid|^2)``
on the slave it scales the injecting ports by the common factor that makes ``E_obs+ = 0`` (the
same closed-form, verified solve as the tank with a floor of 0). Velocity floor: when
``|v_mid| < velocity_floor`` the PC does not act (the equivalent damper would be unbounded, the
case the H-R papers switch off); the debt stays in the observer and is paid as soon as the
slave moves, or leaves the window.

Step bookkeeping (the LeafSystem): with ``x`` the entry leaving the window (0 without one),
``E+ = E_raw(E - x)`` (the step of :meth:`TimeDomainPassivity.evaluate` from ``E - x``), the
new entry ``e_k = E+ - (E - x)`` takes the freed slot.

Windowing has two sides: forgotten surplus cannot be spent, but when a credit leaves the
window the debits it paid for may still be inside, so ``E_obs`` can be negative for up to one
window (at most the forgotten credit); the PC then holds the injecting ports at zero.

Ledger (the supervisor's output ports, identical to the tank's): ``tank_energy`` = ``E_obs``,
``spilled_power`` = the energy leaving the window this step over h (negative when a forgotten
entry was a debt), so ``E_obs+ - E_obs = h (dissipated + received - injected - spilled)``
exactly, as for the tank. Unlike the tank the windowed observer is not strictly passive over
the whole run (forgotten debt is forgiven, and the velocity floor lets small violations pass);
the energy report measures by how much.
"""

import dataclasses
import math

import numpy as np

from hapticnav.teleop.tank import EnergyTank, PassivityParams
from hapticnav.teleop.virtual_slave import VirtualSlaveDynamics


class TimeDomainPassivity:
    """The PO/PC decision and bookkeeping for one step of the virtual slave.

    The window's entries live in a caller-held ring buffer (the LeafSystem's discrete state):
    ``ring`` has :attr:`window` entries, ``index`` points at the oldest.

    Args:
        params: :class:`~hapticnav.teleop.tank.PassivityParams` (``strategy: tdpa``).
        dynamics: the virtual slave's step (its own instance; same params as the slave's).
    """

    def __init__(self, params: PassivityParams, dynamics: VirtualSlaveDynamics):
        self.params = params
        self.enabled = params.enabled
        self.h = dynamics.h
        self.dynamics = dynamics
        # The tank's exact step and lambda solver, with a floor of 0 and no cap.
        solver_params = dataclasses.replace(params, strategy="tank", enabled=True)
        self._solver = EnergyTank(solver_params, dynamics)
        self._solver.eps = 0.0
        self._solver.T_max = math.inf
        w = params.tdpa_window_s
        #: Window length in steps (0: no window).
        self.window = int(round(w / self.h)) if w > 0 else 0
        self.velocity_floor = float(params.tdpa_velocity_floor_m_per_s)
        self._ones = np.ones(3)
        self.floor_skips = 0  # steps where the PC would act but |v_mid| < floor (diagnostics)

    def initial_ring(self) -> np.ndarray:
        """The ring at step 0 (the entry at ``index = k mod W`` leaves the window at step k):
        the initial credit sits in the last slot, so it leaves after one full window."""
        ring = np.zeros(max(self.window, 1))
        if self.window:
            ring[-1] = float(self.params.initial_energy_J)
        return ring

    def evaluate(self, E, v, v_star, F_c, F_V, scaling, D_c, E_r):
        """``(E_raw, D, injected)``: ``E_raw = E + h (D + D_c) + E_r - h injected``."""
        return self._solver.evaluate(E, v, v_star, F_c, F_V, scaling, D_c, E_r)

    def decide(self, E, expiring, v, v_star, F_c, F_V, D_c=0.0, E_r=0.0) -> np.ndarray:
        """Scale factors (3) for this step; ``expiring`` is the entry leaving the window."""
        if not self.enabled:
            s = self._solver._s
            s[:] = 1.0
            return s
        base = E - expiring
        E_raw, _, _ = self.evaluate(base, v, v_star, F_c, F_V, self._ones, D_c, E_r)
        if E_raw >= 0.0:
            s = self._solver._s
            s[:] = 1.0
            return s
        v_mid = self.dynamics.v_mid
        if float(v_mid @ v_mid) < self.velocity_floor**2:
            self.floor_skips += 1
            s = self._solver._s
            s[:] = 1.0
            return s
        return self._solver.decide(base, v, v_star, F_c, F_V, D_c, E_r)
