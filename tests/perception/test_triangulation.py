"""Triangulation: exact on noise-free data, smooth degradation with pixel noise, filters."""

import numpy as np
import pytest

from hapticnav.perception.camera_model import CameraIntrinsics, look_at
from hapticnav.perception.triangulation import (
    Triangulation,
    TriangulationFilter,
    expected_error_m,
    filter_points,
    reprojection_error_px,
    triangulate_rays,
)

K = CameraIntrinsics.from_fov()


def _scene(n=400, seed=0):
    rng = np.random.default_rng(seed)
    X1 = look_at([0.0, 0.0, 1.2], [3.0, 0.1, 1.0])
    X2 = look_at([0.05, 0.18, 1.25], [3.0, 0.3, 1.1])
    points = np.column_stack(
        (rng.uniform(1.0, 4.5, n), rng.uniform(-1.0, 1.0, n), rng.uniform(0.3, 2.0, n))
    )
    return X1, X2, points


def _project(X_WC, points):
    p_C = (points - X_WC[:3, 3]) @ X_WC[:3, :3]
    return p_C[:, :2] / p_C[:, 2:], p_C[:, 2]


def test_noise_free_is_exact():
    X1, X2, points = _scene()
    xn1, z1 = _project(X1, points)
    xn2, z2 = _project(X2, points)
    tri = triangulate_rays(X1, X2, xn1, xn2)
    assert isinstance(tri, Triangulation) and len(tri) == len(points)
    assert np.max(np.linalg.norm(tri.points_W - points, axis=1)) < 1e-9
    np.testing.assert_allclose(tri.depth_1_m, z1, atol=1e-9)
    np.testing.assert_allclose(tri.depth_2_m, z2, atol=1e-9)
    assert np.max(tri.ray_gap_m) < 1e-9
    # Parallax = angle subtended by the baseline at the point.
    v1 = X1[:3, 3] - points
    v2 = X2[:3, 3] - points
    cos = np.einsum("ij,ij->i", v1, v2) / np.linalg.norm(v1, axis=1) / np.linalg.norm(v2, axis=1)
    np.testing.assert_allclose(tri.parallax_rad, np.arccos(cos), atol=1e-9)


def test_error_grows_smoothly_with_pixel_noise():
    X1, X2, points = _scene(n=2000, seed=1)
    xn1, _ = _project(X1, points)
    xn2, _ = _project(X2, points)
    rng = np.random.default_rng(2)
    noise_1 = rng.normal(size=xn1.shape)
    noise_2 = rng.normal(size=xn2.shape)
    medians = []
    for sigma_px in (0.0, 0.1, 0.3, 1.0, 3.0):
        tri = triangulate_rays(
            X1, X2, xn1 + sigma_px * noise_1 / K.fx, xn2 + sigma_px * noise_2 / K.fx
        )
        error = np.linalg.norm(tri.points_W - points, axis=1)
        medians.append(np.median(error))
    medians = np.array(medians)
    assert medians[0] < 1e-9
    assert np.all(np.diff(medians) > 0)  # monotone
    # Linear in the noise (first order): error / sigma nearly constant for small sigma.
    ratios = medians[1:] / np.array([0.1, 0.3, 1.0, 3.0])
    assert ratios.max() / ratios.min() < 1.3
    # Bounded: 1 px noise at 1-4.5 m with an ~18 cm baseline -> a few cm median.
    assert medians[3] < 0.08


def test_parallel_rays_are_nan_and_filtered():
    X1 = look_at([0.0, 0.0, 1.0], [3.0, 0.0, 1.0])
    X2 = X1.copy()
    X2[:3, 3] += [0.0, 0.2, 0.0]
    tri = triangulate_rays(X1, X2, [[0.0, 0.0]], [[0.0, 0.0]])
    assert np.all(np.isnan(tri.points_W))
    assert not filter_points(tri)[0]


def test_filters_reject_each_case():
    X1 = look_at([0.0, 0.0, 1.0], [3.0, 0.0, 1.0])
    X2 = look_at([0.0, 0.3, 1.0], [3.0, 0.3, 1.0])
    points = np.array(
        [
            [2.0, 0.1, 1.0],  # good
            [-2.0, 0.1, 1.0],  # behind both cameras
            [6.0, 0.1, 1.0],  # farther than 5 m
            [2.0, 0.1, 0.02],  # near the floor
            [4.9, 0.1, 1.0],  # parallax 3.5 deg: kept by default, rejected at 5 deg
        ]
    )
    xn1 = np.column_stack(
        ((points - X1[:3, 3]) @ X1[:3, :3])[:, :2].T / ((points - X1[:3, 3]) @ X1[:3, :3])[:, 2]
    )
    xn2 = np.column_stack(
        ((points - X2[:3, 3]) @ X2[:3, :3])[:, :2].T / ((points - X2[:3, 3]) @ X2[:3, :3])[:, 2]
    )
    tri = triangulate_rays(X1, X2, xn1, xn2)
    np.testing.assert_allclose(tri.points_W, points, atol=1e-9)
    np.testing.assert_array_equal(filter_points(tri), [True, False, False, False, True])
    strict = TriangulationFilter(min_parallax_deg=5.0)
    np.testing.assert_array_equal(filter_points(tri, strict), [True, False, False, False, False])
    assert reprojection_error_px(points[:1], X1, K, K.denormalize(xn1[:1]))[0] < 1e-6


def test_range_error_filter_keeps_the_points_it_predicts_accurate():
    """The predicted range error ``r sigma / sin(parallax)`` is a one-sigma figure of the
    actual error: with 0.5 px noise on both rays, two thirds of the kept points are within
    the threshold; the rejected ones are the far, low-parallax points with larger errors."""
    X1, X2, points = _scene(n=3000, seed=3)
    xn1, _ = _project(X1, points)
    xn2, _ = _project(X2, points)
    rng = np.random.default_rng(4)
    sigma_px = 0.5
    tri = triangulate_rays(
        X1,
        X2,
        xn1 + sigma_px * rng.normal(size=xn1.shape) / K.fx,
        xn2 + sigma_px * rng.normal(size=xn2.shape) / K.fx,
    )
    error = np.linalg.norm(tri.points_W - points, axis=1)
    base = TriangulationFilter(
        min_parallax_deg=0.0, z_floor_min_m=-np.inf, max_range_error_m=np.inf
    )
    loose = filter_points(tri, base, focal_px=K.fx)
    strict = filter_points(
        tri,
        TriangulationFilter(
            min_parallax_deg=0.0,
            z_floor_min_m=-np.inf,
            max_range_error_m=0.1,
            angular_noise_px=sigma_px,
        ),
        focal_px=K.fx,
    )
    rejected = loose & ~strict
    assert np.count_nonzero(strict) > 0.3 * len(points) and np.count_nonzero(rejected) > 50
    assert np.percentile(error[strict], 68) < 0.1
    assert np.median(error[rejected]) > np.median(error[strict])
    range_1 = np.linalg.norm(points - X1[:3, 3], axis=1)
    assert np.median(range_1[rejected]) > np.median(range_1[strict])
    # inf: off.
    off = TriangulationFilter(min_parallax_deg=0.0, z_floor_min_m=-np.inf, max_range_error_m=np.inf)
    assert np.all(filter_points(tri, off)[np.all(np.isfinite(tri.points_W), axis=1)])
    with pytest.raises(ValueError, match="max_range_error_m"):
        TriangulationFilter(max_range_error_m=-1.0).validate()


def test_bad_inputs():
    X1 = np.eye(4)
    with pytest.raises(ValueError, match="xn1"):
        triangulate_rays(X1, X1, np.zeros((3, 3)), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="same length"):
        triangulate_rays(X1, X1, np.zeros((3, 2)), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="X_WC2"):
        triangulate_rays(X1, np.zeros((4, 4)), np.zeros((1, 2)), np.zeros((1, 2)))
    with pytest.raises(ValueError, match="max_range_m"):
        TriangulationFilter(max_range_m=0.0).validate()


def _rotated(X, rotvec):
    from hapticnav.common.rotation import quat_from_rotvec, quat_to_rotation

    out = X.copy()
    out[:3, :3] = quat_to_rotation(quat_from_rotvec(rotvec)) @ X[:3, :3]
    return out


@pytest.mark.parametrize("camera", [1, 2])
def test_expected_error_predicts_the_error_of_an_uncertain_pose(camera):
    """Exact matches triangulated with one camera's attitude off by a random rotation of
    ``sigma`` per axis and its position by ``sigma_p``: the error predicted for that pose
    standard deviation (:func:`expected_error_m`) is a one-sigma figure of the actual error
    (its 68th percentile over many draws, within a factor of 2 point by point), and the
    filter with ``pose_uncertainty`` keeps the points it predicts within a cube."""
    X1, X2, points = _scene(n=300, seed=5)
    xn1, _ = _project(X1, points)
    xn2, _ = _project(X2, points)
    rng = np.random.default_rng(6)
    sigma_th, sigma_p = np.radians(0.1), 0.002
    pose = (sigma_p, sigma_th)
    exact = (0.0, 0.0)
    sigmas = {"pose_sigma_1": pose if camera == 1 else exact}
    sigmas["pose_sigma_2"] = pose if camera == 2 else exact
    errors = []
    for _ in range(60):
        X = _rotated(X1 if camera == 1 else X2, rng.normal(0, sigma_th, 3))
        X[:3, 3] += rng.normal(0, sigma_p, 3)
        pair = (X, X2) if camera == 1 else (X1, X)
        tri = triangulate_rays(*pair, xn1, xn2)
        errors.append(np.linalg.norm(tri.points_W - points, axis=1))
    actual = np.percentile(np.array(errors), 68, axis=0)
    exact_tri = triangulate_rays(X1, X2, xn1, xn2)
    predicted = expected_error_m(exact_tri, focal_px=K.fx, angular_noise_px=1e-9, **sigmas)
    ratio = predicted / actual
    assert 0.7 < np.median(ratio) < 1.4
    assert np.mean((ratio > 0.5) & (ratio < 2.0)) > 0.9
    # The filter: the predicted error of each point's pose bounds what is kept.
    loose = TriangulationFilter(min_parallax_deg=0.0, z_floor_min_m=-np.inf)
    keep = filter_points(exact_tri, loose, focal_px=K.fx, **sigmas)
    bare = expected_error_m(exact_tri, focal_px=K.fx, angular_noise_px=0.5)
    with_pose = expected_error_m(exact_tri, focal_px=K.fx, angular_noise_px=0.5, **sigmas)
    np.testing.assert_array_equal(keep, with_pose <= 0.1)
    assert np.all(with_pose >= bare) and np.count_nonzero(bare <= 0.1) > np.count_nonzero(keep)
    # Off: the poses are taken as exact.
    trusting = TriangulationFilter(min_parallax_deg=0.0, z_floor_min_m=-np.inf,
                                   pose_uncertainty=False)  # fmt: skip
    np.testing.assert_array_equal(
        filter_points(exact_tri, trusting, focal_px=K.fx, **sigmas), bare <= 0.1
    )
    with pytest.raises(ValueError, match="pose_sigma_1"):
        expected_error_m(exact_tri, focal_px=K.fx, angular_noise_px=0.5, pose_sigma_1=(-1, 0))
