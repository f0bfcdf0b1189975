"""Pure geometry of the scene's drawings (numpy only; no Drake import)."""

from __future__ import annotations

import math

import numpy as np


def frustum_segments_C(fov_x_deg: float, fov_y_deg: float, depth_m: float) -> np.ndarray:
    """Line segments (2, 3, 8) of a camera's field of view in its frame C, m.

    Drake's camera convention (x right, y down, z forward): four edges from the optical centre
    to the corners of the image rectangle at ``z = depth_m`` and the rectangle's four sides;
    ``[0]`` are the start points and ``[1]`` the end points (``Meshcat.SetLineSegments``'s
    layout, one column per segment).
    """
    for name, fov in (("fov_x_deg", fov_x_deg), ("fov_y_deg", fov_y_deg)):
        if not (math.isfinite(fov) and 0.0 < fov < 180.0):
            raise ValueError(f"{name} must lie in (0, 180) deg; got {fov!r}")
    if not (math.isfinite(depth_m) and depth_m > 0.0):
        raise ValueError(f"depth_m must be a number > 0; got {depth_m!r}")
    hx = depth_m * math.tan(math.radians(fov_x_deg) / 2.0)
    hy = depth_m * math.tan(math.radians(fov_y_deg) / 2.0)
    corners = np.array(
        [[hx, hy, depth_m], [-hx, hy, depth_m], [-hx, -hy, depth_m], [hx, -hy, depth_m]]
    )
    start = np.vstack([np.zeros((4, 3)), corners])
    end = np.vstack([corners, np.roll(corners, -1, axis=0)])
    return np.stack([start.T, end.T])


def rotation_z_to(direction) -> np.ndarray:
    """The rotation matrix (3, 3) taking +z to the unit vector along ``direction`` (any length
    > 0), the shortest rotation; ``-z`` maps by a half turn about x."""
    d = np.asarray(direction, dtype=float).reshape(3)
    n = float(np.linalg.norm(d))
    if not (math.isfinite(n) and n > 0.0):
        raise ValueError(f"direction must be a finite non-zero 3-vector; got {direction!r}")
    d = d / n
    z = np.array([0.0, 0.0, 1.0])
    c = float(z @ d)
    if c < -1.0 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])
    v = np.cross(z, d)
    vx = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)
