"""The teleoperation maths of the paper's Fig. 9, as plain numpy with no Drake import.

One module per block of the block table (``docs/design.md`` section 1); the LeafSystems in
``hapticnav.systems`` are
thin wrappers over them:

- :mod:`~hapticnav.teleop.operator_model`: the scripted human's schedule (the ``operator``
  block) and the passive hand impedance (a sub-model of the ``master`` block).
- :mod:`~hapticnav.teleop.haptic`: the Omega.6-like device (``haptic_device``) and the master
  law ``v* = alpha p_m``, ``f_f = k_f (v_v / alpha - p_m)`` (``master_controller``), sub-models
  of the ``master`` block.
- :mod:`~hapticnav.teleop.master_tank`: the master-side tank (``master_supervisor``, a
  sub-model of the ``master`` block).
- :mod:`~hapticnav.teleop.channel`: the delayed, lossy master-slave link (``channel``).
- :mod:`~hapticnav.teleop.virtual_slave`: the point-mass virtual slave, eq. (2)
  (``virtual_slave``).
- :mod:`~hapticnav.teleop.tank`: the energy-tank passivity supervisor
  (``passivity_supervisor``).
- :mod:`~hapticnav.teleop.forcefield`: the virtual force field, eq. (1) (``vision_force``).

Units are SI; forces and velocities are in the world frame W (z up); every power is
``force . velocity``, positive when energy flows *into* the virtual slave (or into the device,
for the device's own ports).
"""

import math

import numpy as np


def dotted(prefix: str, name: str) -> str:
    """``prefix.name`` (or ``name`` when ``prefix`` is empty): the field path in errors."""
    return f"{prefix}.{name}" if prefix else name


class DampedMassStep:
    """The constants of one step of ``m dv/dt = F - b v`` with the damper at the step midpoint.

    ``v+ = a v + c2 F`` with ``a = (m - h b/2) / (m + h b/2)`` and ``c2 = h / (m + h b/2)``
    (trapezoidal in the damper: A-stable for any ``h b / m``, and the damper's dissipation is
    exactly ``b |v_mid|^2`` with ``v_mid = (v + v+) / 2``). Shared by the haptic device's handle
    and the virtual slave.

    Args:
        mass: m, kg. damping: b, N s/m. period_s: h, s.
    """

    def __init__(self, mass: float, damping: float, period_s: float):
        m, b, h = float(mass), float(damping), float(period_s)
        self.mass, self.damping, self.h = m, b, h
        self.a = (m - 0.5 * h * b) / (m + 0.5 * h * b)
        self.c2 = h / (m + 0.5 * h * b)


def xyz(vector) -> list[float] | tuple[float, float, float]:
    """The three components of a 3-vector (numpy array or sequence) as Python floats, to
    unpack (a tuple is taken to hold floats already and returned as it is).

    The blocks at 1-2.5 kHz do their 3-vector maths on floats: for three elements numpy's
    per-call cost is several times the arithmetic (``benchmarks/bench_closed_loop.py``).
    """
    if type(vector) is tuple:
        return vector
    if type(vector) is np.ndarray:
        return vector.tolist()
    x, y, z = vector
    return [float(x), float(y), float(z)]


def saturated(x: float, y: float, z: float, limit: float) -> tuple[float, float, float]:
    """``(x, y, z)`` scaled to a norm of at most ``limit`` (direction kept)."""
    norm = math.sqrt(x * x + y * y + z * z)
    if norm > limit:
        k = limit / norm
        return x * k, y * k, z * k
    return x, y, z
