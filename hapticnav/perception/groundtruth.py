"""Ground truth for evaluation: surface samples of box and cylinder obstacles, map metrics.

The sampled surfaces voxelised at the map's cube size give the "true surface cubes"; the
ground-truth map source of the simulation also sets them OBSTACLE directly with
:meth:`OccupancyMap.set_state`.

Metric definitions (``docs/design.md`` section 6):

* precision: fraction of the map's OBSTACLE cubes within one cube (Chebyshev distance <= 1 in
  key space, i.e. one of the 27 cubes around) of a true surface cube;
* recall: fraction of the true surface cubes (restricted to ``seen_keys`` if given, e.g. the
  cubes the camera saw within 5 m) that are OBSTACLE in the map.
"""

from __future__ import annotations

import math

import numpy as np

from hapticnav.common.arrays import as_points, as_pose
from hapticnav.common.errors import check_positive
from hapticnav.perception.occupancy import CubeState, OccupancyMap, _decode, _encode


def _grid(length_m: float, spacing_m: float) -> np.ndarray:
    """Samples from -length/2 to +length/2 inclusive with at most ``spacing_m`` between them."""
    n = max(2, math.ceil(length_m / spacing_m) + 1)
    return np.linspace(-0.5 * length_m, 0.5 * length_m, n)


def _transform(points_O: np.ndarray, X_WO) -> np.ndarray:
    X = as_pose(X_WO, "X_WO")
    return points_O @ X[:3, :3].T + X[:3, 3]


def surface_points_box(size_xyz, X_WO, spacing_m: float = 0.02) -> np.ndarray:
    """Points (N, 3) m on the six faces of a box, at most ``spacing_m`` apart.

    Args:
        size_xyz: (3,) full box edge lengths along its local x, y, z, m (like Drake's Box).
        X_WO: 4x4 pose of the box frame O (at the box centre) in W.
        spacing_m: sample spacing on each face, m (use <= half the cube size).
    """
    size = np.asarray(size_xyz, dtype=np.float64).reshape(-1)
    if size.shape != (3,) or not np.all(np.isfinite(size)) or np.any(size <= 0):
        raise ValueError(f"size_xyz must be three positive lengths in m; got {size_xyz!r}")
    check_positive("spacing_m", spacing_m)
    spacing_m = float(spacing_m)
    faces = []
    for axis in range(3):
        others = [a for a in range(3) if a != axis]
        u = _grid(size[others[0]], spacing_m)
        v = _grid(size[others[1]], spacing_m)
        uu, vv = np.meshgrid(u, v, indexing="ij")
        for sign in (-1.0, 1.0):
            face = np.empty((uu.size, 3))
            face[:, axis] = sign * 0.5 * size[axis]
            face[:, others[0]] = uu.ravel()
            face[:, others[1]] = vv.ravel()
            faces.append(face)
    return _transform(np.concatenate(faces), X_WO)


def surface_points_cylinder(
    radius_m: float, length_m: float, X_WO, spacing_m: float = 0.02, caps: bool = True
) -> np.ndarray:
    """Points (N, 3) m on a cylinder's side (and caps), at most ~``spacing_m`` apart.

    Args:
        radius_m: radius, m.
        length_m: length along the local z axis (Drake's Cylinder convention), m.
        X_WO: 4x4 pose of the cylinder frame O (at its centre, z = axis) in W.
        spacing_m: sample spacing, m.
        caps: also sample the two flat end discs.
    """
    check_positive("radius_m", radius_m)
    radius_m = float(radius_m)
    check_positive("length_m", length_m)
    length_m = float(length_m)
    check_positive("spacing_m", spacing_m)
    spacing_m = float(spacing_m)
    n_angle = max(8, math.ceil(2.0 * math.pi * radius_m / spacing_m))
    angles = np.linspace(0.0, 2.0 * math.pi, n_angle, endpoint=False)
    z = _grid(length_m, spacing_m)
    aa, zz = np.meshgrid(angles, z, indexing="ij")
    side = np.column_stack(
        (radius_m * np.cos(aa.ravel()), radius_m * np.sin(aa.ravel()), zz.ravel())
    )
    parts = [side]
    if caps:
        radii = np.linspace(0.0, radius_m, max(2, math.ceil(radius_m / spacing_m) + 1))
        ring_counts = np.maximum(1, np.ceil(2.0 * math.pi * radii / spacing_m)).astype(int)
        ring_index = np.repeat(np.arange(len(radii)), ring_counts)
        start = np.cumsum(ring_counts) - ring_counts
        local = np.arange(ring_counts.sum()) - np.repeat(start, ring_counts)
        theta = 2.0 * math.pi * local / np.repeat(ring_counts, ring_counts)
        r = radii[ring_index]
        disc = np.column_stack((r * np.cos(theta), r * np.sin(theta)))
        for sign in (-1.0, 1.0):
            parts.append(np.column_stack((disc, np.full(len(disc), sign * 0.5 * length_m))))
    return _transform(np.concatenate(parts), X_WO)


def surface_cubes(points_W, cube_size: float) -> np.ndarray:
    """Unique integer cube keys (K, 3) int64 ``floor(p / cube_size)`` of points (N, 3) m."""
    points = as_points(points_W, "points_W")
    check_positive("cube_size", cube_size)
    cube_size = float(cube_size)
    keys = np.floor(points / cube_size).astype(np.int64)
    return _decode(np.unique(_encode(keys)))


def _neighbourhood_codes(keys: np.ndarray) -> np.ndarray:
    """Unique codes of all keys within Chebyshev distance 1 of ``keys`` (27-neighbourhood)."""
    offsets = np.stack(
        np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1], indexing="ij"), axis=-1
    ).reshape(-1, 3)
    dilated = (keys[:, None, :] + offsets[None]).reshape(-1, 3)
    return np.unique(_encode(dilated))


def near_surface(keys, true_surface_keys) -> np.ndarray:
    """Boolean mask (N,) of the cube keys (N, 3) within Chebyshev distance 1 of a true surface
    cube (what :func:`map_precision_recall` counts as precise)."""
    keys = np.asarray(keys).reshape(-1, 3).astype(np.int64)
    true_keys = np.asarray(true_surface_keys).reshape(-1, 3).astype(np.int64)
    return np.isin(_encode(keys), _neighbourhood_codes(true_keys))


def map_precision_recall(
    occupancy_map: OccupancyMap, true_surface_keys, seen_keys=None
) -> tuple[float, float]:
    """(precision, recall) of a map's OBSTACLE cubes against the true surface cubes.

    Args:
        occupancy_map: the map to evaluate.
        true_surface_keys: (K, 3) int keys of the true obstacle-surface cubes (same cube
            size as the map, e.g. from :func:`surface_cubes`).
        seen_keys: optional (S, 3) int keys; recall then counts only true surface cubes among
            them (e.g. the cubes the camera saw within 5 m).

    Returns:
        precision = (OBSTACLE cubes within Chebyshev distance 1 of a true surface cube) /
        (OBSTACLE cubes), NaN if there is none; recall = (true surface cubes [in seen_keys]
        that are OBSTACLE) / (true surface cubes [in seen_keys]), NaN if there is none.
    """
    if not isinstance(occupancy_map, OccupancyMap):
        raise ValueError(f"occupancy_map must be an OccupancyMap; got {type(occupancy_map)}")
    true_keys = np.asarray(true_surface_keys).reshape(-1, 3).astype(np.int64)
    keys, states = occupancy_map.keys_and_states()
    obstacle_codes = _encode(keys[states == CubeState.OBSTACLE])
    true_codes = np.unique(_encode(true_keys))
    if len(obstacle_codes):
        near = np.isin(obstacle_codes, _neighbourhood_codes(true_keys))
        precision = float(np.count_nonzero(near)) / len(obstacle_codes)
    else:
        precision = math.nan
    if seen_keys is not None:
        seen_codes = _encode(np.asarray(seen_keys).reshape(-1, 3).astype(np.int64))
        true_codes = true_codes[np.isin(true_codes, seen_codes)]
    if len(true_codes):
        recall = float(np.count_nonzero(np.isin(true_codes, obstacle_codes))) / len(true_codes)
    else:
        recall = math.nan
    return precision, recall
