"""Map and target evaluation against the simulation's ground truth (no Drake import).

The metrics (defined in ``docs/design.md``, "Metrics"):

* ``map_precision``: fraction of the map's OBSTACLE cubes within one cube (27-neighbourhood)
  of a true obstacle-surface cube;
* ``map_recall``: fraction of the true obstacle-surface cubes *that the camera saw within
  5 m* that are OBSTACLE in the map;
* ``target_error_m``: distance from the target estimate to the true target centre.

True surface cubes: :func:`hapticnav.world.geometry.true_surface_keys`.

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
from hapticnav.perception.groundtruth import map_precision_recall
from hapticnav.perception.occupancy import CubeState, OccupancyMap, _decode
from hapticnav.world.geometry import (
    obstacle_pose,
    segment_hits_box,
    segment_hits_cylinder,
    surface_cubes,
    true_surface_keys,
)

#: Camera poses closer than this (position, m) and this (rotation, deg) to the last pose kept
#: add nothing to the seen set and are skipped.
POSE_STEP_M = 0.02
POSE_STEP_DEG = 1.0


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
    codes, points, normals, owner = surface_cubes(scenario, cube_size)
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
                hit = segment_hits_box(origin, p[sub], X_WO, size)
            else:
                hit = segment_hits_cylinder(origin, p[sub], X_WO, size[0], size[1])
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
