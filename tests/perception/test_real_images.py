"""Perception on real images from real cameras, against their ground truth.

The stereo pairs and photographs come from installed packages (scikit-image, a test
dependency; Debian's opencv-doc where installed), see hapticnav.perception.real_data. Every
call uses the defaults: no option per data set.
"""

import cv2
import numpy as np
import pytest

from hapticnav.perception import real_data
from hapticnav.perception.camera_model import CameraIntrinsics
from hapticnav.perception.keyframes import Keyframe, detect_corners
from hapticnav.perception.matching import match_keyframes
from hapticnav.perception.target_detector import TargetDetector
from hapticnav.perception.two_view import match_and_triangulate


def _load(loader, **kwargs):
    try:
        return loader(**kwargs)
    except real_data.DataUnavailable as error:
        pytest.skip(str(error))


def _two_view(pair, **kwargs):
    result = match_and_triangulate(
        pair.left, pair.right, pair.K, pair.X_WC_left, pair.X_WC_right, **kwargs
    )
    errors = pair.disparity_errors_px(result.uv_1, result.uv_2)
    return result, errors[np.isfinite(errors)]


def test_motorcycle_at_its_own_intrinsics_meets_the_bound():
    pair = _load(real_data.motorcycle)
    result, errors = _two_view(pair, K_2=pair.K_right)  # each camera's own intrinsics
    assert len(result.p_W) >= 150, result.match.diagnostics
    assert len(errors) >= 120  # most points have a ground truth
    assert np.mean(errors < 1.0) >= 0.90
    assert np.median(errors) < 0.3
    # Depths are the scene's: the ground truth's depth f b / (d + doffs) at the same pixels.
    f = pair.K[0, 0]
    cols = np.rint(result.uv_1[:, 0]).astype(int)
    rows = np.rint(result.uv_1[:, 1]).astype(int)
    doffs = pair.K_right[0, 2] - pair.K[0, 2]
    true_depth = f * pair.baseline_m / (pair.disparity_px[rows, cols] + doffs)
    known = np.isfinite(true_depth)
    relative = np.abs(result.p_W[known, 2] - true_depth[known]) / true_depth[known]
    assert np.median(relative) < 0.01
    # Every returned point lies within the triangulation filter's range (5 m by default).
    assert np.max(np.linalg.norm(result.p_W, axis=1)) <= 5.0


def test_motorcycle_with_the_principal_point_offset_ignored():
    # One intrinsic matrix for both cameras although their principal points differ by 31 px:
    # the implied depths are too large, so fewer points fall within 5 m; those that do are
    # still matched to within 1 px.
    pair = _load(real_data.motorcycle)
    result, errors = _two_view(pair)
    assert len(result.p_W) >= 100
    assert np.mean(errors < 1.0) >= 0.88


def test_aloe_matches_against_its_integer_ground_truth():
    # Metric depth unknown (no principal-point offset published with it): the matches are
    # checked on their disparity, with the depth interval unbounded.
    pair = _load(real_data.aloe)
    intrinsics = CameraIntrinsics.from_matrix(pair.K, pair.left.shape[1], pair.left.shape[0])
    kf1 = Keyframe(0.0, pair.left, pair.X_WC_left, detect_corners(pair.left))
    kf2 = Keyframe(0.0, pair.right, pair.X_WC_right)
    match = match_keyframes(kf1, kf2, intrinsics, depth_range_m=(0.1, np.inf))
    errors = pair.disparity_errors_px(match.uv_1, match.uv_2)
    errors = errors[np.isfinite(errors)]
    assert match.n_inliers >= 150 and len(errors) >= 150
    assert np.mean(errors < 1.0) >= 0.95  # integer truth: +-0.5 px of it is rounding


def _target_photo(photos, name, side=240):
    image = photos[name]
    scale = side / max(image.shape)
    return cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)


def _scene(photos, background):
    image = cv2.resize(photos[background], (752, 480), interpolation=cv2.INTER_AREA)
    return (0.5 * image + 64).astype(np.uint8)  # a dimmer wall than the target


def test_target_detector_on_real_photographs_in_perspective_and_occluded():
    photos = _load(real_data.photographs)
    target = _target_photo(photos, "astronaut")
    detector = TargetDetector(target)
    h, w = target.shape
    centre = np.array([(w - 1) / 2, (h - 1) / 2, 1.0])
    found = 0
    cases = [(tilt, occluded) for tilt in (0, 30) for occluded in (0.0, 0.25)]
    for background in ("gravel", "brick"):
        for tilt, occluded in cases:
            quad = real_data.perspective_quad((w, h), (376, 240), 200, tilt)
            image, H = real_data.place_picture(_scene(photos, background), target, quad)
            image = real_data.occlude(image, quad, occluded, photos["camera"])
            detection = detector.detect(image)
            if detection is None:
                continue
            found += 1
            truth = H @ centre
            # Wherever it is found, it is found in the right place.
            assert np.linalg.norm(detection.center_uv - truth[:2] / truth[2]) < 3.0
    assert found >= 7  # of 8: square-on and 30 deg, whole and a quarter hidden


def test_target_detector_rejects_look_alike_real_photographs():
    photos = _load(real_data.photographs)
    full = photos["astronaut"]
    half = full.shape[1] // 2
    detector = TargetDetector(_target_photo({"left": full[:, :half]}, "left"))
    # The other half of the same photograph (same scene, colours, grain) and other photos.
    negatives = [_target_photo({"right": full[:, half:]}, "right")]
    negatives += [_target_photo(photos, name) for name in ("coffee", "chelsea", "rocket")]
    for background in ("gravel", "grass", "brick"):
        for picture in negatives:
            for tilt in (0, 45):
                quad = real_data.perspective_quad(picture.shape[::-1], (376, 240), 200, tilt)
                image, _ = real_data.place_picture(_scene(photos, background), picture, quad)
                assert detector.detect(image) is None


def test_target_detector_on_a_real_change_of_viewpoint():
    # Two real photographs of a planar wall ~30 deg apart with the true homography.
    pair = _load(real_data.graffiti)
    u0, v0, u1, v1 = 250, 170, 550, 470  # a 300 x 300 px piece of the first view as target
    target = pair.image_1[v0:v1, u0:u1]
    detection = TargetDetector(target).detect(pair.image_2)
    assert detection is not None
    centre = pair.H_21 @ np.array([u0 + (u1 - u0 - 1) / 2, v0 + (v1 - v0 - 1) / 2, 1.0])
    assert np.linalg.norm(detection.center_uv - centre[:2] / centre[2]) < 5.0
