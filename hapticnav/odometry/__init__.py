"""Odometry: the IMU + visual-pose EKF, the pose sources' maths and the monocular VO.

Plain numpy/OpenCV modules with no Drake import (the LeafSystems in ``hapticnav.systems``
wrap them): :mod:`~hapticnav.odometry.ekf` (error-state EKF with latency compensation),
:mod:`~hapticnav.odometry.vo` (PTAM-like monocular visual odometry),
:mod:`~hapticnav.odometry.scale_drift` (a pose source's scale against the IMU's) and
:mod:`~hapticnav.odometry.params` (the scenario sections ``imu`` and ``odometry``). Quaternions
and SO(3) are :mod:`hapticnav.common.rotation`; TUM files and ATE are
:mod:`hapticnav.analysis.odometry`.
"""
