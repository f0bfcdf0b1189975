"""Map and target evaluation against the simulation's ground truth (no Drake import).

DESIGN.md section 5 and issue 4 define the metrics:

* ``map_precision``: fraction of the map's OBSTACLE cubes within one cube (27-neighbourhood)
  of a true obstacle-surface cube;
* ``map_recall``: fraction of the true obstacle-surface cubes *that the camera saw within
  5 m* that are OBSTACLE in the map;
* ``target_error_m``: distance from the target estimate to the true target centre.

True surface cubes (:func:`true_surface_keys`): the obstacles' surfaces (box faces; cylinder
side and caps) sampled every 2 cm (:mod:`hapticnav.perception.groundtruth`) and voxelised at
the map's cube size, ``key = floor(p / cube_size)``. For the precision's tolerance, a sample
exactly on a cube boundary (a face at x = -0.4 m with 10 cm cubes) belongs to the cubes on
both sides, so the tolerance reaches one cube beyond the surface on either side.

Seen cubes (:func:`seen_surface_keys`). A true surface cube counts as seen when, for at least
one logged camera pose ``X_WC``, its representative surface point ``p`` (the mean of its
surface samples) and outward normal ``n`` (the mean of their normals)

1. project into the image (pinhole :class:`~hapticnav.perception.CameraIntrinsics`, in front
   of the camera: ``z_C > 0``),
2. lie within ``max_range_m`` (5 m, the triangulation range) of the camera centre,
3. face the camera: ``n . (p_WC - p) > 0`` — for a convex obstacle (boxes and cylinders are)
   this is exactly "not hidden by the obstacle itself",
4. and are not hidden by *another* obstacle: the segment from the camera centre to ``p`` does
   not cross any other obstacle's box or cylinder (analytic slab / quadratic tests).

The room's walls and floor hide nothing (the obstacles are inside the room), so they are not
tested. The test is vectorised over cubes; the only loop is over the (thinned) camera poses.
"""

from __future__ import annotations

import math

import numpy as np

from hapticnav.perception.camera_model import CameraIntrinsics
from hapticnav.perception.groundtruth import (
    map_precision_recall,
    surface_points_box,
    surface_points_cylinder,
)
from hapticnav.perception.occupancy import CubeState, OccupancyMap, _decode, _encode

#: Spacing of the surface samples, m (<= a fifth of the default 10 cm cube).
SAMPLE_SPACING_M = 0.02
#: Camera poses closer than this (position, m) and this (rotation, deg) to the last pose kept
#: add nothing to the seen set and are skipped.
POSE_STEP_M = 0.02
POSE_STEP_DEG = 1.0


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
    surfaces of ``scenario`` (``hapticnav.scenario.Scenario`` or anything with ``obstacles``).

    ``both_sides``: a surface lying exactly on a cube boundary gives the cubes on both sides
    (the reference of the precision's one-cube tolerance); else one side, ``floor(p / c)``
    (one layer: the ground-truth map, the recall's reference)."""
    codes = _surface_cubes(scenario, cube_size, both_sides=both_sides)[0]
    return _decode(np.unique(codes))


def _surface_cubes(scenario, cube_size: float, *, both_sides: bool = False):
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


def _segment_hits_box(origin, points, X_WO, half) -> np.ndarray:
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


def _segment_hits_cylinder(origin, points, X_WO, radius, half_length) -> np.ndarray:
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


def _thin_poses(camera_poses) -> list[np.ndarray]:
    poses = np.asarray(camera_poses, dtype=float)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise ValueError(
            f"camera_poses must be an array of 4x4 poses X_WC, shape (N, 4, 4); got "
            f"shape {poses.shape}"
        )
    if not np.all(np.isfinite(poses)):
        raise ValueError("camera_poses must be finite")
    kept: list[np.ndarray] = []
    cos_step = math.cos(math.radians(POSE_STEP_DEG))
    for X in poses:
        if kept:
            last = kept[-1]
            moved = np.linalg.norm(X[:3, 3] - last[:3, 3])
            cos_angle = 0.5 * (np.trace(last[:3, :3].T @ X[:3, :3]) - 1.0)
            if moved < POSE_STEP_M and cos_angle > cos_step:
                continue
        kept.append(X)
    return kept


def seen_surface_keys(
    scenario,
    camera_poses,
    intrinsics: CameraIntrinsics,
    cube_size: float,
    *,
    max_range_m: float = 5.0,
    max_incidence_deg: float = 90.0,
) -> np.ndarray:
    """Keys (S, 3) of the true surface cubes the camera saw (see the module docstring).

    Args:
        scenario: has ``obstacles`` (shape, size_m / radius_m + length_m, position_m,
            rpy_deg).
        camera_poses: (N, 4, 4) logged camera poses ``X_WC`` (Drake camera convention).
        intrinsics: the camera's pinhole intrinsics.
        cube_size: cube edge, m (the map's).
        max_range_m: the range within which a cube counts as seen, m (paper: 5 m).
        max_incidence_deg: a cube counts only when the angle between its normal and the
            direction to the camera is below this, deg (90: any front-facing view; e.g. 75
            leaves out grazing views, on which LK and triangulation rarely succeed).
    """
    if not isinstance(intrinsics, CameraIntrinsics):
        raise ValueError(f"intrinsics must be CameraIntrinsics; got {type(intrinsics)}")
    if not (math.isfinite(max_range_m) and max_range_m > 0):
        raise ValueError(f"max_range_m must be a finite number > 0; got {max_range_m!r}")
    if not (0.0 < max_incidence_deg <= 90.0):
        raise ValueError(f"max_incidence_deg must be in (0, 90]; got {max_incidence_deg!r}")
    cos_incidence = math.cos(math.radians(max_incidence_deg))
    poses = _thin_poses(camera_poses)
    codes, points, normals, owner = _surface_cubes(scenario, cube_size)
    seen = np.zeros(len(points), bool)
    shapes = []
    for obstacle in scenario.obstacles:
        X_WO = obstacle_pose(obstacle)
        if obstacle.shape == "box":
            shapes.append(("box", X_WO, 0.5 * np.asarray(obstacle.size_m, dtype=float)))
        else:
            shapes.append(("cylinder", X_WO, (obstacle.radius_m, 0.5 * obstacle.length_m)))
    for X_WC in poses:
        origin = X_WC[:3, 3]
        candidate = ~seen
        if not candidate.any():
            break
        index = np.flatnonzero(candidate)
        p = points[index]
        to_camera = origin - p
        distance = np.linalg.norm(to_camera, axis=1)
        facing = np.einsum("ij,ij->i", normals[index], to_camera)
        ok = (facing > 0.0) & (facing >= cos_incidence * distance)
        ok &= distance <= max_range_m
        p_C = (p - origin) @ X_WC[:3, :3]
        ok &= p_C[:, 2] > 0.0
        uv = intrinsics.project(np.where(p_C[:, 2:3] > 0.0, p_C, 1.0))
        ok &= intrinsics.in_image(uv)
        for j, (kind, X_WO, size) in enumerate(shapes):
            others = ok & (owner[index] != j)
            if not others.any():
                continue
            sub = np.flatnonzero(others)
            if kind == "box":
                hit = _segment_hits_box(origin, p[sub], X_WO, size)
            else:
                hit = _segment_hits_cylinder(origin, p[sub], X_WO, size[0], size[1])
            ok[sub[hit]] = False
        seen[index[ok]] = True
    return _decode(np.unique(codes[seen]))


def evaluate_map(
    occupancy_map: OccupancyMap,
    scenario,
    camera_poses,
    intrinsics: CameraIntrinsics,
    *,
    max_range_m: float = 5.0,
    max_incidence_deg: float = 90.0,
) -> dict:
    """Precision / recall of ``occupancy_map`` against the scenario's obstacle surfaces.

    ``camera_poses`` (N, 4, 4) are the logged camera poses ``X_WC`` of the run; see
    :func:`seen_surface_keys` for ``max_range_m`` and ``max_incidence_deg``.

    Returns a dict: ``map_precision`` (NaN without OBSTACLE cubes), ``map_recall`` (over the
    seen surface cubes; NaN if none was seen), ``map_recall_all`` (over every true surface
    cube), ``n_obstacle_cubes``, ``n_true_positive_cubes`` (OBSTACLE cubes within one cube of
    the surface), ``n_true_surface_cubes``, ``n_seen_surface_cubes``,
    ``n_seen_surface_cubes_found`` and the map's other counts ``n_occupied_cubes``,
    ``n_ignored_cubes``, ``n_target_cubes``.
    """
    if not isinstance(occupancy_map, OccupancyMap):
        raise ValueError(f"occupancy_map must be an OccupancyMap; got {type(occupancy_map)}")
    cube = occupancy_map.cube_size
    true_keys = true_surface_keys(scenario, cube)
    seen = seen_surface_keys(
        scenario,
        camera_poses,
        intrinsics,
        cube,
        max_range_m=max_range_m,
        max_incidence_deg=max_incidence_deg,
    )
    precision, _ = map_precision_recall(
        occupancy_map, true_surface_keys(scenario, cube, both_sides=True)
    )
    _, recall = map_precision_recall(occupancy_map, true_keys, seen)
    _, recall_all = map_precision_recall(occupancy_map, true_keys)
    counts = occupancy_map.counts()
    n_obstacle = counts[CubeState.OBSTACLE]
    return {
        "map_precision": precision,
        "map_recall": recall,
        "map_recall_all": recall_all,
        "n_obstacle_cubes": n_obstacle,
        "n_true_positive_cubes": (0 if n_obstacle == 0 else round(precision * n_obstacle)),
        "n_true_surface_cubes": len(true_keys),
        "n_seen_surface_cubes": len(seen),
        "n_seen_surface_cubes_found": (0 if len(seen) == 0 else round(recall * len(seen))),
        "n_occupied_cubes": counts[CubeState.OCCUPIED],
        "n_ignored_cubes": counts[CubeState.IGNORED],
        "n_target_cubes": counts[CubeState.TARGET],
    }


def target_error_m(estimate, scenario) -> float:
    """Distance (m) from a target estimate to the scenario's target centre.

    Args:
        estimate: the ``perception`` block's ``target_estimate`` vector ``[x, y, z, valid,
            n_rays]`` (invalid when ``valid`` < 0.5), or a position (3,), or None.
        scenario: has ``target.enabled`` and ``target.position_m``.

    Returns:
        The Euclidean error, m; NaN when there is no valid estimate or the room has no
        target.
    """
    if estimate is None or not scenario.target.enabled:
        return math.nan
    value = np.asarray(estimate, dtype=float).reshape(-1)
    if value.size >= 4:
        if value[3] < 0.5:
            return math.nan
        value = value[:3]
    if value.size != 3:
        raise ValueError(
            f"estimate must be [x, y, z] or [x, y, z, valid, ...]; got {value.size} values"
        )
    if not np.all(np.isfinite(value)):
        return math.nan
    return float(np.linalg.norm(value - np.asarray(scenario.target.position_m, dtype=float)))
