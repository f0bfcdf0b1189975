"""Surfaces between the triangulated points of one view: a Delaunay mesh in the image.

A sparse map holds a cube only where a corner was triangulated, and on a weakly textured
surface (a photograph's sky, fur or micrograph) the corners are tens of pixels apart, more
than a 10 cm cube at 2-5 m. Mesh-based reconstruction for aerial vehicles (Teixeira and
Chli, "Real-time mesh-based scene estimation for aerial inspection", IROS 2016; Greene and
Roy, "FLaME", ICCV 2017) closes those gaps: the points of a view are triangulated in the
image (2-D Delaunay), and each image triangle whose three 3-D edges are short spans a piece of
surface. A triangle over a depth discontinuity (a point on a near obstacle, one on a far one)
has a long edge and is left out, so the mesh fills surfaces, not the space between them.

:func:`surface_samples` returns points on the kept triangles, no farther apart than a given
spacing; :meth:`~hapticnav.perception.occupancy.OccupancyMap.insert_points` counts them as
hits (``fill_W``) but casts no free-space ray to them.
"""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np

from hapticnav.common.arrays import as_points, as_pose
from hapticnav.common.errors import check_positive
from hapticnav.perception.camera_model import CameraIntrinsics


@functools.lru_cache(maxsize=64)
def _barycentric_grid(n: int) -> np.ndarray:
    """Weights (S, 3) of the points ``(i, j, n - i - j) / n`` of a triangle, ``i + j <= n``."""
    i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
    inside = (i + j) <= n
    i, j = i[inside], j[inside]
    weights = np.column_stack((i, j, n - i - j)).astype(np.float64) / n
    weights.flags.writeable = False  # cached: shared by every call
    return weights


def image_triangles(pixels) -> np.ndarray:
    """Vertex indices (T, 3) of the Delaunay triangles of image points ``pixels`` (N, 2) px.

    Points at the same pixel (to float32) are one vertex, the first of them; fewer than three
    distinct points give no triangle.
    """
    uv = as_points(pixels, "pixels", dim=2).astype(np.float32)
    if len(uv) < 3:
        return np.zeros((0, 3), np.int64)
    codes = np.ascontiguousarray(uv).view(np.int64).ravel()
    unique_codes, first = np.unique(codes, return_index=True)
    if len(unique_codes) < 3:
        return np.zeros((0, 3), np.int64)
    points = uv[first]
    low = np.floor(points.min(axis=0)) - 1.0
    size = np.ceil(points.max(axis=0) - low) + 2.0
    subdiv = cv2.Subdiv2D((int(low[0]), int(low[1]), int(size[0]), int(size[1])))
    subdiv.insert(points)
    corners = np.asarray(subdiv.getTriangleList(), np.float32).reshape(-1, 2)
    if len(corners) == 0:
        return np.zeros((0, 3), np.int64)
    corner_codes = np.ascontiguousarray(corners).view(np.int64).ravel()
    slot = np.minimum(np.searchsorted(unique_codes, corner_codes), len(unique_codes) - 1)
    found = (unique_codes[slot] == corner_codes).reshape(-1, 3)
    # Triangles with a vertex of Subdiv2D's enclosing outer triangle are not the points'.
    triangles = first[slot].reshape(-1, 3)[found.all(axis=1)]
    return triangles.astype(np.int64)


def surface_triangles(
    points_W,
    X_WC,
    intrinsics: CameraIntrinsics,
    max_edge_m: float,
    max_incidence_deg: float = 90.0,
) -> np.ndarray:
    """Corners (T, 3, 3) m of the surface triangles of ``points_W`` (N, 3) seen from ``X_WC``.

    The points in front of the camera are triangulated in its image (:func:`image_triangles`);
    a triangle is kept when its three edges in space are at most ``max_edge_m`` long and it is
    seen within ``max_incidence_deg`` of square-on (its normal against the ray from the camera
    to its centroid; 90 keeps every angle). ``max_edge_m`` 0 keeps none.
    """
    points = as_points(points_W, "points_W")
    X = as_pose(X_WC, "X_WC")
    if not (math.isfinite(max_edge_m) and max_edge_m >= 0.0):
        raise ValueError(f"max_edge_m must be a finite length >= 0 m; got {max_edge_m!r}")
    if not (0.0 < max_incidence_deg <= 90.0):
        raise ValueError(f"max_incidence_deg must be in (0, 90] deg; got {max_incidence_deg!r}")
    none = np.zeros((0, 3, 3))
    if max_edge_m == 0.0 or len(points) < 3:
        return none
    p_C = (points - X[:3, 3]) @ X[:3, :3]
    front = p_C[:, 2] > 0.0
    points, p_C = points[front], p_C[front]
    triangles = image_triangles(intrinsics.project(p_C))
    if len(triangles) == 0:
        return none
    corners = points[triangles]
    edges = corners - np.roll(corners, 1, axis=1)
    longest = np.sqrt(np.einsum("tkd,tkd->tk", edges, edges)).max(axis=1)
    keep = longest <= max_edge_m
    if max_incidence_deg < 90.0:
        normal = np.cross(edges[:, 1], edges[:, 2])
        ray = corners.mean(axis=1) - X[:3, 3]
        cosine = np.abs(np.einsum("td,td->t", normal, ray))
        cosine /= np.linalg.norm(normal, axis=1) * np.linalg.norm(ray, axis=1) + 1e-300
        keep &= cosine >= math.cos(math.radians(max_incidence_deg))
    return corners[keep]


def sample_triangles(corners, spacing_m: float) -> np.ndarray:
    """Points (M, 3) m on triangles ``corners`` (T, 3, 3) m, at most ``spacing_m`` apart.

    Each triangle is sampled on a barycentric grid of ``n`` steps along each edge, its corners
    included, with ``n = ceil(longest edge / spacing_m)``: a small triangle takes few samples
    (one ``einsum`` per distinct ``n``, no loop over triangles).
    """
    corners = np.asarray(corners, dtype=np.float64).reshape(-1, 3, 3)
    check_positive("spacing_m", spacing_m)
    if len(corners) == 0:
        return np.zeros((0, 3))
    edges = corners - np.roll(corners, 1, axis=1)
    longest = np.sqrt(np.einsum("tkd,tkd->tk", edges, edges)).max(axis=1)
    steps = np.maximum(1, np.ceil(longest / spacing_m - 1e-9)).astype(np.int64)
    parts = []
    for n in np.unique(steps):
        parts.append(
            np.einsum("sk,tkd->tsd", _barycentric_grid(int(n)), corners[steps == n]).reshape(-1, 3)
        )
    return np.concatenate(parts)


def surface_samples(
    points_W,
    X_WC,
    intrinsics: CameraIntrinsics,
    max_edge_m: float,
    spacing_m: float,
    max_incidence_deg: float = 90.0,
) -> np.ndarray:
    """Points (M, 3) m on the surface triangles of ``points_W`` (N, 3) seen from ``X_WC``
    (:func:`surface_triangles`), at most ``spacing_m`` apart (:func:`sample_triangles`)."""
    corners = surface_triangles(points_W, X_WC, intrinsics, max_edge_m, max_incidence_deg)
    return sample_triangles(corners, spacing_m)
