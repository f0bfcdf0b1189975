"""Odometry: the IMU + visual-pose EKF, the pose sources' maths and the monocular VO.

Plain numpy/OpenCV modules with no Drake import (the LeafSystems in ``hapticnav.systems``
wrap them): :mod:`~hapticnav.odometry.ekf` (error-state EKF with latency compensation),
:mod:`~hapticnav.common.rotation` (quaternions, SO(3)), :mod:`~hapticnav.odometry.vo`
(PTAM-like monocular visual odometry), :mod:`~hapticnav.odometry.trajectory_io` (TUM files,
ATE), :mod:`~hapticnav.odometry.params` (the scenario sections ``imu`` and ``odometry``).
"""
