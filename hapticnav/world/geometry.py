"""The room's obstacles as geometry (no Drake import): poses, surface samples, true surface
cubes and analytic segment tests against boxes and cylinders.

True surface cubes (:func:`true_surface_keys`): the obstacles' surfaces (box faces; cylinder
side and caps) sampled every 2 cm (:mod:`hapticnav.perception.groundtruth`) and voxelised at
the map's cube size, ``key = floor(p / cube_size)``. For a map-precision tolerance, a sample
exactly on a cube boundary (a face at x = -0.4 m with 10 cm cubes) belongs to the cubes on
both sides, so the tolerance reaches one cube beyond the surface on either side.

The oracle map (:func:`hapticnav.systems.map_source.ground_truth_map`) and the map metrics
(:mod:`hapticnav.analysis.map`) are built on these.
"""

from __future__ import annotations

import math

import numpy as np

from hapticnav.perception.groundtruth import (
    surface_points_box,
    surface_points_cylinder,
)
from hapticnav.perception.occupancy import _decode, _encode

#: Spacing of the surface samples, m (<= a fifth of the default 10 cm cube).
SAMPLE_SPACING_M = 0.02


def rotation_rpy_deg(rpy_deg) -> np.ndarray:
    """Rotation matrix of roll, pitch, yaw in degrees, as Drake's ``RollPitchYaw``:
    ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""
    r, p, y = np.radians(np.asarray(rpy_deg, dtype=float).reshape(3))
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    Ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    Rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    return Rz @ Ry @ Rx


def obstacle_pose(obstacle) -> np.ndarray:
    """4x4 pose ``X_WO`` of a scenario obstacle (``position_m``, ``rpy_deg``)."""
    X = np.eye(4)
    X[:3, :3] = rotation_rpy_deg(obstacle.rpy_deg)
    X[:3, 3] = np.asarray(obstacle.position_m, dtype=float)
    return X


def _check_shape(obstacle, where: str) -> None:
    if obstacle.shape not in ("box", "cylinder"):
        raise ValueError(f"{where}.shape must be 'box' or 'cylinder'; got {obstacle.shape!r}")


def _surface_samples(obstacle, spacing_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Surface points (N, 3) m and outward unit normals (N, 3) in W of one obstacle."""
    X_WO = obstacle_pose(obstacle)
    R, p = X_WO[:3, :3], X_WO[:3, 3]
    if obstacle.shape == "box":
        half = 0.5 * np.asarray(obstacle.size_m, dtype=float)
        points = surface_points_box(obstacle.size_m, X_WO, spacing_m)
        p_O = (points - p) @ R
        ratio = np.abs(p_O) / half
        axis = np.argmax(ratio, axis=1)
        n_O = np.zeros_like(p_O)
        n_O[np.arange(len(p_O)), axis] = np.sign(p_O[np.arange(len(p_O)), axis])
    else:
        radius, half_length = float(obstacle.radius_m), 0.5 * float(obstacle.length_m)
        points = surface_points_cylinder(radius, obstacle.length_m, X_WO, spacing_m, caps=True)
        p_O = (points - p) @ R
        radial = np.linalg.norm(p_O[:, :2], axis=1)
        on_cap = np.abs(np.abs(p_O[:, 2]) - half_length) < 1e-9
        n_O = np.zeros_like(p_O)
        side = ~on_cap
        n_O[side, :2] = p_O[side, :2] / np.maximum(radial[side, None], 1e-12)
        n_O[on_cap, 2] = np.sign(p_O[on_cap, 2])
    return points, n_O @ R.T


#: A surface sample closer than this to a cube boundary (in cube edges) lies on it.
BOUNDARY_TOLERANCE = 1e-6


def _keys_on_both_sides(samples, normals, cube_size):
    """Cube keys of surface samples; a sample on a cube boundary belongs to both cubes.

    A face that lies exactly on a boundary (the default box's faces at x = -0.4 m, y = -1.1 m,
    ...) touches the cubes on both of its sides; ``floor`` alone would give it to one side,
    chosen by rounding, and the Chebyshev-1 tolerance of the precision would then reach two
    cubes out on one side and one on the other. Returns keys (M, 3) with the samples and
    normals repeated for the extra keys.
    """
    scaled = samples / cube_size
    keys = np.floor(scaled).astype(np.int64)
    fraction = scaled - keys
    all_keys, all_samples, all_normals = [keys], [samples], [normals]
    for axis in range(3):
        low = fraction[:, axis] < BOUNDARY_TOLERANCE
        high = fraction[:, axis] > 1.0 - BOUNDARY_TOLERANCE
        for on, step in ((low, -1), (high, 1)):
            if np.any(on):
                other = keys[on].copy()
                other[:, axis] += step
                all_keys.append(other)
                all_samples.append(samples[on])
                all_normals.append(normals[on])
    return np.concatenate(all_keys), np.concatenate(all_samples), np.concatenate(all_normals)


def true_surface_keys(scenario, cube_size: float, *, both_sides: bool = False) -> np.ndarray:
    """Unique integer keys (K, 3) of the cubes (edge ``cube_size`` m) on the obstacles'
    surfaces of ``scenario`` (``hapticnav.config.scenario.Scenario`` or anything with
    ``obstacles``).

    ``both_sides``: a surface lying exactly on a cube boundary gives the cubes on both sides
    (the reference of the precision's one-cube tolerance); else one side, ``floor(p / c)``
    (one layer: the ground-truth map, the recall's reference)."""
    codes = surface_cubes(scenario, cube_size, both_sides=both_sides)[0]
    return _decode(np.unique(codes))


def surface_cubes(scenario, cube_size: float, *, both_sides: bool = False):
    """Per (obstacle, surface cube): code (K,), representative point (K, 3) m, mean outward
    unit normal (K, 3) and obstacle index (K,). A cube on two obstacles appears twice."""
    if isinstance(cube_size, bool) or not (
        isinstance(cube_size, int | float) and math.isfinite(cube_size) and cube_size > 0
    ):
        raise ValueError(f"cube_size must be a finite number > 0 (m); got {cube_size!r}")
    codes, points, normals, owner = [np.zeros(0, np.int64)], [np.zeros((0, 3))], [], []
    normals.append(np.zeros((0, 3)))
    owner.append(np.zeros(0, np.int64))
    for i, obstacle in enumerate(scenario.obstacles):
        _check_shape(obstacle, f"scenario.obstacles[{i}]")
        samples, sample_normals = _surface_samples(obstacle, min(SAMPLE_SPACING_M, 0.2 * cube_size))
        if both_sides:
            sample_keys, samples, sample_normals = _keys_on_both_sides(
                samples, sample_normals, cube_size
            )
        else:
            sample_keys = np.floor(samples / cube_size).astype(np.int64)
        sample_codes = _encode(sample_keys)
        unique, inverse = np.unique(sample_codes, return_inverse=True)
        counts = np.bincount(inverse).astype(float)[:, None]
        mean_point = np.zeros((len(unique), 3))
        mean_normal = np.zeros((len(unique), 3))
        np.add.at(mean_point, inverse, samples)
        np.add.at(mean_normal, inverse, sample_normals)
        mean_point /= counts
        mean_normal /= np.maximum(np.linalg.norm(mean_normal, axis=1, keepdims=True), 1e-12)
        codes.append(unique)
        points.append(mean_point)
        normals.append(mean_normal)
        owner.append(np.full(len(unique), i, np.int64))
    return (
        np.concatenate(codes),
        np.concatenate(points),
        np.concatenate(normals),
        np.concatenate(owner),
    )


def segment_hits_box(origin, points, X_WO, half) -> np.ndarray:
    """Mask (N,): the segments ``origin -> points[i]`` (excluding the end) cross the box."""
    R, p = X_WO[:3, :3], X_WO[:3, 3]
    o = (origin - p) @ R
    d = (points - p) @ R - o
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-half - o) / d
        t2 = (half - o) / d
    t_lo = np.where(np.isnan(t1), -np.inf, np.minimum(t1, t2))
    t_hi = np.where(np.isnan(t2), np.inf, np.maximum(t1, t2))
    # Axes with d = 0: inside the slab for all t, or never.
    parallel = d == 0.0
    outside = parallel & (np.abs(o) > half)
    t_lo = np.where(parallel, -np.inf, t_lo)
    t_hi = np.where(parallel, np.inf, t_hi)
    t_near = t_lo.max(axis=1)
    t_far = t_hi.min(axis=1)
    return (t_near <= t_far) & (t_far > 0.0) & (t_near < 1.0 - 1e-9) & ~outside.any(axis=1)


def segment_hits_cylinder(origin, points, X_WO, radius, half_length) -> np.ndarray:
    """Mask (N,): the segments ``origin -> points[i]`` (excluding the end) cross the cylinder."""
    R, p = X_WO[:3, :3], X_WO[:3, 3]
    o = (origin - p) @ R
    d = (points - p) @ R - o
    # Radial: |o_xy + t d_xy|^2 <= r^2.
    a = d[:, 0] ** 2 + d[:, 1] ** 2
    b = 2.0 * (o[0] * d[:, 0] + o[1] * d[:, 1])
    c = o[0] ** 2 + o[1] ** 2 - radius**2
    disc = b * b - 4.0 * a * c
    with np.errstate(divide="ignore", invalid="ignore"):
        sq = np.sqrt(np.maximum(disc, 0.0))
        r_lo = np.where(a > 0, (-b - sq) / (2 * a), -np.inf)
        r_hi = np.where(a > 0, (-b + sq) / (2 * a), np.inf)
        z1 = (-half_length - o[2]) / d[:, 2]
        z2 = (half_length - o[2]) / d[:, 2]
    radial_ok = np.where(a > 0, disc >= 0, c <= 0)
    z_parallel = d[:, 2] == 0.0
    z_lo = np.where(z_parallel, -np.inf, np.minimum(z1, z2))
    z_hi = np.where(z_parallel, np.inf, np.maximum(z1, z2))
    z_ok = ~(z_parallel & (abs(o[2]) > half_length))
    t_near = np.maximum(r_lo, z_lo)
    t_far = np.minimum(r_hi, z_hi)
    return radial_ok & z_ok & (t_near <= t_far) & (t_far > 0.0) & (t_near < 1.0 - 1e-9)
