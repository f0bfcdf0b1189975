"""The health monitors' logic on hand-made inputs: each failure is named after its tolerance,
and a condition shorter than its tolerance (a designed short fault) is no failure."""

import math

import numpy as np
import pytest

from hapticnav.health.checks import (
    VO_LOST,
    CameraCheck,
    DivergenceCheck,
    EkfCheck,
    VisualOdometryCheck,
)
from hapticnav.health.params import HealthParams

RATE_HZ = 20.0
POSE0 = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])


def _textured(seed=0):
    return np.random.default_rng(seed).integers(0, 255, size=(48, 64, 4), dtype=np.uint8)


def _feed(check, images, poses=None, t0=1.0):
    """Feeds images at 20 Hz from t0; returns (time, cause) of the first cause, else None."""
    for i, image in enumerate(images):
        t = t0 + i / RATE_HZ
        pose = POSE0 if poses is None else poses[i]
        cause = check.update(t, image, pose)
        if cause:
            return t, cause
    return None


def test_a_healthy_camera_passes():
    images = [_textured(i) for i in range(100)]
    assert _feed(CameraCheck(HealthParams()), images) is None


def test_an_empty_image_fails_after_its_tolerance():
    p = HealthParams()
    empty = np.zeros((0, 0, 4), np.uint8)
    t, cause = _feed(CameraCheck(p), [_textured()] + [empty] * 40)
    assert "empty" in cause and "render failed" in cause
    assert t - (1.0 + 1 / RATE_HZ) == pytest.approx(p.camera_empty_s, abs=1.5 / RATE_HZ)


def test_a_failed_render_with_stray_pixels_counts_as_black():
    # What a blind render (RgbdSensorAsync, VTK on EGL) gives: black but for a few bright pixels.
    blind = np.zeros((480, 752, 4), np.uint8)
    blind[::97, ::89, :3] = 232
    t, cause = _feed(CameraCheck(HealthParams()), [blind] * 40)
    assert "black image" in cause
    assert t == pytest.approx(1.0 + HealthParams().camera_black_s, abs=1.5 / RATE_HZ)


def test_a_blackout_shorter_than_its_tolerance_is_survived():
    black = np.zeros((48, 64, 4), np.uint8)
    images = [_textured(i) for i in range(10)] + [black] * 15 + [_textured(i) for i in range(30)]
    assert _feed(CameraCheck(HealthParams()), images) is None


def test_a_frozen_image_fails_only_while_the_vehicle_moves():
    frozen = [_textured()] * 60
    still = [POSE0] * 60
    assert _feed(CameraCheck(HealthParams()), frozen, still) is None  # a still scene
    moving = [POSE0 + np.r_[0, 0, 0, 0, 0.01 * i, 0, 0] for i in range(60)]
    t, cause = _feed(CameraCheck(HealthParams()), frozen, moving)
    assert "frozen" in cause


def test_a_plain_view_that_stays_the_same_while_the_vehicle_moves_is_not_frozen():
    # The default room's walls are untextured: 0.4 m from one, the camera's whole image is the
    # wall's one colour at every nearby pose (seen past the end of a run that detoured).
    moving = [POSE0 + np.r_[0, 0, 0, 0, 0.01 * i, 0, 0] for i in range(60)]
    wall = np.empty((48, 64, 4), np.uint8)
    wall[...] = (182, 170, 151, 255)
    assert _feed(CameraCheck(HealthParams()), [wall] * 60, moving) is None
    shaded = wall.copy()
    shaded[:, 32:, :3] += 2  # two levels of shading: still plain
    assert _feed(CameraCheck(HealthParams()), [shaded] * 60, moving) is None
    # The faintest structure (3 levels, a few pixels) is judged: the same image is frozen.
    marked = wall.copy()
    marked[8:16, 8:16, 0] += 3
    t, cause = _feed(CameraCheck(HealthParams()), [marked] * 60, moving)
    assert "frozen" in cause


def test_a_view_whose_sample_repeats_while_pixels_between_change_is_not_frozen():
    # Moving sideways past a far wall's and the floor's horizontal seams (the outdoor scenario),
    # only pixels between the sampled ones change from frame to frame.
    moving = [POSE0 + np.r_[0, 0, 0, 0, 0, 0.02 * i, 0] for i in range(60)]
    stripes = np.full((48, 64, 4), 120, np.uint8)
    stripes[::5, :, :3] = 90
    views = []
    for i in range(60):
        view = stripes.copy()
        view[3, 1 + i % 7, 0] += 1  # never on the sampled grid (every 8th row and column)
        views.append(view)
    assert _feed(CameraCheck(HealthParams()), views, moving) is None
    t, cause = _feed(CameraCheck(HealthParams()), [stripes] * 60, moving)
    assert "frozen" in cause


def test_a_late_image_fails():
    # A 2 Hz camera with a 12 ms delay shows images up to 0.512 s old when on time.
    check = CameraCheck(HealthParams(), frame_age_s=0.512)
    image = _textured()
    assert check.update(1.0, image, POSE0, image_time_s=0.95) is None
    assert check.update(1.5, image, POSE0, image_time_s=1.0) is None  # on time
    assert check.update(2.0, image, POSE0, image_time_s=1.0) is None  # within the tolerance
    cause = check.update(2.1, image, POSE0, image_time_s=1.0)
    assert "late" in cause and "1.000" in cause


def test_no_judgement_during_the_camera_start_up():
    empty = np.zeros((0, 0, 4), np.uint8)
    check = CameraCheck(HealthParams())
    assert all(check.update(i * 0.05, empty, POSE0) is None for i in range(10))


def test_visual_odometry_not_initialised_and_lost():
    p = HealthParams(vo_init_timeout_s=5.0, vo_lost_s=1.0)
    check = VisualOdometryCheck(p)
    assert check.update(4.9, 1.0, 0.0) is None
    assert "not initialised after 5.00 s" in check.update(5.0001, 1.0, 0.0)
    check = VisualOdometryCheck(p)
    causes = [check.update(t, float(VO_LOST), 1.0) for t in np.arange(2.0, 3.5, 0.05)]
    first = next(i for i, c in enumerate(causes) if c)
    assert "lost for" in causes[first] and "never re-initialised" in causes[first]
    assert 2.0 + first * 0.05 == pytest.approx(3.0, abs=0.06)
    check = VisualOdometryCheck(p)
    causes = [check.update(t, float(VO_LOST), 3.0) for t in np.arange(2.0, 3.5, 0.05)]
    assert any(c and "re-initialised 2 times" in c for c in causes)
    # Lost, then tracking again within the tolerance: no failure.
    check = VisualOdometryCheck(p)
    for t in np.arange(2.0, 2.8, 0.05):
        assert check.update(t, float(VO_LOST), 1.0) is None
    assert check.update(2.8, 4.0, 1.0) is None
    assert check.update(3.5, float(VO_LOST), 1.0) is None


def test_ekf_covariance_blow_up_and_innovation_blow_up():
    p = HealthParams()
    sigma = np.full(15, 0.01)
    check = EkfCheck(p)
    assert check.update(1.0, sigma, 10, 0, 1.0) is None
    big = sigma.copy()
    big[0:3] = 0.4  # |(0.4, 0.4, 0.4)| = 0.69 m
    assert "covariance blow-up" in check.update(1.1, big, 10, 0, 1.0)
    nan = sigma.copy()
    nan[4] = math.nan
    assert "non-finite covariance" in EkfCheck(p).update(1.0, nan, 10, 0, 1.0)
    # Every pose rejected for longer than the tolerance.
    check = EkfCheck(p)
    assert check.update(1.0, sigma, 10, 0, 1.0) is None
    assert check.update(2.0, sigma, 10, 50, 900.0) is None
    cause = check.update(3.1, sigma, 10, 100, 900.0)
    assert "100 poses rejected" in cause and "innovation" in cause
    # No pose at all (a dropout) is not an innovation failure.
    check = EkfCheck(p)
    assert check.update(1.0, sigma, 10, 0, 1.0) is None
    assert check.update(9.0, sigma, 10, 0, 1.0) is None


def test_divergence_outside_the_room_tracking_and_non_finite():
    p = HealthParams()
    check = DivergenceCheck(p, [9.0, 7.0, 3.0], "virtual slave")
    x = np.zeros(13)
    x[0] = 1.0
    x[4:7] = [0.0, 0.0, 1.0]
    assert check.update(1.0, x, np.array([0.1, 0.0, 1.0]), {}) is None
    cause = check.update(1.0, x, np.array([0.0, 0.0, -30.0]), {})
    assert "virtual slave" in cause and "outside the room" in cause
    far = x.copy()
    far[4] = 5.2  # the wall is at 4.5 m, the margin 0.5 m
    assert "vehicle" in check.update(1.0, far, far[4:7], {})
    cause = check.update(1.0, x, np.array([2.5, 0.0, 1.0]), {})
    assert "tracking error 2.500 m" in cause
    bad = x.copy()
    bad[10] = math.inf
    assert "vehicle state not finite" in check.update(1.0, bad, x[4:7], {})
    assert "tank energy not finite" in check.update(
        1.0, x, x[4:7], {"tank energy": np.array([math.nan])}
    )


def test_a_black_image_is_not_also_frozen():
    black = np.zeros((48, 64, 4), np.uint8)
    moving = [POSE0 + np.r_[0, 0, 0, 0, 0.01 * i, 0, 0] for i in range(60)]
    p = HealthParams(camera_black_s=10.0)  # only the freeze could fire
    assert _feed(CameraCheck(p), [black] * 60, moving) is None


def test_visual_odometry_scale_drift_is_named_after_its_tolerance_on_observations_only():
    """A scale beyond 1 +- vo_scale_drift on every observation for longer than
    vo_scale_drift_s is named; unobserved samples (scale < 0: no motion to show it) neither
    start nor end the count; a drift shorter than the tolerance, or within the bound, is none."""
    p = HealthParams()
    drifted, unobserved, metric = (1.2, 0.03), (-1.0, 0.005), (1.05, 0.03)
    check = VisualOdometryCheck(p)
    times = np.arange(2.0, 4.0, 0.05)
    causes = [check.update(t, 3.0, 1.0, drifted if i % 3 else unobserved)
              for i, t in enumerate(times)]  # fmt: skip
    first = next(i for i, c in enumerate(causes) if c)
    assert times[first] == pytest.approx(3.05, abs=0.06)
    assert "scale drift" in causes[first] and "1.200 x the IMU's" in causes[first]
    assert "allowed 1 +- 0.125" in causes[first]
    check = VisualOdometryCheck(p)
    for t in np.arange(2.0, 2.9, 0.05):  # 0.9 s of drift, then metric again
        assert check.update(t, 3.0, 1.0, drifted) is None
    assert check.update(2.9, 3.0, 1.0, metric) is None
    assert all(check.update(t, 3.0, 1.0, metric) is None for t in np.arange(3.0, 6.0, 0.05))
    assert check.update(6.0, 3.0, 1.0, None) is None  # no estimate (no IMU): nothing judged
    # A few drifted poses either side of a hover (unobserved for longer than half the
    # tolerance) are two short drifts, not one long one.
    check = VisualOdometryCheck(p)
    hover = [(t, unobserved) for t in np.arange(29.3, 30.44, 0.05)]
    poses = [(29.24, drifted), (29.28, drifted), *hover, (30.44, drifted), (30.48, drifted)]
    assert all(check.update(t, 3.0, 1.0, scale) is None for t, scale in poses)
