"""Camera model: paper intrinsics, projection round trips, pose helpers, bad inputs."""

import math

import numpy as np
import pytest

from hapticnav.perception.camera_model import (
    CameraIntrinsics,
    invert_pose,
    look_at,
    pixel_rays_W,
    relative_pose,
)


def test_from_fov_paper_camera():
    K = CameraIntrinsics.from_fov(752, 480, 71.0, 49.0)
    assert K.width == 752 and K.height == 480
    assert K.cx == pytest.approx(375.5) and K.cy == pytest.approx(239.5)
    # The stated FOV is recovered from the focal lengths.
    assert math.degrees(2 * math.atan(376 / K.fx)) == pytest.approx(71.0, abs=1e-9)
    assert math.degrees(2 * math.atan(240 / K.fy)) == pytest.approx(49.0, abs=1e-9)
    assert K.K.shape == (3, 3) and K.K[2, 2] == 1.0


def test_project_normalize_round_trip():
    K = CameraIntrinsics.from_fov()
    rng = np.random.default_rng(0)
    p_C = np.column_stack((rng.uniform(-1, 1, (50, 2)), rng.uniform(0.5, 5.0, 50)))
    uv = K.project(p_C)
    xn = K.normalize(uv)
    np.testing.assert_allclose(xn, p_C[:, :2] / p_C[:, 2:], atol=1e-12)
    np.testing.assert_allclose(K.denormalize(xn), uv, atol=1e-9)
    assert np.all(np.isnan(K.project([[0.0, 0.0, -1.0]])))


def test_pose_helpers_and_rays():
    X_WC = look_at([1.0, 2.0, 1.5], [4.0, 2.0, 1.0])
    np.testing.assert_allclose(invert_pose(X_WC) @ X_WC, np.eye(4), atol=1e-12)
    X_WC2 = look_at([1.0, 2.5, 1.5], [4.0, 2.0, 1.0])
    np.testing.assert_allclose(X_WC @ relative_pose(X_WC, X_WC2), X_WC2, atol=1e-12)
    K = CameraIntrinsics.from_fov()
    origin, dirs = pixel_rays_W(K, X_WC, [[K.cx, K.cy]])
    target = np.array([4.0, 2.0, 1.0]) - origin
    np.testing.assert_allclose(dirs[0], target / np.linalg.norm(target), atol=1e-12)
    # Camera y points down in the world (z up): image "up" is world up.
    assert X_WC[2, 1] < 0


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"width_px": 0}, "width_px"),
        ({"fov_x_deg": 180.0}, "fov_x_deg"),
        ({"fov_y_deg": -3.0}, "fov_y_deg"),
    ],
)
def test_from_fov_rejects_bad_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        CameraIntrinsics.from_fov(**kwargs)


def test_bad_inputs_name_the_argument():
    K = CameraIntrinsics.from_fov()
    with pytest.raises(ValueError, match="pixels"):
        K.normalize(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="p_C"):
        K.project([[np.nan, 0.0, 1.0]])
    with pytest.raises(ValueError, match="fx"):
        CameraIntrinsics(10, 10, -1.0, 1.0, 5.0, 5.0)
    bad = np.eye(4)
    bad[:3, :3] *= 2.0
    with pytest.raises(ValueError, match="rigid"):
        invert_pose(bad)
