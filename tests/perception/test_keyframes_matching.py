"""Keyframe buffer pair selection, corners, and LK + RANSAC + gate on a rendered plane pair."""

import cv2
import numpy as np
import pytest

from hapticnav.perception.camera_model import look_at
from hapticnav.perception.keyframes import Keyframe, KeyframeBuffer, detect_corners
from hapticnav.perception.matching import (
    MatchParams,
    essential_from_poses,
    fundamental_from_essential,
    match_keyframes,
    predict_pixels,
    sampson_distance_px,
)
from hapticnav.perception.synthetic import render_planes
from hapticnav.perception.triangulation import triangulate_rays
from hapticnav.perception.two_view import match_and_triangulate

GRAY = np.zeros((48, 64), np.uint8)


def _frame(t, y):
    return Keyframe(time_s=t, gray=GRAY, X_WC=look_at([0.0, y, 1.0], [3.0, y, 1.0]))


def test_pair_selection_follows_the_paper():
    buffer = KeyframeBuffer(capacity=10, baseline_min_m=0.15, max_candidates=3)
    assert buffer.candidate_pairs() == []
    ys = [0.0, 0.02, 0.05, 0.08, 0.10, 0.14, 0.18, 0.22, 0.26, 0.30]
    frames = [_frame(0.1 * i, y) for i, y in enumerate(ys)]
    for frame in frames:
        buffer.add(frame)
    pairs = buffer.candidate_pairs()
    assert all(first is frames[-1] for first, _ in pairs)
    # Newest at 0.30: the latest beyond 15 cm is y = 0.14 (16 cm), then older ones.
    assert [second.X_WC[1, 3] for _, second in pairs] == pytest.approx([0.14, 0.10, 0.08])
    # Capacity: the oldest is dropped.
    buffer.add(_frame(1.0, 0.31))
    assert len(buffer) == 10 and next(iter(buffer)) is frames[1]
    # Hovering (no keyframe far enough): no pair, so no map update.
    hover = KeyframeBuffer(capacity=5)
    for i in range(5):
        hover.add(_frame(0.1 * i, 0.001 * i))
    assert hover.candidate_pairs() == []
    with pytest.raises(ValueError, match="time_s"):
        buffer.add(_frame(0.0, 0.0))


def test_detect_corners(wall, intrinsics):
    image, _ = render_planes([wall], intrinsics, look_at([0.0, 0.0, 1.2], [2.5, 0.0, 1.2]))
    corners = detect_corners(image, max_corners=300)
    assert corners.shape == (300, 2) and corners.dtype == np.float32
    half = detect_corners(image, max_corners=300, downscale=2)
    assert half.shape == (300, 2)
    assert np.all((half >= 0) & (half <= [intrinsics.width, intrinsics.height]))
    assert detect_corners(np.full((480, 752), 128, np.uint8)).shape == (0, 2)
    with pytest.raises(ValueError, match="gray"):
        detect_corners(np.zeros((10, 10), np.float32))
    with pytest.raises(ValueError, match="gray"):
        detect_corners(np.zeros((0, 10), np.uint8))


def test_known_essential_matrix_sampson(intrinsics):
    rng = np.random.default_rng(0)
    X1 = look_at([0.0, 0.0, 1.0], [3.0, 0.0, 1.0])
    X2 = look_at([0.1, 0.15, 1.05], [3.0, 0.2, 1.0])
    points = rng.uniform([1.0, -1.0, 0.5], [4.0, 1.0, 1.5], (100, 3))
    uv = []
    for X in (X1, X2):
        p_C = (points - X[:3, 3]) @ X[:3, :3]
        uv.append(intrinsics.project(p_C))
    F = fundamental_from_essential(essential_from_poses(X1, X2), intrinsics)
    assert np.max(sampson_distance_px(F, uv[0], uv[1])) < 1e-8
    # Moving a point 3 px off its epipolar line in image 2 only: the Sampson distance is the
    # first-order 4-D correction, split over both images: ~3 / sqrt(2) px here.
    line = F @ np.append(uv[0][0], 1.0)
    normal = line[:2] / np.linalg.norm(line[:2])
    moved = uv[1][:1] + 3.0 * normal
    assert sampson_distance_px(F, uv[0][:1], moved)[0] == pytest.approx(3.0 / np.sqrt(2), rel=0.1)


def _pair(wall, intrinsics):
    X1 = look_at([0.0, 0.0, 1.2], [2.5, 0.0, 1.15])
    X2 = look_at([0.02, 0.17, 1.22], [2.5, 0.22, 1.15])
    image_1, depth_1 = render_planes([wall], intrinsics, X1)
    image_2, _ = render_planes([wall], intrinsics, X2)
    return X1, X2, image_1, image_2, depth_1


@pytest.mark.parametrize("method", ["magsac", "fast"])
def test_lk_ransac_on_a_rendered_plane(wall, intrinsics, method):
    X1, X2, image_1, image_2, _ = _pair(wall, intrinsics)
    kf1 = Keyframe(0.0, image_1, X1, detect_corners(image_1))
    kf2 = Keyframe(0.5, image_2, X2)
    result = match_keyframes(kf1, kf2, intrinsics, MatchParams(ransac_method=method))
    assert result.ok, result.diagnostics
    d = result.diagnostics
    assert d.n_corners == 300 and result.n_inliers >= 200
    assert d.n_corners >= d.n_tracked >= d.n_fb_ok >= d.n_ransac_inliers >= d.n_gate_inliers
    # Ground truth: the plane's homography maps image 1 to image 2 exactly.
    H = wall.homography(intrinsics, X2) @ np.linalg.inv(wall.homography(intrinsics, X1))
    truth = np.column_stack((result.uv_1, np.ones(result.n_inliers))) @ H.T
    truth = truth[:, :2] / truth[:, 2:]
    error_px = np.linalg.norm(result.uv_2 - truth, axis=1)
    assert np.max(error_px) < 1.0 and np.median(error_px) < 0.2
    # Triangulated inliers lie on the plane x = 2.5 m within a few mm.
    tri = triangulate_rays(
        X1, X2, intrinsics.normalize(result.uv_1), intrinsics.normalize(result.uv_2)
    )
    plane_error = np.abs(tri.points_W[:, 0] - 2.5)
    assert np.median(plane_error) < 0.003 and np.percentile(plane_error, 95) < 0.01


def test_known_pose_gate_rejects_wrong_pose_and_textureless(wall, intrinsics):
    X1, X2, image_1, image_2, _ = _pair(wall, intrinsics)
    kf1 = Keyframe(0.0, image_1, X1, detect_corners(image_1))
    kf2 = Keyframe(0.5, image_2, X2)
    result = match_keyframes(kf1, kf2, intrinsics, MatchParams(known_pose_gate_px=0.0))
    assert result.ok and result.n_inliers > 200
    # Against the essential matrix of a pose 20 cm off, most RANSAC inliers fail the 2 px gate.
    X2_wrong = X2.copy()
    X2_wrong[:3, 3] += [0.0, 0.0, 0.2]
    F_wrong = fundamental_from_essential(essential_from_poses(X1, X2_wrong), intrinsics)
    F_right = fundamental_from_essential(essential_from_poses(X1, X2), intrinsics)
    assert np.mean(sampson_distance_px(F_wrong, result.uv_1, result.uv_2) < 2.0) < 0.3
    assert np.all(sampson_distance_px(F_right, result.uv_1, result.uv_2) < 1.0)
    # Injected outliers (shuffled matches) pass the forward-backward check only by chance;
    # the gate of the true pose rejects those that did.
    shuffled = result.uv_2[np.random.default_rng(0).permutation(result.n_inliers)]
    assert np.mean(sampson_distance_px(F_right, result.uv_1, shuffled) < 2.0) < 0.1
    # Textureless: empty result with a reason, no exception.
    flat = np.full_like(image_1, 90)
    empty = match_keyframes(Keyframe(0.0, flat, X1), Keyframe(0.5, flat, X2), intrinsics)
    assert not empty.ok and empty.n_inliers == 0 and "corners" in empty.diagnostics.failure
    assert empty.uv_1.shape == (0, 2)
    with pytest.raises(ValueError, match="kf2.gray"):
        match_keyframes(kf1, Keyframe(0.5, image_2[:100], X2), intrinsics)


def test_match_and_triangulate_public_api(wall, intrinsics):
    X1, X2, image_1, image_2, depth_1 = _pair(wall, intrinsics)
    result = match_and_triangulate(image_1, image_2, intrinsics.K, X1, X2, max_corners=200)
    assert len(result.p_W) > 100
    assert result.uv_1.shape == result.uv_2.shape == (len(result.p_W), 2)
    assert np.median(np.abs(result.p_W[:, 0] - 2.5)) < 0.003
    with pytest.raises(ValueError, match="unknown option"):
        match_and_triangulate(image_1, image_2, intrinsics.K, X1, X2, no_such_option=1)
    # An option's value is checked as the params' validate() checks it, named as given.
    with pytest.raises(ValueError, match=r"^lk_window_px: got 2; allowed: an integer >= 3$"):
        match_and_triangulate(image_1, image_2, intrinsics.K, X1, X2, lk_window_px=2)
    with pytest.raises(ValueError, match=r"^max_range_m: got 0.0; allowed: a number > 0$"):
        match_and_triangulate(image_1, image_2, intrinsics.K, X1, X2, max_range_m=0.0)
    with pytest.raises(ValueError, match="image_2"):
        match_and_triangulate(image_1, image_2.astype(float), intrinsics.K, X1, X2)
    with pytest.raises(ValueError, match="X_WC1"):
        match_and_triangulate(image_1, image_2, intrinsics.K, np.ones((4, 4)), X2)


def test_match_and_triangulate_with_a_second_camera_matrix(wall, intrinsics):
    # Image 2 from a camera whose principal point is 12.5 px right and 4 px down of image 1's
    # (same rays: the image shifted), described by its own K_2.
    X1, X2, image_1, image_2, _ = _pair(wall, intrinsics)
    shift = np.float32([[1.0, 0.0, 12.5], [0.0, 1.0, 4.0]])
    shifted = cv2.warpAffine(image_2, shift, image_2.shape[::-1], flags=cv2.INTER_LINEAR)
    K_2 = intrinsics.K.copy()
    K_2[0, 2] += 12.5
    K_2[1, 2] += 4.0
    result = match_and_triangulate(image_1, shifted, intrinsics.K, X1, X2, K_2=K_2)
    assert len(result.p_W) > 150
    assert np.median(np.abs(result.p_W[:, 0] - 2.5)) < 0.003
    # uv_2 is in image 2's own pixels: the plane's homography into image 2, then the shift.
    H = wall.homography(intrinsics, X2) @ np.linalg.inv(wall.homography(intrinsics, X1))
    truth = np.column_stack((result.uv_1, np.ones(len(result.uv_1)))) @ H.T
    truth = truth[:, :2] / truth[:, 2:] + [12.5, 4.0]
    assert np.median(np.linalg.norm(result.uv_2 - truth, axis=1)) < 0.2
    with pytest.raises(ValueError, match="K must be a finite 3x3 matrix"):
        match_and_triangulate(image_1, shifted, intrinsics.K, X1, X2, K_2=np.eye(2))


def test_predicted_pixels_behind_the_other_camera_keep_their_position(intrinsics):
    # The second camera stands 2 m ahead of the first, past a point 1 m in front of the first:
    # that point is behind it (it once raised on the NaN it projected to).
    X_a = look_at([0.0, 0.0, 1.0], [5.0, 0.0, 1.0])
    X_b = look_at([2.0, 0.0, 1.0], [5.0, 0.0, 1.0])
    uv = np.array([[intrinsics.cx, intrinsics.cy], [intrinsics.cx + 50.0, intrinsics.cy]])
    out = predict_pixels(intrinsics, X_a, X_b, uv, np.array([1.0, 4.0]))
    np.testing.assert_allclose(out[0], uv[0])  # behind camera b: unchanged
    # 4 m ahead of a is 2 m ahead of b: the offset from the centre doubles (pinhole).
    np.testing.assert_allclose(out[1], [intrinsics.cx + 100.0, intrinsics.cy], atol=1e-9)
    assert np.all(np.isfinite(out))


def test_a_long_pair_reaches_farther_back():
    buffer = KeyframeBuffer(capacity=20, baseline_min_m=0.15, baseline_max_m=0.6)
    ys = 0.03 * np.arange(20)  # 3 cm a frame
    for i, y in enumerate(ys):
        buffer.add(_frame(0.1 * i, y))
    newest = ys[-1]
    short = buffer.candidate_pairs()[0][1].X_WC[1, 3]
    long = buffer.candidate_pairs(0.3)[0][1].X_WC[1, 3]
    # The latest keyframe beyond each least baseline, within the buffer's most.
    assert newest - short == pytest.approx(0.18) and newest - long == pytest.approx(0.33)
    assert buffer.candidate_pairs(0.6) == []  # none beyond the most


def _two_contrasts():
    """Left half: a random texture at full contrast; right half: the same at 5 %."""
    rng = np.random.default_rng(3)
    texture = cv2.resize(rng.uniform(0, 255, (60, 94)), (752, 480), interpolation=cv2.INTER_NEAREST)
    image = np.full((480, 752), 128.0)
    image[:, :376] = texture[:, :376]
    image[:, 376:] = 128.0 + 0.05 * (texture[:, 376:] - 128.0)
    return np.clip(image, 0, 255).astype(np.uint8)


def test_grid_corners_spread_over_regions_of_low_contrast():
    image = _two_contrasts()
    whole = detect_corners(image, max_corners=200, downscale=2)
    grid = detect_corners(image, max_corners=200, downscale=2, grid=(8, 6))
    # One threshold relative to the strongest corner leaves the faint half without corners
    # (5 % contrast: ~2.5e-3 of the response); per-cell thresholds give it its share.
    assert np.count_nonzero(whole[:, 0] > 380) == 0
    right = np.count_nonzero(grid[:, 0] > 380)
    assert len(grid) == 200 and 80 <= right <= 120
    # Every cell of the grid that has texture gets corners.
    cells = np.unique((grid[:, 1] * 6 // 480) * 8 + grid[:, 0] * 8 // 752)
    assert len(cells) == 48
    # A corner is a local maximum: the nearest two are at least a pixel apart.
    d = np.linalg.norm(grid[:, None] - grid[None], axis=2) + 1e9 * np.eye(len(grid))
    assert d.min() >= 2.0
    # A flat image still has none; the mask still applies.
    assert detect_corners(np.full((480, 752), 128, np.uint8), grid=(8, 6)).shape == (0, 2)
    mask = np.zeros((480, 752), np.uint8)
    mask[:, :376] = 255
    masked = detect_corners(image, max_corners=200, downscale=2, grid=(8, 6), mask=mask)
    assert len(masked) > 0 and masked[:, 0].max() < 380


def test_lk_of_a_subset_of_the_corners_gives_their_tracks_of_all(wall, intrinsics):
    # LK tracks each corner on its own: leaving corners out of the call (those the epipolar
    # search did not find) changes none of the others' tracks, to the bit.
    from hapticnav.perception.matching import _lk, _lk_subset, predict_pixels

    X1, X2, image_1, image_2, depth_1 = _pair(wall, intrinsics)
    points = detect_corners(image_1).reshape(-1, 1, 2)
    uv = points.reshape(-1, 2)
    depths = depth_1[np.rint(uv[:, 1]).astype(int), np.rint(uv[:, 0]).astype(int)]
    guess = predict_pixels(intrinsics, X1, X2, uv, depths).astype(np.float32).reshape(-1, 1, 2)
    params = MatchParams()
    every, ok_every = _lk(image_1, image_2, points, params, guess, 3)
    left_out = np.arange(0, len(points), 3)
    subset, ok_subset = _lk_subset(image_1, image_2, points, params, guess, 3, left_out)
    tracked = np.ones(len(points), bool)
    tracked[left_out] = False
    assert np.count_nonzero(ok_every[tracked]) > 0.8 * np.count_nonzero(tracked)
    assert np.array_equal(subset[tracked], every[tracked])
    assert np.array_equal(ok_subset[tracked], ok_every[tracked])
    assert not ok_subset[left_out].any()
    assert np.array_equal(subset[left_out], points[left_out])
