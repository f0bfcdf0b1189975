"""Plane tracking (hapticnav.odometry.plane_tracking) and the VO's use of it: a camera posed
from the image of a flat picture where its map gives no pose (a forward approach to a
picture of a few flat shapes, as at the paper's target).

Scene: a picture of flat shapes (``random_logo``) on a wall 1.6 m ahead, rendered exactly by
homographies at 376 x 240 px; the VO initialises on a 0.3 m climb, then the camera flies
1.1 m towards the wall (to 0.5 m from it) and sideways, with the map's tracking disabled for
the approach. The prior is the truth corrupted as an EKF's prediction (a few mm, 0.2 deg).
"""

import math

import numpy as np
import pytest

import hapticnav.odometry.vo as vo_module
from hapticnav.odometry import plane_tracking
from hapticnav.odometry.params import VisualOdometryParams
from hapticnav.odometry.vo import MonocularVO
from hapticnav.perception.camera_model import CameraIntrinsics, look_at
from hapticnav.perception.synthetic import TexturedPlane, picture_plane, render_planes

INTRINSICS = CameraIntrinsics.from_fov(376, 240)
P0 = np.array([0.0, 0.0, 0.4])
WALL_X_M = 1.6


@pytest.fixture(scope="module")
def picture():
    return [picture_plane(WALL_X_M)]


def camera_pose(p):
    return look_at(p, np.asarray(p) + [1.0, 0.0, 0.0])


def prior_of(X_true, rng):
    """An EKF-like prediction: the truth with 2 mm of noise and a 0.2 deg rotation, the same
    at every frame (the gyro carries the filter's attitude between two poses: its error is an
    offset, not white)."""
    X = X_true.copy()
    X[:3, 3] = X_true[:3, 3] + rng.normal(0, 0.002, 3)
    rng.normal(0, 1.0, 3)  # (the draws of the other priors stay the same)
    X[:3, :3] = X_true[:3, :3] @ vo_module.rotation_exp(math.radians(0.2) * np.ones(3) / 3**0.5)
    return X


def test_the_plane_homography_carries_a_planes_pixels_between_two_cameras():
    """``plane_homography`` is the plane's image in one camera mapped into the other's:
    points of the plane projected in both agree to 1e-6 px; ``points_on_plane`` inverts the
    projection."""
    n_W = np.array([-0.9, 0.3, 0.1])
    n_W /= np.linalg.norm(n_W)
    d_W = -1.4
    X_a = camera_pose([0.0, 0.0, 1.0])
    X_b = camera_pose([0.4, -0.2, 1.1])
    rng = np.random.default_rng(0)
    pixels_a = rng.uniform([50, 40], [320, 200], size=(20, 2))
    points = plane_tracking.points_on_plane(INTRINSICS, X_a, pixels_a, n_W, d_W)
    assert np.allclose(points @ n_W, d_W)
    p_a = (points - X_a[:3, 3]) @ X_a[:3, :3]
    assert np.allclose(INTRINSICS.project(p_a), pixels_a, atol=1e-6)
    p_b = (points - X_b[:3, 3]) @ X_b[:3, :3]
    H = plane_tracking.plane_homography(INTRINSICS.K, X_a, X_b, n_W, d_W)
    assert np.allclose(plane_tracking.apply_homography(H, pixels_a), INTRINSICS.project(p_b))


def test_fit_plane_finds_the_plane_among_off_plane_points():
    rng = np.random.default_rng(1)
    n = np.array([1.0, 0.2, -0.1])
    n /= np.linalg.norm(n)
    u = np.cross(n, [0.0, 0.0, 1.0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    on = 2.0 * n + rng.uniform(-0.5, 0.5, (12, 1)) * u + rng.uniform(-0.5, 0.5, (12, 1)) * v
    on += rng.normal(0, 0.002, on.shape) * n
    off = on[:4] + rng.uniform(0.1, 0.3, (4, 1)) * n
    n_fit, d_fit, inliers, rms = plane_tracking.fit_plane(np.vstack([on, off]), 0.01)
    if n_fit @ n < 0:
        n_fit, d_fit = -n_fit, -d_fit
    assert inliers[:12].all() and not inliers[12:].any()
    assert math.degrees(math.acos(min(1.0, n_fit @ n))) < 1.0 and abs(d_fit - 2.0) < 0.005
    assert rms < 0.004


def _initialised_on_the_climb(scene, rng):
    """A VO initialised on a 0.3 m climb in front of ``scene`` (priors from ``rng``): the VO,
    the frames it saw and the last frame's result."""
    vo = MonocularVO(INTRINSICS, VisualOdometryParams(max_corners=300, corner_min_distance_px=8))
    poses = [camera_pose(P0)] * 6 + [camera_pose(P0 + [0, 0, 0.3 * k / 30]) for k in range(31)]
    result = None
    for k, X in enumerate(poses):
        gray, _ = render_planes(scene, INTRINSICS, X, background=90)
        result = vo.process(k / 30.0, gray, prior_of(X, rng))
    return vo, len(poses), result


def _approach(picture, monkeypatch, plane_on: bool, last_pose_points: int | None = None):
    """The VO initialised on the climb, then the approach with the map's tracking off:
    [(result, true pose)] of the approach's frames. ``last_pose_points``: the climb's last
    pose is taken as fitted to only this many points (a thin pose on the last corners)."""
    monkeypatch.setattr(vo_module, "PLANE_TRACKING", plane_on)
    rng = np.random.default_rng(3)
    vo, k, r = _initialised_on_the_climb(picture, rng)
    assert vo.state == "tracking" and r.status == "tracking"
    if last_pose_points is not None:
        gray, X, sigma, ids, uv = vo._last_posed
        vo._last_posed = (gray, X, sigma, ids[:last_pose_points], uv[:last_pose_points])
    # From here the map gives no pose (as in front of the paper's target, where too few of
    # its points are found): only plane tracking can pose the camera.
    monkeypatch.setattr(vo, "_locate", lambda *a, **kw: (None, 0))
    top = P0 + [0.0, 0.0, 0.3]  # where the climb ended
    out = []
    for j in range(1, 41):
        s = j / 40
        X = camera_pose(top + [1.1 * s, 0.15 * s, -0.05 * s])
        gray, _ = render_planes(picture, INTRINSICS, X, background=90)
        out.append((vo.process(k / 30.0, gray, prior_of(X, rng)), X))
        k += 1
    return vo, out


def test_plane_tracking_poses_a_forward_approach_the_map_cannot(picture, monkeypatch):
    """Over the 1.1 m approach to 0.5 m from the picture every frame is posed by plane
    tracking, within 3 cm of the truth (the plane is fitted to map points triangulated on
    the climb; the error grows with the distance flown times the plane's distance error),
    with its reported std covering the error; the frames are counted. Without plane
    tracking the same frames are lost."""
    vo, out = _approach(picture, monkeypatch, plane_on=True)
    assert all(r.status == "plane" for r, _ in out), [r.status for r, _ in out]
    assert vo.n_plane_frames == len(out) and vo.n_lost == 0
    errors = np.array([np.linalg.norm(r.X_WC[:3, 3] - X[:3, 3]) for r, X in out])
    sigmas = np.array([r.measurement_sigmas(vo.params)[0] for r, _ in out])
    assert errors.max() < 0.03, errors
    assert np.all(errors < 3.0 * sigmas), (errors, sigmas)
    angle = max(vo_module.rotation_angle_rad(r.X_WC[:3, :3], X[:3, :3]) for r, X in out)
    assert angle < math.radians(1.0)
    _, lost = _approach(picture, monkeypatch, plane_on=False)
    assert all(r.status == "lost" for r, _ in lost)


def test_plane_tracking_starts_from_an_earlier_frame_where_the_last_pose_had_too_few_points(
    picture, monkeypatch
):
    """Near a picture the map's poses thin out to a few corners before they end (the
    vision-only experiment's seed 2: 4 inliers, then none, 0.55 m from the target's wall):
    the last pose's points are too few for a plane, and an earlier frame's give it."""
    few = vo_module.PLANE_MIN_POINTS - 1
    vo, out = _approach(picture, monkeypatch, plane_on=True, last_pose_points=few)
    assert all(r.status == "plane" for r, _ in out), [r.status for r, _ in out]
    errors = np.array([np.linalg.norm(r.X_WC[:3, 3] - X[:3, 3]) for r, X in out])
    assert errors.max() < 0.03, errors
    # Without the earlier frames there is no reference: lost.
    monkeypatch.setattr(vo_module, "PLANE_REFERENCE_FRAMES", 0)
    vo, out = _approach(picture, monkeypatch, plane_on=True, last_pose_points=few)
    assert out[0][0].status == "lost"


def _sideways_past_a_panel(monkeypatch, block_check: bool):
    """The picture with a textured panel 0.6 m in front of it, on the image's left; after the
    climb the camera moves 0.3 m to the right with the map's tracking off: [(result, pose)]."""
    from hapticnav.perception.synthetic import random_texture

    scene = [
        picture_plane(WALL_X_M),
        TexturedPlane(
            texture=random_texture(120, 80, seed=7, block_px=5),
            origin_W=np.array([WALL_X_M - 0.6, 0.45, 0.9]),
            axis_u_W=np.array([0.0, -1.0, 0.0]),
            axis_v_W=np.array([0.0, 0.0, -1.0]),
            pixel_size_m=0.005,
        ),
    ]
    if not block_check:
        monkeypatch.setattr(plane_tracking, "block_correlations", lambda *a, **kw: np.ones((4, 4)))
    rng = np.random.default_rng(4)
    vo, k, _ = _initialised_on_the_climb(scene, rng)
    assert vo.state == "tracking"
    monkeypatch.setattr(vo, "_locate", lambda *a, **kw: (None, 0))
    top = P0 + [0.0, 0.0, 0.3]  # where the climb ended
    out = []
    for j in range(1, 31):
        X = camera_pose(top + [0.0, -0.3 * j / 30, 0.0])
        gray, _ = render_planes(scene, INTRINSICS, X, background=90)
        out.append((vo.process(k / 30.0, gray, prior_of(X, rng)), X))
        k += 1
    return vo, out


def test_plane_tracking_stops_where_parallax_shows_something_off_the_plane(monkeypatch):
    """Most map points lie on a textured panel 0.6 m in front of the picture: the plane is
    the panel's, and the picture behind, around it, is in the plane's region of the image
    (all of it but the neighbourhoods of the points off the plane). Moving sideways, the
    picture moves by parallax against the panel (2.6 px per cm at full resolution); every
    textured block must correlate after the alignment, so plane tracking stops within 10 cm
    (at 5 cm), its poses until then within 1.5 cm and 3 stds of the truth (0.7 cm at most).
    Without the block check it goes on for 13 frames, into errors of about 2 stds (2.4 cm,
    three times the checked tracking's largest)."""
    vo, out = _sideways_past_a_panel(monkeypatch, block_check=True)
    statuses = [r.status for r, _ in out]
    first_lost = statuses.index("lost")
    assert first_lost <= 10 and set(statuses[:first_lost]) == {"plane"}, statuses
    for r, X in out[:first_lost]:
        error = np.linalg.norm(r.X_WC[:3, 3] - X[:3, 3])
        assert error < min(0.015, 3.0 * r.measurement_sigmas(vo.params)[0]), error
    vo, unchecked = _sideways_past_a_panel(monkeypatch, block_check=False)
    posed = [(r, X) for r, X in unchecked if r.status == "plane"]
    assert len(posed) >= 12
    ratio = max(
        np.linalg.norm(r.X_WC[:3, 3] - X[:3, 3]) / r.measurement_sigmas(vo.params)[0]
        for r, X in posed
    )
    checked = max(np.linalg.norm(r.X_WC[:3, 3] - X[:3, 3]) for r, X in out[:first_lost])
    unchecked_error = max(np.linalg.norm(r.X_WC[:3, 3] - X[:3, 3]) for r, X in posed)
    assert ratio > 1.5, ratio
    assert unchecked_error > 2.0 * checked, (unchecked_error, checked)
