"""The mesh between a view's points: triangles on surfaces, none across depth steps."""

import math

import cv2
import numpy as np
import pytest

from hapticnav.perception.camera_model import CameraIntrinsics, look_at
from hapticnav.perception.groundtruth import surface_cubes
from hapticnav.perception.occupancy import CubeState, OccupancyMap
from hapticnav.perception.surface_fill import image_triangles, sample_triangles, surface_samples

INTRINSICS = CameraIntrinsics.from_fov()
CAMERA = look_at([0.0, 0.0, 1.2], [3.0, 0.0, 1.2])


def _wall_points(x_m, y_range, z_range, n, seed):
    rng = np.random.default_rng(seed)
    return np.column_stack((np.full(n, x_m), rng.uniform(*y_range, n), rng.uniform(*z_range, n)))


def test_the_triangles_are_delaunay_and_cover_the_hull_once():
    rng = np.random.default_rng(0)
    pixels = rng.uniform(10, 300, (200, 2))
    triangles = image_triangles(pixels)
    corners = pixels[triangles]
    edge1, edge2 = corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]
    area = 0.5 * np.abs(edge1[:, 0] * edge2[:, 1] - edge1[:, 1] * edge2[:, 0])
    # Euler: a triangulation of n points with h on the hull has 2n - 2 - h triangles, which
    # tile the convex hull. OpenCV's subdivision encloses the points in a finite triangle, so
    # a few slivers along the hull may join its vertices instead (and are left out).
    hull = cv2.convexHull(pixels.astype(np.float32))
    full = 2 * len(pixels) - 2 - len(hull)
    assert full - 5 <= len(triangles) <= full
    assert area.sum() == pytest.approx(cv2.contourArea(hull), rel=0.01)
    assert len({tuple(sorted(t)) for t in triangles}) == len(triangles)
    # Empty circumcircles (Delaunay): no point strictly inside any triangle's circumcircle.
    a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
    d = 2 * (
        a[:, 0] * (b[:, 1] - c[:, 1])
        + b[:, 0] * (c[:, 1] - a[:, 1])
        + c[:, 0] * (a[:, 1] - b[:, 1])
    )
    sq = (corners**2).sum(-1)
    ux = (
        sq[:, 0] * (b[:, 1] - c[:, 1])
        + sq[:, 1] * (c[:, 1] - a[:, 1])
        + sq[:, 2] * (a[:, 1] - b[:, 1])
    ) / d
    uy = (
        sq[:, 0] * (c[:, 0] - b[:, 0])
        + sq[:, 1] * (a[:, 0] - c[:, 0])
        + sq[:, 2] * (b[:, 0] - a[:, 0])
    ) / d
    radius = np.hypot(a[:, 0] - ux, a[:, 1] - uy)
    distance = np.hypot(pixels[None, :, 0] - ux[:, None], pixels[None, :, 1] - uy[:, None])
    assert np.all(distance >= radius[:, None] * (1 - 1e-6))


def test_degenerate_inputs_give_no_triangle():
    assert image_triangles(np.zeros((0, 2))).shape == (0, 3)
    assert len(image_triangles([[1.0, 1.0], [2.0, 2.0]])) == 0
    assert len(image_triangles([[1.0, 1.0], [1.0, 1.0], [1.0, 1.0], [2.0, 5.0]])) == 0
    assert len(image_triangles([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0], [4.0, 4.0]])) == 0
    # Duplicates are one vertex: four distinct corners of a square give two triangles.
    square = [[0, 0], [10, 0], [10, 10], [0, 10], [10, 10]]
    assert len(image_triangles(np.asarray(square, float) + 5)) == 2


def test_samples_lie_on_the_surface_and_fill_every_cube_between_its_points():
    # 60 points on a wall 3 m away, about 25 cm apart: most wall cubes hold no point.
    points = _wall_points(3.0, (-1.0, 1.0), (0.5, 1.9), 60, seed=1)
    samples = surface_samples(points, CAMERA, INTRINSICS, max_edge_m=0.6, spacing_m=0.04)
    assert np.max(np.abs(samples[:, 0] - 3.0)) < 1e-9
    point_cubes = surface_cubes(points, 0.1)
    sample_cubes = surface_cubes(samples, 0.1)
    # The wall cubes well inside the points' hull, all of which the mesh crosses.
    y, z = np.meshgrid(np.arange(-0.6, 0.6, 0.1) + 0.05, np.arange(0.9, 1.5, 0.1) + 0.05)
    inner = surface_cubes(np.column_stack((np.full(y.size, 3.05), y.ravel(), z.ravel())), 0.1)
    covered = {tuple(k) for k in sample_cubes}
    assert all(tuple(k) in covered for k in inner)
    assert len(point_cubes) < 0.5 * len(inner) + 60 and len(sample_cubes) > 3 * len(point_cubes)


def test_no_sample_between_a_near_and_a_far_surface():
    near = _wall_points(2.0, (0.0, 1.0), (0.6, 1.8), 80, seed=2)
    far = _wall_points(3.5, (-2.0, 0.5), (0.2, 2.2), 120, seed=3)
    samples = surface_samples(np.vstack((near, far)), CAMERA, INTRINSICS, 0.4, 0.04)
    on_near = np.abs(samples[:, 0] - 2.0) < 1e-9
    on_far = np.abs(samples[:, 0] - 3.5) < 1e-9
    assert np.count_nonzero(on_near) > 1000 and np.count_nonzero(on_far) > 1000
    assert np.all(on_near | on_far)


def test_triangles_seen_edge_on_are_left_out_above_the_incidence_limit():
    # A floor-like plane seen at a grazing angle: its triangles are about 80 deg from square-on.
    rng = np.random.default_rng(4)
    points = np.column_stack(
        (rng.uniform(2.0, 3.0, 50), rng.uniform(-0.5, 0.5, 50), np.full(50, 1.0))
    )
    camera = look_at([0.0, 0.0, 1.2], [3.0, 0.0, 1.2])
    every = surface_samples(points, camera, INTRINSICS, 0.6, 0.04)
    assert len(every) > 0
    assert len(surface_samples(points, camera, INTRINSICS, 0.6, 0.04, max_incidence_deg=60)) == 0


def test_points_behind_the_camera_and_a_zero_edge_give_nothing():
    points = _wall_points(-3.0, (-1.0, 1.0), (0.5, 1.9), 30, seed=5)
    assert len(surface_samples(points, CAMERA, INTRINSICS, 0.6, 0.04)) == 0
    points = _wall_points(3.0, (-1.0, 1.0), (0.5, 1.9), 30, seed=5)
    assert len(surface_samples(points, CAMERA, INTRINSICS, 0.0, 0.04)) == 0
    with pytest.raises(ValueError, match="max_edge_m"):
        surface_samples(points, CAMERA, INTRINSICS, math.nan, 0.04)
    with pytest.raises(ValueError, match="spacing_m"):
        surface_samples(points, CAMERA, INTRINSICS, 0.3, 0.0)
    with pytest.raises(ValueError, match="max_incidence_deg"):
        surface_samples(points, CAMERA, INTRINSICS, 0.3, 0.04, max_incidence_deg=120.0)


def _obstacle_and_fill_behind_it(fill_rays: bool):
    occupancy = OccupancyMap()
    obstacle = [[1.05, 0.05, 1.05]]
    # An obstacle cube 1 m ahead, raised by three viewpoints.
    for k in range(3):
        occupancy.insert_points(obstacle, [0.0, 0.1 * k, 1.05], 0.0)
    assert occupancy.states_at(obstacle)[0] == CubeState.OBSTACLE
    # Fill straight behind it, seen from six viewpoints on the line through both, with a point
    # far off to the side: the rays to the fill would cross the obstacle six times.
    fill = [[3.05, 0.05, 1.05]]
    for k in range(6):
        viewpoint = [-0.1 * k, 0.05, 1.05]
        if fill_rays:
            occupancy.insert_points(np.vstack(([[3.05, 2.05, 1.05]], fill)), viewpoint, 1.0 + k)
        else:
            occupancy.insert_points([[3.05, 2.05, 1.05]], viewpoint, 1.0 + k, fill_W=fill)
    return occupancy.states_at(obstacle)[0], occupancy.states_at(fill)[0]


def test_filled_cubes_are_counted_but_cast_no_free_space_ray():
    obstacle, filled = _obstacle_and_fill_behind_it(fill_rays=False)
    assert obstacle == CubeState.OBSTACLE and filled == CubeState.OBSTACLE
    # The same cubes as points carve the obstacle in front (what the fill must not do).
    obstacle, filled = _obstacle_and_fill_behind_it(fill_rays=True)
    assert obstacle == CubeState.FREE and filled == CubeState.OBSTACLE


def test_each_triangle_is_sampled_no_coarser_than_the_spacing_and_small_ones_sparsely():
    big = np.array([[[3.0, 0.0, 1.0], [3.0, 0.4, 1.0], [3.0, 0.0, 1.4]]])
    small = np.array([[[3.0, 1.0, 1.0], [3.0, 1.02, 1.0], [3.0, 1.0, 1.02]]])
    samples = sample_triangles(np.concatenate((big, small)), 0.04)
    on_small = samples[:, 1] >= 1.0 - 1e-12
    # The small triangle (edges under the spacing) is its three corners; the big one a grid
    # of 15 steps along its longest edge (0.57 m / 0.04 -> 15), every point of it within a
    # spacing of a sample.
    assert np.count_nonzero(on_small) == 3
    grid = samples[~on_small]
    assert len(grid) == (15 + 1) * (15 + 2) // 2
    rng = np.random.default_rng(6)
    a, b = rng.uniform(0, 1, (2, 500))
    flip = a + b > 1
    a[flip], b[flip] = 1 - a[flip], 1 - b[flip]
    inside = big[0, 0] + a[:, None] * (big[0, 1] - big[0, 0]) + b[:, None] * (big[0, 2] - big[0, 0])
    nearest = np.linalg.norm(inside[:, None] - grid[None], axis=2).min(axis=1)
    assert nearest.max() <= 0.04
    assert len(sample_triangles(np.zeros((0, 3, 3)), 0.04)) == 0
