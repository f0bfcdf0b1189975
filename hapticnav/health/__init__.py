"""Run health and fault injection, as plain numpy with no Drake import.

- :mod:`~hapticnav.health.params`: the scenario's ``health:`` section (the monitors'
  thresholds) and its ``faults:`` list.
- :mod:`~hapticnav.health.checks`: the monitors' logic (camera, visual odometry, EKF,
  divergence): each takes what its block reads at a modest rate and returns the cause of a
  failure in one line, or None.
- :mod:`~hapticnav.health.faults`: the faults' effects on a signal (image, pose, IMU, hand
  force) and on the channel's packets, as functions of time.

The LeafSystems that wrap them are :mod:`hapticnav.systems.health_monitor` and
:mod:`hapticnav.systems.fault`; the wiring is :mod:`hapticnav.diagram.health`.
"""
