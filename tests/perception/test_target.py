"""Target detector on warped / occluded / absent targets; ray localisation with outliers."""

import cv2
import numpy as np
import pytest

from hapticnav.perception.synthetic import random_logo, random_texture
from hapticnav.perception.target_detector import TargetDetector, TargetParams
from hapticnav.perception.target_localizer import LocalizerParams, TargetLocalizer


@pytest.fixture(scope="module")
def logo():
    return random_logo(240, 320, seed=11)


@pytest.fixture(scope="module")
def detector(logo):
    return TargetDetector(logo)


def len_kp(detector):
    return detector.n_target_keypoints


def _scene(logo, seed=5, destination=((300, 120), (520, 150), (510, 330), (290, 300))):
    """The logo warped to the quadrilateral ``destination`` (px) on a random texture: the
    image, the homography, the logo centre's true pixel and the outline."""
    background = random_texture(480, 752, seed=seed, block_px=10)
    source = np.float32([[0, 0], [319, 0], [319, 239], [0, 239]])
    destination = np.float32(destination)
    H = cv2.getPerspectiveTransform(source, destination)
    warped = cv2.warpPerspective(logo, H, (752, 480))
    mask = cv2.warpPerspective(np.full_like(logo, 255), H, (752, 480))
    scene = np.where(mask > 0, warped, background).astype(np.uint8)
    centre = cv2.perspectiveTransform(np.float64([[[159.5, 119.5]]]), H).reshape(2)
    return scene, H, centre, destination


def test_threshold_is_relative_to_target_features(detector, logo):
    assert detector.n_target_keypoints > 100
    p = TargetParams()
    expected = max(p.min_inliers_floor, int(np.ceil(p.min_inlier_fraction * len_kp(detector))))
    assert detector.threshold == expected
    assert TargetDetector(logo, TargetParams(min_inliers=40)).threshold == 40


def test_detects_warped_and_partly_occluded_target(detector, logo):
    scene, H, centre, outline = _scene(logo)
    occluded = scene.copy()
    occluded[100:250, 420:560] = 100  # hides about a third of the target
    for image in (scene, occluded):
        detection = detector.detect(image)
        assert detection is not None
        assert detection.inliers > detector.threshold
        # Each scene keypoint counts once, though the template is described at 3 scales.
        assert len(np.unique(detection.inlier_uv, axis=0)) == detection.inliers
        # The homography-mapped centre is within 3 px of the truth; the keypoint centroid lies
        # inside the target's outline.
        assert np.linalg.norm(detection.center_uv - centre) < 3.0
        inside = cv2.pointPolygonTest(outline.reshape(-1, 1, 2), detection.centroid_uv, False)
        assert inside > 0
        # The outline is extrapolated from the inliers: a few px off at the far corners.
        np.testing.assert_allclose(detection.corners_uv, outline, atol=20.0)
        assert len(detection.inlier_uv) == detection.inliers


def test_not_detected_without_the_target(detector):
    for seed in range(3):
        assert (
            detector.detect(random_texture(480, 752, seed=100 + seed, block_px=6 + 4 * seed))
            is None
        )
    assert detector.detect(random_logo(480, 752, seed=42, n_shapes=150)) is None
    assert detector.detect(np.full((480, 752), 128, np.uint8)) is None


def test_detector_bad_inputs(logo):
    with pytest.raises(ValueError, match="target_gray_image"):
        TargetDetector(np.full((50, 50), 7, np.uint8))
    with pytest.raises(ValueError, match="target_gray_image"):
        TargetDetector(logo.astype(np.float32))
    with pytest.raises(ValueError, match="feature"):
        TargetParams(feature="surf").validate()
    with pytest.raises(ValueError, match="gray"):
        TargetDetector(logo).detect(np.zeros((480, 752, 3), np.uint8))


def _rays(rng, target, n, noise_m=0.0):
    origins = rng.uniform([0.0, -1.0, 0.8], [1.0, 1.0, 1.6], size=(n, 3))
    aim = target + rng.normal(scale=noise_m, size=(n, 3)) if noise_m else np.tile(target, (n, 1))
    return origins, aim - origins


def test_localizer_waits_for_spread_then_is_exact():
    target = np.array([3.0, 0.2, 1.4])
    localizer = TargetLocalizer(LocalizerParams(min_rays=5, min_spread_deg=2.0, min_baseline_m=0.2))
    # Rays from almost the same place: no estimate.
    for i in range(10):
        origin = np.array([0.0, 0.001 * i, 1.0])
        localizer.add_ray(origin, target - origin, 0.1 * i)
    assert localizer.estimate() == (None, 0)
    # The same-viewpoint guard: rays within 2 cm of the last buffered origin are not buffered.
    assert len(localizer) == 1
    rng = np.random.default_rng(0)
    origins, dirs = _rays(rng, target, 20)
    for i, (o, d) in enumerate(zip(origins, dirs, strict=True)):
        localizer.add_ray(o, d, 1.0 + i)
    estimate, n_used = localizer.estimate()
    assert n_used == 21 and np.linalg.norm(estimate - target) < 1e-9


def test_localizer_rejects_outlier_rays():
    target = np.array([3.0, 0.2, 1.4])
    rng = np.random.default_rng(1)
    origins, dirs = _rays(rng, target, 40, noise_m=0.01)
    # Eight outliers aimed 0.5-1.5 m away from the target.
    bad_origins, bad_dirs = _rays(rng, target, 8)
    bad_dirs += rng.uniform(0.5, 1.5, (8, 3)) * rng.choice([-1, 1], (8, 3))
    localizer = TargetLocalizer()
    all_origins = np.concatenate((origins[:20], bad_origins, origins[20:]))
    all_dirs = np.concatenate((dirs[:20], bad_dirs, dirs[20:]))
    for i, (o, d) in enumerate(zip(all_origins, all_dirs, strict=True)):
        localizer.add_ray(o, d, float(i))
    estimate, n_used = localizer.estimate()
    assert np.linalg.norm(estimate - target) < 0.01
    assert 36 <= n_used <= 40  # the outliers and at most a few tail inliers are discarded
    used_origins, _ = localizer.used_rays()
    assert not any(np.any(np.all(np.isclose(used_origins, b), axis=1)) for b in bad_origins)
    # A plain least-squares estimate with the outliers would be far off.
    from hapticnav.perception.target_localizer import nearest_point_to_rays

    unit = all_dirs / np.linalg.norm(all_dirs, axis=1, keepdims=True)
    assert np.linalg.norm(nearest_point_to_rays(all_origins, unit) - target) > 0.05
    # New rays refine: more good rays keep the estimate within 1 cm.
    more_origins, more_dirs = _rays(rng, target, 40, noise_m=0.01)
    for o, d in zip(more_origins, more_dirs, strict=True):
        localizer.add_ray(o, d, 100.0)
    refined, n_refined = localizer.estimate()
    assert n_refined > n_used and np.linalg.norm(refined - target) < 0.01
    assert localizer.residual_rms_m() < 0.02


def test_ranged_rays_place_a_target_approached_straight_on():
    """Rays of one direction (an approach straight at the target) cannot place it; with each
    ray's range (noisy, 2 %) the estimate is within 5 cm; with range_weight 0 (the paper's
    rays only) there is none."""
    target = np.array([4.0, -1.0, 1.2])
    rng = np.random.default_rng(3)
    start = np.array([-2.0, -1.6, 1.2])
    rays_only = TargetLocalizer(LocalizerParams(range_weight=0.0))
    ranged = TargetLocalizer()
    for i, f in enumerate(np.linspace(0.0, 0.5, 40)):
        origin = start + f * (target - start) + rng.normal(scale=0.003, size=3)
        direction = target - origin + rng.normal(scale=0.005, size=3)
        distance = float(np.linalg.norm(target - origin)) * (1 + rng.normal(scale=0.02))
        rays_only.add_ray(origin, direction, 0.1 * i)
        ranged.add_ray(origin, direction, 0.1 * i, range_m=distance)
    assert rays_only.estimate() == (None, 0)
    estimate, n_used = ranged.estimate()
    assert n_used >= 35 and np.linalg.norm(estimate - target) < 0.05
    assert np.all(np.isfinite(ranged.ranges()))


def test_ranged_rays_reject_a_wrong_range_and_mix_with_bearings():
    target = np.array([3.0, 0.2, 1.4])
    rng = np.random.default_rng(4)
    origins, dirs = _rays(rng, target, 30, noise_m=0.005)
    localizer = TargetLocalizer()
    for i, (o, d) in enumerate(zip(origins, dirs, strict=True)):
        true = float(np.linalg.norm(target - o))
        # every third ray a bearing only; one ray with a range 1 m too long
        r = None if i % 3 == 0 else (true + 1.0 if i == 10 else true)
        localizer.add_ray(o, d, float(i), range_m=r)
    estimate, _ = localizer.estimate()
    assert np.linalg.norm(estimate - target) < 0.01
    used, _ = localizer.used_rays()
    assert not np.any(np.all(np.isclose(used, origins[10]), axis=1))


def test_near_ranged_rays_outweigh_far_biased_ones_and_hovering_still_adds_rays():
    """Far detections have poor outlines (their ranges 10 % short here); the rays weigh as
    1 / r^2, so hovering near the target corrects the estimate. A ranged ray from the same viewpoint
    is buffered (it adds a range); a bearing-only one is not."""
    target = np.array([4.0, 1.0, 1.2])
    rng = np.random.default_rng(5)
    localizer = TargetLocalizer()
    far = target - [4.0, 0.3, 0.0]
    for i in range(20):
        origin = far + [0.01 * i, 0.0, 0.0]
        localizer.add_ray(
            origin, target - origin, 0.1 * i, range_m=0.9 * np.linalg.norm(target - origin)
        )
    biased, _ = localizer.estimate()
    assert np.linalg.norm(biased - target) > 0.3
    near = target - [1.0, 0.1, 0.0]
    for i in range(40):  # hovering 4 s at the search's 10 Hz: the same viewpoint
        direction = target - near + rng.normal(scale=0.002, size=3)
        assert localizer.add_ray(
            near, direction, 10 + 0.1 * i, range_m=1.0 * np.linalg.norm(target - near)
        )
    assert not localizer.add_ray(near, target - near, 11.0)  # bearing only: not buffered
    estimate, _ = localizer.estimate()
    assert np.linalg.norm(estimate - target) < 0.03


def test_plate_range_from_the_outline_of_a_known_size():
    from hapticnav.perception.camera_model import CameraIntrinsics, look_at
    from hapticnav.perception.target_localizer import plate_range_m

    intrinsics = CameraIntrinsics.from_fov(752, 480, 70.0)
    size = (0.8, 0.6)
    centre = np.array([4.0, 0.5, 1.2])
    # the plate faces -x (on a +x wall): its image's u runs along -y, v along -z
    right, down = np.array([0.0, -1.0, 0.0]), np.array([0.0, 0.0, -1.0])
    for camera in ([0.5, 0.0, 1.2], [1.0, -1.0, 1.0]):
        X_WC = look_at(np.array(camera), centre)
        w, h = size[0] / 2, size[1] / 2
        corners_W = [centre - w * right - h * down, centre + w * right - h * down]
        corners_W += [centre + w * right + h * down, centre - w * right + h * down]
        X_CW = np.linalg.inv(X_WC)
        p_C = np.array([X_CW[:3, :3] @ p + X_CW[:3, 3] for p in corners_W])
        uv = intrinsics.project(p_C)
        truth = float(np.linalg.norm(centre - np.array(camera)))
        assert abs(plate_range_m(uv, size, intrinsics.K) - truth) < 1e-6
        noisy = uv + np.random.default_rng(0).normal(scale=0.5, size=uv.shape)
        assert abs(plate_range_m(noisy, size, intrinsics.K) - truth) < 0.02 * truth


def test_an_outline_reaching_beyond_the_image_gives_no_range():
    """A plate seen so near that its outline reaches past the image (corners extrapolated
    from the visible part) gives no range, only the bearing; one inside the image, or past
    it by less than the slack, keeps its range."""
    from hapticnav.perception.camera_model import CameraIntrinsics
    from hapticnav.perception.target_localizer import OUTLINE_MAX_OUTSIDE_FRACTION, plate_range_m

    intrinsics = CameraIntrinsics.from_fov(752, 480, 70.0)
    size, image = (0.8, 0.6), (752, 480)
    centre = np.array([376.0, 240.0])
    for half_width, inside in ((200.0, True), (400.0, True), (500.0, False)):
        half = np.array([half_width, 0.75 * half_width])
        uv = centre + half * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]])
        unlimited = plate_range_m(uv, size, intrinsics.K)
        limited = plate_range_m(uv, size, intrinsics.K, image_size_px=image)
        assert np.isfinite(unlimited) and unlimited > 0
        beyond = max(half_width - 376.0, 0.75 * half_width - 240.0)
        assert inside == (beyond <= OUTLINE_MAX_OUTSIDE_FRACTION * 752)
        assert (limited == unlimited) if inside else np.isnan(limited)


def test_localizer_bad_inputs():
    localizer = TargetLocalizer()
    with pytest.raises(ValueError, match="dir_W"):
        localizer.add_ray(np.zeros(3), np.zeros(3), 0.0)
    with pytest.raises(ValueError, match="origin_W"):
        localizer.add_ray([np.nan, 0, 0], [1, 0, 0], 0.0)
    with pytest.raises(ValueError, match="min_rays"):
        LocalizerParams(min_rays=1).validate()
    with pytest.raises(ValueError, match="range_m"):
        localizer.add_ray([0, 0, 0], [1, 0, 0], 0.0, range_m=-1.0)
    with pytest.raises(ValueError, match="range_m"):
        localizer.add_ray([0, 0, 0], [1, 0, 0], 0.0, range_m=np.inf)
    with pytest.raises(Exception, match="range_weight"):
        LocalizerParams(range_weight=2.0).validate()


def test_detection_in_a_window_matches_the_full_frame(detector, logo):
    scene, _, centre, outline = _scene(logo)
    full = detector.detect(scene)
    # A window around the target (~1/3 of the image): the same detection, in full-image
    # pixels (the window's offset is added back).
    window = (230, 60, 580, 390)
    detection = detector.detect(scene, roi=window)
    assert detection is not None and detection.inliers > detector.threshold
    assert np.linalg.norm(detection.center_uv - centre) < 3.0
    assert np.linalg.norm(detection.center_uv - full.center_uv) < 3.0
    np.testing.assert_allclose(detection.corners_uv, outline, atol=20.0)
    u0, v0, u1, v1 = window
    assert np.all((detection.inlier_uv >= [u0, v0]) & (detection.inlier_uv < [u1, v1]))
    # The feature budget follows the window's area (the full-frame keypoint density), so
    # a window is not a way to find more keypoints on the target than the full frame has.
    assert detection.inliers < 1.6 * full.inliers
    # A window beside the target: nothing.
    assert detector.detect(scene, roi=(0, 0, 250, 480)) is None


def test_detection_window_bad_inputs(detector, logo):
    scene, *_ = _scene(logo)
    for roi, message in (
        ((0, 0, 800, 480), "inside"),
        ((-1, 0, 100, 100), "inside"),
        ((0, 0, 40, 480), "at least 64"),
        ((0, 0, 100), "4 integers"),
        ((0.5, 0, 100, 100), "4 integers"),
        ("abcd", "4 integers"),
    ):
        with pytest.raises(ValueError, match=rf"roi.*{message}"):
            detector.detect(scene, roi=roi)


def test_a_window_upsampled_finds_a_small_target_where_the_image_scale_does_not(detector, logo):
    """The logo warped to ~120 x 90 px (a far target): in a window at the image's scale few
    of its keypoints survive; the same window drawn at twice its size finds it with more
    inliers, its centre mapped back to full-image pixels within 2 px of the truth."""
    small = ((400, 200), (520, 206), (517, 294), (398, 288))
    scene, _, centre, _ = _scene(logo, seed=7, destination=small)
    window = (340, 150, 580, 350)
    plain = detector.detect(scene, roi=window)
    upsampled = detector.detect(scene, roi=window, upsample=2)
    assert upsampled is not None
    assert upsampled.inliers > (0 if plain is None else plain.inliers)
    assert np.linalg.norm(upsampled.center_uv - centre) < 2.0
    u0, v0, u1, v1 = window
    assert np.all((upsampled.inlier_uv >= [u0, v0]) & (upsampled.inlier_uv < [u1, v1]))
    # A window of the same size beside the target, upsampled: nothing (no chance detection
    # from the larger budget).
    assert detector.detect(scene, roi=(40, 150, 280, 350), upsample=2) is None
    for bad in (3, 0):
        with pytest.raises(ValueError, match="upsample"):
            detector.detect(scene, roi=window, upsample=bad)
    with pytest.raises(ValueError, match="upsample"):
        detector.detect(scene, upsample=2)
    with pytest.raises(Exception, match="window_upsample_below_px"):
        TargetParams(window_upsample_below_px=-1.0).validate()
