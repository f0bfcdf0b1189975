"""Shared synthetic scenes for the perception tests (textured planes with known geometry)."""

import numpy as np
import pytest

from hapticnav.perception.camera_model import CameraIntrinsics
from hapticnav.perception.synthetic import wall_plane


@pytest.fixture(scope="session")
def intrinsics():
    """The paper camera: 752 x 480 px, 71 x 49 deg."""
    return CameraIntrinsics.from_fov()


@pytest.fixture(scope="session")
def wall():
    """A textured wall at x = 2.5 m (5 mm texture pixels, 4 cm blocks)."""
    return wall_plane(x_m=2.5, y_range_m=(-2.5, 2.5), z_range_m=(0.0, 2.5), seed=7)


def project_points(X_WC, points_W):
    """Normalised coordinates and depths of world points in a camera."""
    p_C = (np.asarray(points_W) - X_WC[:3, 3]) @ X_WC[:3, :3]
    return p_C[:, :2] / p_C[:, 2:], p_C[:, 2]
