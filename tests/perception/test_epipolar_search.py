"""The epipolar-segment search that starts LK without a depth prior (synthetic, exact truth)."""

import cv2
import numpy as np
import pytest

from hapticnav.common.errors import ConfigError
from hapticnav.perception.camera_model import CameraIntrinsics, look_at
from hapticnav.perception.epipolar_search import (
    epipolar_segments,
    lk_levels_for_residual,
    pyramid_level,
    search_segments,
)
from hapticnav.perception.keyframes import Keyframe, detect_corners
from hapticnav.perception.matching import (
    MatchParams,
    fb_threshold_px,
    match_keyframes,
    predict_pixels,
)
from hapticnav.perception.params import PerceptionParams
from hapticnav.perception.synthetic import render_planes


def _distance_to_segment(points, start, end):
    d = end - start
    s = np.clip(np.einsum("ij,ij->i", points - start, d) / np.einsum("ij,ij->i", d, d), 0, 1)
    return np.linalg.norm(points - (start + s[:, None] * d), axis=1)


def test_segment_holds_every_depth_of_the_interval(intrinsics):
    X1 = look_at([0.0, 0.0, 1.2], [2.5, 0.0, 1.15])
    X2 = look_at([0.05, 0.2, 1.25], [2.5, 0.3, 1.1])
    rng = np.random.default_rng(3)
    uv = rng.uniform([0, 0], [intrinsics.width - 1, intrinsics.height - 1], (200, 2))
    segments = epipolar_segments(intrinsics, X1, X2, uv, (0.3, 6.0))
    assert np.mean(segments.valid) > 0.9
    for depth in np.geomspace(0.3, 6.0, 12):
        projected = predict_pixels(intrinsics, X1, X2, uv, depth)
        inside = np.all(
            (projected >= 0) & (projected <= [intrinsics.width - 1, intrinsics.height - 1]), axis=1
        )
        # Every projection that lands in the image lies on the clipped segment (so a pixel
        # whose segment is invalid has none).
        assert np.all(segments.valid[inside])
        error = _distance_to_segment(
            projected[inside], segments.start_uv[inside], segments.end_uv[inside]
        )
        assert np.max(error) < 1e-6
    # The segments are clipped to the image.
    for end in (segments.start_uv, segments.end_uv):
        assert np.all(intrinsics.in_image(end[segments.valid]))
    # A segment entirely outside the image, or behind the camera, is invalid.
    X_behind = look_at([5.0, 0.0, 1.2], [10.0, 0.0, 1.2])  # looks away from the scene
    assert not np.any(epipolar_segments(intrinsics, X1, X_behind, uv, (0.3, 2.0)).valid)


def test_search_finds_a_stereo_shift_across_the_whole_range():
    rng = np.random.default_rng(0)
    intrinsics = CameraIntrinsics.from_fov(640, 480, 70.0, 55.0)
    base = rng.integers(0, 256, (60, 80)).astype(np.float32)

    shift = 150  # a fronto-parallel plane: every pixel moves 150 px left
    texture = cv2.resize(base, (640 + shift, 480), interpolation=cv2.INTER_CUBIC)
    texture = np.clip(texture, 0, 255).astype(np.uint8)
    left, right = texture[:, :640], texture[:, shift:]
    X1, X2 = np.eye(4), np.eye(4)
    depth_m = 1.0
    X2[0, 3] = shift * depth_m / intrinsics.fx  # the baseline that gives that disparity
    corners = detect_corners(left, max_corners=200).astype(np.float64)
    corners = corners[corners[:, 0] > shift + 10]  # visible in the right image
    segments = epipolar_segments(intrinsics, X1, X2, corners, (0.2, 10.0))
    result = search_segments(
        pyramid_level(left, 2),
        pyramid_level(right, 2),
        2,
        corners,
        segments,
        patch_px=7,
        step_px=1.0,
        min_ncc=0.5,
    )
    assert np.mean(result.found) > 0.9
    error = np.linalg.norm(result.uv[result.found] - (corners[result.found] - [shift, 0]), axis=1)
    assert np.percentile(error, 95) <= 4.0  # one coarse pixel at level 2
    # LK's pyramid reaches that residual from the guess.
    assert lk_levels_for_residual(6.0, 11) == 2
    assert lk_levels_for_residual(3.0, 11) == 1
    assert lk_levels_for_residual(100.0, 11) == 6


def _wall_pair(wall, intrinsics):
    """Two keyframes of the wall 17 cm apart (the first with its corners) and the homography
    that maps the first's pixels to the second's (the ground truth of a match)."""
    X1 = look_at([0.0, 0.0, 1.2], [2.5, 0.0, 1.15])
    X2 = look_at([0.02, 0.17, 1.22], [2.5, 0.22, 1.15])
    image_1, _ = render_planes([wall], intrinsics, X1)
    image_2, _ = render_planes([wall], intrinsics, X2)
    kf1 = Keyframe(0.0, image_1, X1, detect_corners(image_1))
    kf2 = Keyframe(0.5, image_2, X2)
    H = wall.homography(intrinsics, X2) @ np.linalg.inv(wall.homography(intrinsics, X1))
    return kf1, kf2, H


def test_matching_without_depth_prior_is_exact_on_a_plane(wall, intrinsics):
    kf1, kf2, H = _wall_pair(wall, intrinsics)
    for depths in (None, np.full(300, np.nan)):
        result = match_keyframes(kf1, kf2, intrinsics, corner_depths_m=depths)
        assert result.ok and result.n_inliers >= 200, result.diagnostics
        truth = np.column_stack((result.uv_1, np.ones(result.n_inliers))) @ H.T
        error = np.linalg.norm(result.uv_2 - truth[:, :2] / truth[:, 2:], axis=1)
        assert np.max(error) < 1.0 and np.median(error) < 0.1
    # One wrong depth for every corner (the old single prior, 0.6 m vs 2.5 m): LK's
    # 3-level pyramid cannot reach the true motion, the search does not need the prior.
    wrong = match_keyframes(
        kf1, kf2, intrinsics, MatchParams(lk_initial_guess="depth_prior", depth_prior_m=0.6)
    )
    assert wrong.n_inliers < 0.5 * result.n_inliers


def test_a_bounded_search_tracks_only_that_many_corners_spread_and_exact(wall, intrinsics):
    kf1, kf2, H = _wall_pair(wall, intrinsics)
    result = match_keyframes(kf1, kf2, intrinsics, max_searched_corners=40)
    assert result.ok and 30 <= result.diagnostics.n_tracked <= 40, result.diagnostics
    truth = np.column_stack((result.uv_1, np.ones(result.n_inliers))) @ H.T
    error = np.linalg.norm(result.uv_2 - truth[:, :2] / truth[:, 2:], axis=1)
    assert np.max(error) < 1.0 and np.median(error) < 0.1
    # Spread over the image, not the 40 strongest corners: the tracked corners span most of
    # the image in both directions (each quarter of the image holds some).
    quarters = (result.uv_1 // [intrinsics.width / 2, intrinsics.height / 2]).astype(int)
    assert len({tuple(q) for q in quarters}) == 4
    # Corners with a depth need no search and are not bounded.
    depths = np.full(len(kf1.corners), 2.5)
    depths[:100] = np.nan
    both = match_keyframes(kf1, kf2, intrinsics, corner_depths_m=depths, max_searched_corners=40)
    assert both.diagnostics.n_tracked >= 200 - 10
    with pytest.raises(ValueError, match="max_searched_corners"):
        match_keyframes(kf1, kf2, intrinsics, max_searched_corners=0)


def test_forward_backward_threshold_scales_with_the_image():
    params = MatchParams()
    paper = CameraIntrinsics.from_fov()
    double = CameraIntrinsics.from_fov(1504, 960)
    half = CameraIntrinsics.from_fov(376, 240)
    assert fb_threshold_px(params, paper) == pytest.approx(1.0, abs=1e-3)
    assert fb_threshold_px(params, double) == pytest.approx(2.0, abs=2e-3)
    assert fb_threshold_px(params, half) == 1.0  # the floor


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("lk_initial_guess", "prior", r"lk_initial_guess: got 'prior'; allowed: one of"),
        ("search_level", -1, r"search_level: got -1; allowed: an integer, 0 <= value <= 6"),
        ("search_level", 1.5, r"search_level: got 1.5; allowed: an integer, 0 <= value <= 6"),
        ("search_patch_px", 6, r"search_patch_px: got 6; allowed: an odd integer >= 3"),
        ("search_step_px", 0.0, r"search_step_px: got 0.0; allowed: a number > 0"),
        ("search_min_ncc", 1.0, r"search_min_ncc: got 1.0; allowed: -1 <= value < 1"),
        ("search_min_margin", -0.1, r"search_min_margin: got -0.1; allowed: 0 <= value < 1"),
        ("lk_refine_window_px", 2, r"lk_refine_window_px: got 2; allowed: 0 \(off\) or an"),
        ("fb_reference_diagonal_px", float("nan"), r"fb_reference_diagonal_px: got nan"),
    ],
)
def test_new_match_params_are_validated(field, value, message):
    with pytest.raises(ValueError, match=message):
        MatchParams(**{field: value}).validate()


def test_depth_range_and_corner_depths_are_validated(wall, intrinsics):
    X1 = look_at([0.0, 0.0, 1.2], [2.5, 0.0, 1.15])
    X2 = look_at([0.02, 0.17, 1.22], [2.5, 0.22, 1.15])
    image, _ = render_planes([wall], intrinsics, X1)
    kf1 = Keyframe(0.0, image, X1, detect_corners(image, max_corners=50))
    kf2 = Keyframe(0.5, image, X2)
    with pytest.raises(ValueError, match="near < far"):
        match_keyframes(kf1, kf2, intrinsics, depth_range_m=(2.0, 1.0))
    with pytest.raises(ValueError, match=r"depth_range_m\[0\] \(near\)"):
        match_keyframes(kf1, kf2, intrinsics, depth_range_m=(0.0, 1.0))
    with pytest.raises(ValueError, match="corner_depths_m must hold one depth per corner"):
        match_keyframes(kf1, kf2, intrinsics, corner_depths_m=np.full(3, 1.0))


def test_new_fields_give_one_line_scenario_errors():
    params = PerceptionParams()
    params.matching.lk_initial_guess = "guess"  # as yaml_load_typed assigns it
    with pytest.raises(ConfigError) as error:
        params.validate()
    message = str(error.value)
    assert "\n" not in message
    assert message.startswith("perception.matching.lk_initial_guess: got 'guess'; allowed:")
    assert "epipolar_search" in message
    params = PerceptionParams()
    params.matching.search_min_ncc = float("nan")
    with pytest.raises(ConfigError, match=r"perception.matching.search_min_ncc: got nan"):
        params.validate()
