"""The scene's pure geometry and the viewer section's checks."""

import numpy as np
import pytest
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RotationMatrix

from hapticnav.common.errors import ConfigError
from hapticnav.common.rotation import quat_to_rotation, quaternion_matrices
from hapticnav.perception.camera_model import CameraIntrinsics
from hapticnav.viz.geometry import frustum_segments_C, rotation_z_to
from hapticnav.viz.params import ViewerParams


def test_frustum_corners_project_onto_the_image_corners():
    # The paper's camera: 752 x 480 px, 71 x 49 deg. The far corners of the drawn frustum are
    # the rays through the image's corners (the edges of the field of view).
    seg = frustum_segments_C(71.0, 49.0, 2.0)
    assert seg.shape == (2, 3, 8)
    np.testing.assert_allclose(seg[0][:, :4], 0.0)  # four edges from the optical centre
    corners = seg[1][:, :4].T
    np.testing.assert_allclose(corners[:, 2], 2.0)
    K = CameraIntrinsics.from_fov(752, 480, 71.0, 49.0)
    pixels = K.project(corners)
    half = np.array([K.width, K.height]) / 2
    centre = np.array([K.cx, K.cy])
    np.testing.assert_allclose(np.abs(pixels - centre), np.broadcast_to(half, (4, 2)), atol=0.6)
    # The rectangle closes: each side ends where the next begins.
    np.testing.assert_allclose(seg[1][:, 4:], np.roll(seg[0][:, 4:], -1, axis=1))


@pytest.mark.parametrize(
    "direction", [[0, 0, 1], [0, 0, -3], [1, 0, 0], [0.3, -2.0, 0.7], [1e-9, 0, -1]]
)
def test_rotation_z_to_is_a_rotation_taking_z_to_the_direction(direction):
    R = rotation_z_to(direction)
    d = np.asarray(direction, float)
    np.testing.assert_allclose(R @ [0, 0, 1], d / np.linalg.norm(d), atol=1e-9)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_rotation_z_to_refuses_a_zero_vector():
    with pytest.raises(ValueError, match="non-zero"):
        rotation_z_to([0.0, 0.0, 0.0])


def test_quaternion_matrices_match_drake():
    rng = np.random.default_rng(3)
    qs = rng.normal(size=(5, 4))  # not unit: both helpers normalise
    batch = quaternion_matrices(qs)
    for q, R in zip(qs, batch, strict=True):
        expected = RotationMatrix(Quaternion(q / np.linalg.norm(q))).matrix()
        np.testing.assert_allclose(quat_to_rotation(q), expected, atol=1e-12)
        np.testing.assert_allclose(R, expected, atol=1e-12)


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("rate_hz", 0.0, "viewer.rate_hz: got 0.0; allowed: 0 < value <= 100"),
        ("rate_hz", 500.0, "viewer.rate_hz: got 500.0; allowed: 0 < value <= 100"),
        ("force_scale_m_per_N", -1.0, "viewer.force_scale_m_per_N: got -1.0"),
        ("trail_max_points", 1, "viewer.trail_max_points: got 1; allowed: an integer >= 2"),
        ("camera_target_m", [1.0, 2.0], "viewer.camera_target_m: got [1.0, 2.0]"),
        ("record", "yes", "viewer.record: got 'yes'; allowed: true or false"),
    ],
)
def test_bad_viewer_fields_are_named(field, value, message):
    params = ViewerParams(**{field: value})
    with pytest.raises(ConfigError) as error:
        params.validate("viewer")
    assert message in str(error.value)


def test_the_scenario_checks_the_viewer_section(make_scenario):
    with pytest.raises(ConfigError, match=r"viewer\.map_snapshot_period_s: got 0\.0"):
        make_scenario("viewer.map_snapshot_period_s=0")
    with pytest.raises(ConfigError, match=r"viewer\.colour: unknown field"):
        make_scenario("viewer.colour=1")
    assert make_scenario("viewer.record=false").viewer.record is False
