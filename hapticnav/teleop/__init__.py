"""The teleoperation maths of the paper's Fig. 9, as plain numpy with no Drake import.

One module per block of ``DESIGN.md`` section 1; the LeafSystems in ``hapticnav.systems`` are
thin wrappers over them:

- :mod:`~hapticnav.teleop.operator_model`: the scripted passive human impedance (``operator``).
- :mod:`~hapticnav.teleop.haptic`: the Omega.6-like device (``haptic_device``) and the master
  law ``v* = alpha p_m``, ``f_f = k_f (v_v / alpha - p_m)`` (``master_controller``).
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


def dotted(prefix: str, name: str) -> str:
    """``prefix.name`` (or ``name`` when ``prefix`` is empty): the field path in errors."""
    return f"{prefix}.{name}" if prefix else name
