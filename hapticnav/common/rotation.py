"""Quaternion and SO(3) helpers for the Drake-free packages (plain numpy).

Where Drake is imported anyway, use its ``RotationMatrix``, ``Quaternion`` and ``RollPitchYaw``.

Quaternions are ``[w, x, y, z]`` (Drake's and the plant state's order) and represent
``R_WB`` (body to world). Rotation vectors are axis * angle in rad. ``exp`` / ``log`` are the
SO(3) exponential and logarithm maps.
"""

from __future__ import annotations

import math

import numpy as np

#: Largest allowed deviation of a rotation input from SO(3) (|q| - 1, or |R^T R - I|).
ROTATION_TOLERANCE = 1e-3


def _floats(v):
    """A float64 array's elements as Python floats (the same IEEE arithmetic, to the bit,
    without numpy's cost per scalar operation: most of the time of these small helpers);
    anything else (a sequence, another dtype) as it is."""
    if type(v) is np.ndarray and v.dtype == np.float64:
        return v.tolist()
    return v


def skew(v) -> np.ndarray:
    """3x3 matrix ``[v]x`` with ``[v]x w = v x w``."""
    x, y, z = _floats(v)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def quat_multiply(a, b) -> np.ndarray:
    """Hamilton product ``a ⊗ b`` of two [w, x, y, z] quaternions."""
    aw, ax, ay, az = _floats(a)
    bw, bx, by, bz = _floats(b)
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def quat_from_rotvec(phi) -> np.ndarray:
    """Unit quaternion of the rotation vector ``phi`` (rad)."""
    phi = _floats(phi)
    angle = math.sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2])
    if angle < 1e-12:
        return np.array([1.0, 0.5 * phi[0], 0.5 * phi[1], 0.5 * phi[2]])
    s = math.sin(0.5 * angle) / angle
    return np.array([math.cos(0.5 * angle), s * phi[0], s * phi[1], s * phi[2]])


def quat_to_rotvec(q) -> np.ndarray:
    """Rotation vector (rad, angle in [0, pi]) of the unit quaternion ``q``."""
    w, x, y, z = np.asarray(q, dtype=float).reshape(4).tolist()
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(x * x + y * y + z * z)
    if n < 1e-12:
        return np.array((2.0 * x, 2.0 * y, 2.0 * z))
    k = 2.0 * math.atan2(n, w) / n
    return np.array((x * k, y * k, z * k))


def quat_to_rotation(q) -> np.ndarray:
    """R (3x3) of a quaternion [w, x, y, z] (normalised here; scalar maths, ~2 us a call)."""
    q = _floats(q)
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    w, x, y, z = q[0] / n, q[1] / n, q[2] / n, q[3] / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def quaternion_matrices(q) -> np.ndarray:
    """Rotation matrices (N, 3, 3) of quaternions (N, 4) [w, x, y, z] (normalised here)."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    )


def rotation_to_quat(R) -> np.ndarray:
    """Unit quaternion [w, x, y, z] (w >= 0) of a rotation matrix (Shepperd's method)."""
    R = np.asarray(R, dtype=float)
    trace = R[0, 0] + R[1, 1] + R[2, 2]
    if trace > 0.0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    q /= np.linalg.norm(q)
    return q if q[0] >= 0.0 else -q


def rotation_exp(phi) -> np.ndarray:
    """R = exp([phi]x) (Rodrigues)."""
    return quat_to_rotation(quat_from_rotvec(phi))


def rotation_log(R: np.ndarray) -> np.ndarray:
    """The rotation vector (axis times angle, rad) of a rotation matrix."""
    cos = float(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))
    angle = math.acos(cos)
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if angle < 1e-9:
        return 0.5 * v
    return angle / (2.0 * math.sin(angle)) * v


def is_unit_quaternion(q, tolerance: float = ROTATION_TOLERANCE) -> bool:
    """True if ``q`` is 4 finite numbers with | |q| - 1 | <= tolerance."""
    q = np.asarray(q, dtype=float)
    return (
        q.shape == (4,)
        and bool(np.all(np.isfinite(q)))
        and abs(np.linalg.norm(q) - 1.0) <= (tolerance)
    )


def rotation_angle_rad(R_a, R_b) -> float:
    """Angle (rad) of the rotation ``R_a^T R_b``."""
    c = 0.5 * (np.trace(np.asarray(R_a).T @ np.asarray(R_b)) - 1.0)
    return float(math.acos(min(1.0, max(-1.0, c))))
