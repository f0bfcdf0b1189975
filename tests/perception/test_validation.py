"""The per-frame input checks: a pose is a rigid transform, else an error that says why."""

import math

import numpy as np
import pytest

from hapticnav.common.arrays import RIGID_TOLERANCE, as_pose
from hapticnav.perception.camera_model import look_at
from hapticnav.perception.keyframes import Keyframe


def test_a_rigid_transform_is_returned_as_float64():
    X = look_at([0.3, -0.2, 1.1], [3.0, 0.5, 1.4])
    checked = as_pose(X.tolist(), "X_WC")
    assert checked.dtype == np.float64 and checked.shape == (4, 4)
    np.testing.assert_array_equal(checked, X)
    # Within the tolerance of R^T R = I: accepted (an estimate's rounding).
    nudged = X.copy()
    nudged[0, 0] += 0.3 * RIGID_TOLERANCE
    as_pose(nudged, "X_WC")


def _rotation_z(angle):
    X = np.eye(4)
    c, s = math.cos(angle), math.sin(angle)
    X[:2, :2] = [[c, -s], [s, c]]
    return X


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda X: X.__setitem__((1, 3), np.nan), "X_WC must be finite"),
        (lambda X: X.__setitem__((2, 2), np.inf), "X_WC must be finite"),
        (lambda X: X.__setitem__((3, 3), 1.0 + 10 * RIGID_TOLERANCE), "last row"),
        (lambda X: X.__setitem__((3, 0), 0.5), "last row"),
        # A reflection: orthonormal, det R = -1.
        (lambda X: X.__setitem__((2, slice(0, 3)), -X[2, :3]), "det R = -1"),
        # Columns not orthogonal (a shear), and one not of unit length (a scale).
        (lambda X: X.__setitem__((0, 1), 0.1), "|R^T R - I|max = 0."),
        (lambda X: X.__setitem__((2, 2), 2.0), "|R^T R - I|max = 3"),
    ],
)
def test_a_pose_that_is_not_a_rigid_transform_is_refused_with_the_reason(change, message):
    X = _rotation_z(0.7)
    X[:3, 3] = [1.0, 2.0, 0.5]
    change(X)
    with pytest.raises(ValueError, match="X_WC must") as error:
        as_pose(X, "X_WC")
    assert message in str(error.value)


def test_a_pose_of_the_wrong_shape_is_refused():
    with pytest.raises(ValueError, match=r"4x4 .* got shape \(3, 4\)"):
        as_pose(np.eye(4)[:3], "X_WC")
    with pytest.raises(ValueError, match="X_WC must be a 4x4"):
        as_pose("identity", "X_WC")


def test_a_keyframe_converts_its_image_to_float32_once():
    gray = (np.arange(48 * 64) % 251).astype(np.uint8).reshape(48, 64)
    keyframe = Keyframe(time_s=0.0, gray=gray, X_WC=np.eye(4))
    image = keyframe.gray_float32()
    assert image.dtype == np.float32
    np.testing.assert_array_equal(image, gray)
    assert keyframe.gray_float32() is image
    # A keyframe given another image (of the same size or not) converts that one.
    keyframe.gray = 255 - gray
    np.testing.assert_array_equal(keyframe.gray_float32(), 255 - gray)
    keyframe.gray = gray[:24]
    np.testing.assert_array_equal(keyframe.gray_float32(), gray[:24])
