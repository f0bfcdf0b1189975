"""The monocular VO on synthetic rendered sequences with known camera poses.

Scene: textured planes at different depths (a wall 3.5 m ahead, a panel 2 m ahead on the
left, the floor 0.4 m below the camera), rendered exactly by homographies
(``hapticnav.perception.synthetic``) at 376 x 240 px (half the paper's resolution). The
camera starts at rest (static frames), rises 0.3 m (the initialisation), then moves sideways
and back. The prior handed to the VO is the true pose
corrupted as an EKF's IMU-propagated prediction would be (a few cm, a few tenths of a degree).

Documented bound: after initialisation every pose is within 3 cm and 0.5 deg of the truth
(the scale comes from the prior's displacement over the 0.25 m initialisation baseline, itself
2 % off here, and the camera goes up to 0.6 m from the first keyframe; the first keyframe's
attitude is the prior's, 0.35 deg off, and the map inherits it).
"""

import math

import numpy as np
import pytest

import hapticnav.odometry.vo as vo_module
from hapticnav.common.rotation import rotation_angle_rad, rotation_exp
from hapticnav.odometry.params import VisualOdometryParams
from hapticnav.odometry.vo import RELOCALISE_FRAMES, MonocularVO
from hapticnav.perception.camera_model import CameraIntrinsics, look_at
from hapticnav.perception.synthetic import TexturedPlane, random_texture, render_planes, wall_plane

INTRINSICS = CameraIntrinsics.from_fov(376, 240)
POSITION_BOUND_M = 0.03
ANGLE_BOUND_RAD = math.radians(0.5)
#: A static frame's claim: here most corners lie on the far wall, whose image a 2 cm climb
#: barely moves once a rotation is fitted (median residual 0.18 px < 0.25 px), so up to ~2 cm
#: of motion can still read as static (in the Drake room, with the floor a few dm away, 4 mm).
STATIC_BOUND_M = 0.025
#: The camera's start position (0.4 m above the floor, as a vehicle's camera on the ground).
P0 = np.array([0.0, 0.0, 0.4])


@pytest.fixture(scope="module")
def planes():
    wall = wall_plane(x_m=3.5, y_range_m=(-3.0, 3.0), z_range_m=(0.0, 3.0), seed=3, block_px=6)
    panel = TexturedPlane(
        texture=random_texture(200, 160, seed=5, block_px=5),
        origin_W=np.array([2.0, 1.2, 1.0]),
        axis_u_W=np.array([0.0, -1.0, 0.0]),
        axis_v_W=np.array([0.0, 0.0, -1.0]),
        pixel_size_m=0.005,
    )
    # The floor (z = 0) from x = 0.4 m to the wall: near texture, as in the room.
    floor = TexturedPlane(
        texture=random_texture(310, 600, seed=9, block_px=4),
        origin_W=np.array([3.5, 3.0, 0.0]),
        axis_u_W=np.array([0.0, -1.0, 0.0]),
        axis_v_W=np.array([-1.0, 0.0, 0.0]),
        pixel_size_m=0.01,
    )
    return [wall, panel, floor]


def camera_pose(p):
    return look_at(p, np.asarray(p) + [1.0, 0.0, 0.0])


def trajectory(n_static=6, n_rise=30, n_side=45):
    """Camera positions: static, rise by 0.3 m, then a sideways arc and back."""
    poses = [P0] * n_static
    for k in range(1, n_rise + 1):
        poses.append(P0 + [0, 0, 0.3 * k / n_rise])
    top = poses[-1]
    for k in range(1, n_side + 1):
        a = 2 * math.pi * k / n_side
        poses.append(top + [0.15 * (1 - math.cos(a)), 0.4 * math.sin(a), 0.1 * math.sin(a)])
    return [camera_pose(p) for p in poses]


def prior_of(X_true, k, rng):
    """An EKF-like prediction: the truth scaled by 2 % about the start plus a small rotation,
    0.35 deg, that drifts by 0.15 deg over the 80 frames (the gyro carries the filter's
    attitude between two poses: its error is not white but an offset that drifts)."""
    X = X_true.copy()
    X[:3, 3] = P0 + 1.02 * (X_true[:3, 3] - P0) + rng.normal(0, 0.002, 3)
    rng.normal(0, 1.0, 3)  # (the draws of the other tests' priors stay the same)
    error = math.radians(0.2) * np.array([1.0, 1.0, 0.8]) + math.radians(0.1) * k / 80 * np.array(
        [1.0, -1.0, 0.5]
    )
    X[:3, :3] = X_true[:3, :3] @ rotation_exp(error)
    return X


def test_vo_poses_match_the_known_poses_within_the_bound(planes):
    rng = np.random.default_rng(0)
    vo = MonocularVO(INTRINSICS, VisualOdometryParams(max_corners=300, corner_min_distance_px=8))
    statuses = []
    errors = []
    for k, X in enumerate(trajectory()):
        gray, _ = render_planes(planes, INTRINSICS, X, background=90)
        r = vo.process(k / 30.0, gray, prior_of(X, k, rng))
        statuses.append(r.status)
        if r.status in ("initialised", "tracking"):
            errors.append(
                (
                    np.linalg.norm(r.X_WC[:3, 3] - X[:3, 3]),
                    rotation_angle_rad(r.X_WC[:3, :3], X[:3, :3]),
                )
            )
        if r.status == "static":
            # The first keyframe's position; the camera really is there (within the bound: a
            # translation too small to be told from a rotation may still count as static).
            assert np.allclose(r.X_WC[:3, 3], vo.init_keyframe.X_WC[:3, 3])
            assert np.linalg.norm(X[:3, 3] - r.X_WC[:3, 3]) < STATIC_BOUND_M
            # The first keyframe's attitude is the prior's (0.35 deg off) and the fitted
            # rotation absorbs the unseen climb (0.3 deg).
            assert rotation_angle_rad(r.X_WC[:3, :3], X[:3, :3]) < math.radians(0.8)
    assert statuses[:6] == ["static"] * 6
    assert "initialised" in statuses and statuses[-1] == "tracking"
    assert vo.n_initialisations == 1 and vo.n_lost == 0
    assert vo.n_keyframes >= 3  # new keyframes (and points) were added on the way
    errors = np.array(errors)
    assert len(errors) > 40
    assert errors[:, 0].max() < POSITION_BOUND_M, errors[:, 0].max()
    assert errors[:, 1].max() < ANGLE_BOUND_RAD, np.degrees(errors[:, 1].max())


def test_a_rotating_but_not_translating_camera_is_static_with_the_rotation(planes):
    """A vehicle rocking on the floor: the camera rotates by up to 0.5 deg, never translates."""
    rng = np.random.default_rng(4)
    vo = MonocularVO(INTRINSICS, VisualOdometryParams(max_corners=300, corner_min_distance_px=8))
    X0 = camera_pose(P0)
    for k in range(20):
        X = X0.copy()
        X[:3, :3] = X0[:3, :3] @ rotation_exp(
            min(k, 1) * math.radians(0.5) * np.array([math.sin(k), 0.3, math.cos(k)]) / 1.1
        )
        gray, _ = render_planes(planes, INTRINSICS, X, background=90)
        r = vo.process(k / 30.0, gray, prior_of(X, k, rng))
        assert r.status == "static"
        assert np.allclose(r.X_WC[:3, 3], vo.init_keyframe.X_WC[:3, 3])
        # The rotation relative to the first keyframe is the true one (the first keyframe's
        # own attitude is the prior's).
        R_rel = vo.init_keyframe.X_WC[:3, :3].T @ r.X_WC[:3, :3]
        assert rotation_angle_rad(R_rel, X0[:3, :3].T @ X[:3, :3]) < math.radians(0.02)


def test_a_camera_the_imu_says_is_moving_is_never_claimed_static(planes):
    """A slow climb the image cannot tell from rocking (1 mm a frame towards a far wall) is
    static without a velocity, and not static with the EKF's velocity of it: a claim of rest
    during a take-off would teach the EKF the climb's acceleration as an accelerometer bias."""
    rng = np.random.default_rng(6)
    statuses = {}
    for v in (None, np.array([0.0, 0.0, 0.03])):
        vo = MonocularVO(
            INTRINSICS, VisualOdometryParams(max_corners=300, corner_min_distance_px=8)
        )
        out = []
        for k in range(8):
            X = camera_pose(P0 + [0.0, 0.0, 0.001 * k])
            gray, _ = render_planes(planes, INTRINSICS, X, background=90)
            out.append(vo.process(k / 30.0, gray, prior_of(X, k, rng), v).status)
        statuses[v is None] = out
    assert statuses[True] == ["static"] * 8
    # The first frame is the first keyframe (at the prior); no later frame is a static claim.
    assert statuses[False][0] == "static" and "static" not in statuses[False][1:]


def test_tracking_loss_is_reported_relocalised_and_reinitialised(planes, monkeypatch):
    rng = np.random.default_rng(1)
    vo = MonocularVO(INTRINSICS, VisualOdometryParams(max_corners=300, corner_min_distance_px=8))
    poses = trajectory(n_side=0)
    k = 0
    for X in poses:
        gray, _ = render_planes(planes, INTRINSICS, X, background=90)
        vo.process(k / 30.0, gray, prior_of(X, k, rng))
        k += 1
    assert vo.state == "tracking" and vo.n_initialisations == 1
    n_points = vo.n_landmarks
    X_top = poses[-1]
    blank = np.full((INTRINSICS.height, INTRINSICS.width), 90, np.uint8)

    # 1. The camera is covered for 3 frames: each reports the loss (no pose), counted once;
    # the map is kept, and the next image relocalises against it (no re-initialisation).
    for _ in range(3):
        r = vo.process(k / 30.0, blank, prior_of(X_top, k, rng))
        k += 1
        assert r.status == "lost" and r.X_WC is None
    assert vo.n_lost == 1 and vo.n_landmarks == n_points
    gray, _ = render_planes(planes, INTRINSICS, X_top, background=90)
    r = vo.process(k / 30.0, gray, prior_of(X_top, k, rng))
    k += 1
    assert r.status == "relocalised" and vo.n_relocalised == 1
    assert np.linalg.norm(r.X_WC[:3, 3] - X_top[:3, 3]) < POSITION_BOUND_M
    assert vo.n_initialisations == 1

    # 2. Covered for longer than RELOCALISE_FRAMES: a new initialisation starts, but the map
    # is kept (no reset) and searched at the prior each frame: the first image relocalises on
    # it, with no second initialisation.
    for _ in range(RELOCALISE_FRAMES + 5):
        r = vo.process(k / 30.0, blank, prior_of(X_top, k, rng))
        k += 1
        assert r.status == "lost" and r.X_WC is None
    assert vo.n_lost == 2 and vo.n_landmarks >= n_points
    gray, _ = render_planes(planes, INTRINSICS, X_top, background=90)
    r = vo.process(k / 30.0, gray, prior_of(X_top, k, rng))
    k += 1
    assert r.status == "relocalised" and vo.n_relocalised == 2
    assert np.linalg.norm(r.X_WC[:3, 3] - X_top[:3, 3]) < POSITION_BOUND_M
    assert vo.n_initialisations == 1

    # 3. Elsewhere (no map point in view) it re-initialises beside the kept map: the new
    # points join it (n_landmarks grows, the old ones stay).
    n_points = vo.n_landmarks
    vo.points[:] += [0.0, 0.0, 50.0]  # the map out of sight
    # (The image is still the one the last pose saw, and plane tracking would pose it on the
    # moved points' plane, the same wall: off here, this checks the re-initialisation.)
    monkeypatch.setattr(vo_module, "PLANE_TRACKING", False)
    statuses = []
    for j in range(RELOCALISE_FRAMES + 45):
        p = X_top[:3, 3] + [0, 0.3 * min(max(j - RELOCALISE_FRAMES, 0), 30) / 30.0, 0]
        X = camera_pose(p)
        gray, _ = render_planes(planes, INTRINSICS, X, background=90)
        statuses.append(vo.process(k / 30.0, gray, prior_of(X, k, rng)).status)
        k += 1
    assert "initialised" in statuses and vo.n_initialisations == 2
    assert statuses[-1] == "tracking" and vo.n_landmarks > n_points


def test_old_landmarks_are_tracked_again_after_a_lateral_leg_and_back(planes):
    """Map tracking: a 1.5 m sideways leg takes many of the first keyframe's points out of
    view; back at the start they are found again (searched from the keyframes that saw them),
    and the pose error stays within the bound."""
    rng = np.random.default_rng(2)
    vo = MonocularVO(INTRINSICS, VisualOdometryParams(max_corners=300, corner_min_distance_px=8))
    top = P0 + [0, 0, 0.3]
    positions = [P0] * 6 + [P0 + [0, 0, 0.3 * k / 30] for k in range(1, 31)]
    positions += [top + [0, -1.5 * k / 30, 0] for k in range(1, 31)]
    positions += [top + [0, -1.5 * (1 - k / 30), 0] for k in range(1, 31)]
    errors = []
    for k, p in enumerate(positions):
        X = camera_pose(p)
        gray, _ = render_planes(planes, INTRINSICS, X, background=90)
        r = vo.process(k / 30.0, gray, prior_of(X, k, rng))
        if r.status in ("initialised", "tracking"):
            errors.append(np.linalg.norm(r.X_WC[:3, 3] - X[:3, 3]))
        if k == 36 + 29:  # the far end of the leg
            away = set(r.inlier_ids[vo.anchor_kf[r.inlier_ids] == 0].tolist())
    assert vo.n_lost == 0 and vo.n_initialisations == 1
    back = set(r.inlier_ids[vo.anchor_kf[r.inlier_ids] == 0].tolist())
    # Back at the start, the first keyframe's points that had left the view (or the tracks)
    # are measured again: many of them, beside those that stayed in view all along.
    retracked = back - away
    assert len(retracked) > 50, (len(back), len(away), len(retracked))
    # The map's scale is the prior's (2 % long): 3 cm at the far end of the 1.5 m leg, plus
    # the drift along the leg, which vision alone cannot see here (the VO's geometry and the
    # true one fit the pixels alike, within 6 % of the cost): 7 cm with the bundle adjustment,
    # 4 cm without; back at the start the old points bring the error down.
    assert max(errors) < 0.08, max(errors)
    assert errors[-1] < 0.015, errors[-1]


def test_vo_rejects_bad_input():
    vo = MonocularVO(INTRINSICS)
    with pytest.raises(ValueError, match="gray must be uint8"):
        vo.process(0.0, np.zeros((10, 10), np.uint8), np.eye(4))
    with pytest.raises(ValueError, match="X_WC_prior"):
        vo.process(0.0, np.zeros((240, 376), np.uint8), np.full((4, 4), np.nan))
    with pytest.raises(ValueError, match="v_WC_prior"):
        vo.process(0.0, np.zeros((240, 376), np.uint8), np.eye(4), [0.0, math.nan, 0.0])


def test_candidate_points_map_a_turn_where_keyframe_matching_fails(monkeypatch):
    """New map points from candidates (corners followed frame to frame, triangulated at a
    later keyframe) where the two-view match of a new keyframe finds nothing (as on a near
    curved surface seen from keyframes 0.2 m apart): the camera turns 75 deg to the left
    while moving 1.2 m sideways, so that no point of the first view stays in sight; the VO
    keeps tracking on the points the candidates add, its poses within the bound and those
    points on the walls."""
    from hapticnav.perception.matching import MatchResult

    monkeypatch.setattr(vo_module, "match_keyframes", lambda *a, **k: MatchResult())
    front = wall_plane(x_m=3.5, y_range_m=(-3.0, 4.0), z_range_m=(0.0, 3.0), seed=3, block_px=6)
    side = TexturedPlane(
        texture=random_texture(450, 300, seed=7, block_px=6),
        origin_W=np.array([-1.0, 4.0, 3.0]),
        axis_u_W=np.array([1.0, 0.0, 0.0]),
        axis_v_W=np.array([0.0, 0.0, -1.0]),
        pixel_size_m=0.01,
    )
    planes = [front, side]
    rng = np.random.default_rng(3)
    vo = MonocularVO(INTRINSICS, VisualOdometryParams(max_corners=300, corner_min_distance_px=8))
    top = P0 + [0, 0, 0.3]
    poses = [camera_pose(P0)] * 6 + [camera_pose(P0 + [0, 0, 0.3 * k / 30]) for k in range(1, 31)]
    n_turn = 75
    for k in range(1, n_turn + 1):
        yaw = math.radians(75.0) * k / n_turn
        p = top + [0, 1.2 * k / n_turn, 0]
        poses.append(look_at(p, p + [math.cos(yaw), math.sin(yaw), 0.0]))
    errors = []
    for k, X in enumerate(poses):
        gray, _ = render_planes(planes, INTRINSICS, X, background=90)
        r = vo.process(k / 30.0, gray, prior_of(X, k, rng))
        if r.status in ("initialised", "tracking"):
            errors.append(np.linalg.norm(r.X_WC[:3, 3] - X[:3, 3]))
    assert vo.n_lost == 0 and vo.n_initialisations == 1 and r.status == "tracking"
    assert len(errors) > n_turn  # every frame of the turn (and of the climb's end) posed
    # At the end every tracked point is a candidate's (none of the first view is in sight).
    assert np.all(vo.anchor_kf[r.inlier_ids] >= 1) and len(r.inlier_ids) >= 40
    new = np.arange(vo.n_landmarks)[vo.anchor_kf >= 1]
    # The map's scale is the prior's (2 % long about the start, where the initialisation's
    # first keyframe is): its points are compared with the walls in that scale.
    points = P0 + (vo.points[new] - P0) / 1.02
    off_wall = np.minimum(np.abs(points[:, 0] - 3.5), np.abs(points[:, 1] - 4.0))
    # Two-view depths at 3-4 m with 2 deg or more of parallax, at half the paper's
    # resolution: a pixel is about 10 cm of depth at the least parallax.
    assert len(new) > 100
    assert np.median(off_wall) < 0.06, np.median(off_wall)
    assert np.percentile(off_wall, 90) < 0.2, np.percentile(off_wall, 90)
    assert max(errors) < 0.05, max(errors)


def test_a_pose_fits_std_matches_the_scatter_of_pnp_on_noisy_pixels():
    """:func:`pose_fit_sigmas` is the covariance of the fit: the largest-axis std of the
    camera centres PnP recovers from pixels with a 1 px noise, and it grows as the points
    become few or bunched (a plain wall's few corners) rather than many and spread."""
    import cv2

    from hapticnav.odometry.vo import pose_fit_sigmas

    rng = np.random.default_rng(4)
    X_WC = camera_pose(P0)

    def points(n, spread):
        depth = rng.uniform(2.0, 4.0, n)
        return np.column_stack(
            (
                depth,
                rng.uniform(-spread, spread, n) * depth,
                rng.uniform(-spread, spread, n) * depth,
            )
        )

    spread_pts, bunched_pts = points(120, 0.6), points(15, 0.12)
    sigmas = {}
    for name, pts in (("spread", spread_pts), ("bunched", bunched_pts)):
        p_C = (pts - X_WC[:3, 3]) @ X_WC[:3, :3]
        uv = INTRINSICS.project(p_C)
        X_CW = np.linalg.inv(X_WC)
        rvec0, _ = cv2.Rodrigues(X_CW[:3, :3])
        centres = []
        for _ in range(300):
            noisy = uv + rng.normal(0.0, 1.0, uv.shape)
            ok, rvec, tvec = cv2.solvePnP(
                pts, noisy, INTRINSICS.K, None, rvec0.copy(), X_CW[:3, 3:].copy(), True
            )
            assert ok
            R, _ = cv2.Rodrigues(rvec)
            centres.append(-R.T @ tvec.reshape(3))
        scatter = math.sqrt(np.linalg.eigvalsh(np.cov(np.array(centres).T))[-1])
        sigma_p, _ = pose_fit_sigmas(X_WC, pts, INTRINSICS, 1.0)
        assert 0.8 < sigma_p / scatter < 1.25, (name, sigma_p, scatter)
        sigmas[name] = sigma_p
    assert sigmas["bunched"] > 4 * sigmas["spread"], sigmas
    # An attitude prior only adds information.
    with_prior, _ = pose_fit_sigmas(X_WC, bunched_pts, INTRINSICS, 1.0, math.radians(0.3))
    assert with_prior <= sigmas["bunched"]
    assert pose_fit_sigmas(X_WC, bunched_pts[:2], INTRINSICS, 1.0) == (math.inf, math.inf)


def test_a_poses_reported_stds_are_its_fits_above_the_fixed_floor():
    from hapticnav.odometry.vo import VoFrameResult

    params = VisualOdometryParams()
    floor = (params.position_sigma_m, math.radians(params.attitude_sigma_deg))
    tight = VoFrameResult(0.0, "tracking", X_WC=np.eye(4), fit_position_sigma_m=0.002)
    assert tight.measurement_sigmas(params) == pytest.approx(floor)
    loose_th = 2.0 * floor[1]
    loose = VoFrameResult(
        0.0, "tracking", X_WC=np.eye(4), fit_position_sigma_m=0.04, fit_attitude_sigma_rad=loose_th
    )
    assert loose.measurement_sigmas(params) == pytest.approx((0.04, loose_th))
    static = VoFrameResult(0.0, "static", X_WC=np.eye(4), static=True)
    assert static.measurement_sigmas(params)[0] == params.static_position_sigma_m


def test_thin_tracking_keeps_posing_on_few_points_with_a_larger_std(planes, monkeypatch):
    """With only 14 map points left to track (no new ones: a plain wall), the VO keeps
    posing the camera (below ``min_inliers``, within the thin-tracking rule), each pose
    reported with its fit's larger std, which covers its error; where the rule is off
    (``THIN_MIN_INLIERS`` at ``min_inliers``) the same frames are lost (plane tracking off:
    it would pose the first few, test_plane_tracking.py)."""
    monkeypatch.setattr(vo_module, "PLANE_TRACKING", False)
    results = {}
    for thin in (True, False):
        if not thin:
            monkeypatch.setattr(vo_module, "THIN_MIN_INLIERS", 20)
        rng = np.random.default_rng(5)
        vo = MonocularVO(
            INTRINSICS, VisualOdometryParams(max_corners=300, corner_min_distance_px=8)
        )
        poses = trajectory(n_side=0)
        for k, X in enumerate(poses):
            gray, _ = render_planes(planes, INTRINSICS, X, background=90)
            r = vo.process(k / 30.0, gray, prior_of(X, k, rng))
        assert vo.state == "tracking"
        sigma_full = r.measurement_sigmas(vo.params)[0]
        # Keep 14 tracked points spread over the image; the rest of the map is culled and
        # no keyframe adds points.
        order = np.argsort(vo.track_uv[:, 0])
        keep = order[np.linspace(0, len(order) - 1, 14).astype(int)]
        vo.track_ids, vo.track_uv = vo.track_ids[keep], vo.track_uv[keep]
        culled = np.ones(vo.n_landmarks, bool)
        culled[vo.track_ids] = False
        vo.n_visible[culled], vo.n_found[culled] = 10**6, 0
        monkeypatch.setattr(vo, "_add_keyframe", lambda *a: 0)
        top = poses[-1][:3, 3]
        out = []
        for j in range(1, 16):
            X = camera_pose(top + [0.0, 0.1 * j / 15, 0.0])
            gray, _ = render_planes(planes, INTRINSICS, X, background=90)
            r = vo.process((len(poses) + j) / 30.0, gray, prior_of(X, len(poses) + j, rng))
            out.append((r, X))
        results[thin] = (out, sigma_full)
    out, sigma_full = results[True]
    assert all(r.status == "tracking" for r, _ in out)
    for r, X in out:
        assert r.n_inliers < 20
        # The error (the map's, 2-4 cm here: its scale is the prior's) is within the
        # reported std's reach, which grew from the full map's (1 cm) as the points thinned.
        error = np.linalg.norm(r.X_WC[:3, 3] - X[:3, 3])
        sigma = r.measurement_sigmas(vo.params)[0]
        assert error < min(2.5 * sigma, 0.05), (error, sigma)
        assert sigma > 2.0 * sigma_full, (sigma, sigma_full)
    assert all(r.status == "lost" for r, _ in results[False][0])


def test_a_map_points_depth_error_weighs_where_the_camera_sees_it_from_the_side():
    """:func:`point_information`: a point's depth error (along its keyframe's ray) does not
    move its pixel in a camera on that ray, and moves it by the projection of the error where
    the camera sees the ray from the side: the information there is the inverse of
    ``sigma^2 I + g g^T`` (checked by sampling), and a pose fitted to such points is the
    less certain (:func:`pose_fit_sigmas`)."""
    from hapticnav.odometry.vo import point_information, pose_fit_sigmas

    X_WC = camera_pose(P0)
    point = P0 + np.array([2.0, 0.3, -0.2])
    p_C = (point - X_WC[:3, 3]) @ X_WC[:3, :3]
    along = (point - P0) / np.linalg.norm(point - P0)
    info = point_information(p_C[None], X_WC[:3, :3], INTRINSICS.fx, INTRINSICS.fy, 1.0)
    on_ray = point_information(
        p_C[None], X_WC[:3, :3], INTRINSICS.fx, INTRINSICS.fy, 1.0, along[None], np.array([0.2])
    )
    assert np.allclose(info[0], np.eye(2)) and np.allclose(on_ray[0], np.eye(2), atol=1e-9)
    # Seen from a keyframe 0.5 m to the side: sample the depth error, project, compare.
    side = point - (P0 + [0.0, 0.5, 0.0])
    side /= np.linalg.norm(side)
    rng = np.random.default_rng(6)
    # (5 cm: where the projection is linear over the error)
    samples = point + rng.normal(0.0, 0.05, (20000, 1)) * side
    uv = INTRINSICS.project((samples - X_WC[:3, 3]) @ X_WC[:3, :3])
    cov = np.cov(uv.T) + np.eye(2)
    got = point_information(
        p_C[None], X_WC[:3, :3], INTRINSICS.fx, INTRINSICS.fy, 1.0, side[None], np.array([0.05])
    )[0]
    assert np.allclose(np.linalg.inv(got), cov, rtol=0.05, atol=0.05), (np.linalg.inv(got), cov)
    pts = P0 + np.column_stack(
        (rng.uniform(2, 4, 40), rng.uniform(-1.5, 1.5, 40), rng.uniform(-1, 1, 40))
    )
    rays = pts - (P0 + [0.0, 0.5, 0.0])
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    sure, _ = pose_fit_sigmas(X_WC, pts, INTRINSICS, 1.0)
    unsure, _ = pose_fit_sigmas(X_WC, pts, INTRINSICS, 1.0, 0.0, rays, np.full(40, 0.2))
    assert unsure > 2.0 * sure, (sure, unsure)


def test_a_rescale_keeps_every_reprojection_and_scales_every_distance():
    """``MonocularVO.rescale``: a similarity of the map and its cameras about a point."""
    from hapticnav.odometry.vo import _Kf

    rng = np.random.default_rng(4)
    vo = MonocularVO(INTRINSICS)
    vo.points = np.column_stack(
        (rng.uniform(2.0, 4.0, 60), rng.uniform(-1.0, 1.0, 60), rng.uniform(0.0, 2.0, 60))
    )
    centres = [P0, P0 + [0, 0, 0.25], P0 + [0.3, 0.4, 0.3]]
    vo.keyframes = [_Kf(0.0, None, camera_pose(c), fixed=k < 2) for k, c in enumerate(centres)]
    vo.prev_X_WC = camera_pose(P0 + [0.1, 0.2, 0.3])
    cameras = [kf.X_WC for kf in vo.keyframes] + [vo.prev_X_WC]
    before = [vo._project(X, vo.points)[0] for X in cameras]
    points = vo.points.copy()
    gauge = vo.gauge_position_W
    assert np.allclose(gauge, P0)  # the newest initialisation's first keyframe
    vo.rescale(1.0 / 0.9, gauge)
    after_cams = [kf.X_WC for kf in vo.keyframes] + [vo.prev_X_WC]
    for X0, X1, uv0 in zip(cameras, after_cams, before, strict=True):
        assert np.allclose(X1[:3, :3], X0[:3, :3])
        assert np.allclose(vo._project(X1, vo.points)[0], uv0, atol=1e-9)
    # Distances scale exactly: between points, from a camera, and the gauge stays.
    d0 = np.linalg.norm(points[:, None] - points[None], axis=2)
    d1 = np.linalg.norm(vo.points[:, None] - vo.points[None], axis=2)
    assert np.allclose(d1, d0 / 0.9)
    assert np.allclose(vo.keyframes[0].X_WC[:3, 3], P0)
    baseline = np.linalg.norm(vo.keyframes[1].X_WC[:3, 3] - vo.keyframes[0].X_WC[:3, 3])
    assert baseline == pytest.approx(0.25 / 0.9)
    with pytest.raises(ValueError, match="factor"):
        vo.rescale(0.0, gauge)
    with pytest.raises(ValueError, match="about_W"):
        vo.rescale(1.1, [0.0, math.nan, 0.0])


def test_a_map_rescaled_by_its_scale_error_poses_the_camera_metrically(planes):
    """The initialisation takes its scale from a prior 10 % short (an EKF that crept on the
    floor); once the map is rescaled by 1 / 0.9 about its gauge, the following poses are
    within 3 cm of the truth, where without the rescale they stay 7-10 % short of the distance
    from the start."""
    rng = np.random.default_rng(1)
    errors, ratios = {}, {}
    for rescale in (False, True):
        vo = MonocularVO(
            INTRINSICS, VisualOdometryParams(max_corners=300, corner_min_distance_px=8)
        )
        errs, ratio = [], []
        for k, X in enumerate(trajectory(n_side=30)):
            prior = X.copy()
            prior[:3, 3] = P0 + 0.9 * (X[:3, 3] - P0) + rng.normal(0, 0.002, 3)
            if vo.state == "tracking" and rescale and k == 40:
                vo.rescale(1.0 / 0.9, vo.gauge_position_W)
            if k >= 40:
                prior = X.copy()  # the EKF follows the metric poses
                prior[:3, 3] += rng.normal(0, 0.002, 3)
            r = vo.process(k / 30.0, render_planes(planes, INTRINSICS, X, background=90)[0], prior)
            if k > 40 and r.X_WC is not None:
                errs.append(np.linalg.norm(r.X_WC[:3, 3] - X[:3, 3]))
                d = X[:3, 3] - P0  # the displacement from the start, estimated over true
                ratio.append((r.X_WC[:3, 3] - P0) @ d / (d @ d))
        assert vo.n_initialisations == 1
        errors[rescale], ratios[rescale] = np.array(errs), np.median(ratio)
    assert len(errors[True]) > 20
    assert errors[True].max() < POSITION_BOUND_M, errors[True].max()
    # Unrescaled, the displacements stay short (0.93 here: the initialisation's own fit
    # leaves the map a little longer than the prior's 0.9); rescaled, every later
    # displacement is the rescale's factor longer.
    assert ratios[False] < 0.95, ratios
    assert ratios[True] / ratios[False] == pytest.approx(1.0 / 0.9, rel=0.02), ratios


@pytest.mark.parametrize("ransac_finite", [True, False])
def test_a_pnp_refinement_that_diverges_to_nan_is_not_taken(monkeypatch, ransac_finite):
    """OpenCV's LM refinement can return NaN on a degenerate inlier set: the pose is then
    RANSAC's (finite, near the truth), or none at all, never a non-finite one."""
    import cv2

    rng = np.random.default_rng(7)
    X_WC = camera_pose(P0)
    depth = rng.uniform(2.0, 4.0, 60)
    pts = np.column_stack(
        (depth, rng.uniform(-0.5, 0.5, 60) * depth, rng.uniform(-0.3, 0.3, 60) * depth)
    )
    uv = INTRINSICS.project((pts - X_WC[:3, 3]) @ X_WC[:3, :3])
    vo = MonocularVO(INTRINSICS)
    vo.points = pts
    nan = np.full((3, 1), np.nan)
    monkeypatch.setattr(cv2, "solvePnPRefineLM", lambda *args: (nan, nan))
    if not ransac_finite:
        ransac = cv2.solvePnPRansac
        monkeypatch.setattr(
            cv2,
            "solvePnPRansac",
            lambda *a, **k: (lambda r: (r[0], nan, nan, r[3]))(ransac(*a, **k)),
        )
    result = vo._pnp(np.arange(60), uv, X_WC)
    if not ransac_finite:
        assert result is None
        return
    X_found, mask, _ = result
    assert np.isfinite(X_found).all() and mask.sum() >= 50
    assert np.linalg.norm(X_found[:3, 3] - X_WC[:3, 3]) < 0.01


def _smooth_path(t):
    """Camera positions at times ``t`` (N,): at rest for 0.2 s, a 0.3 m rise over 1 s (a
    cosine profile: the IMU sees its acceleration), then a sideways weave."""
    t = np.asarray(t, float)
    p = np.tile(P0, (t.size, 1))
    rise = np.clip((t - 0.2) / 1.0, 0.0, 1.0)
    p[:, 2] += 0.3 * (1.0 - np.cos(math.pi * rise)) / 2.0
    w = np.clip(t - 1.2, 0.0, None)
    a = 2.0 * math.pi * w / 1.5
    ramp = np.clip(w / 0.3, 0.0, 1.0) ** 2
    p[:, 0] += 0.15 * (1.0 - np.cos(a)) * ramp
    p[:, 1] += 0.3 * np.sin(a) * ramp
    return p


def test_the_inertial_bundle_adjustment_estimates_the_keyframes_velocities(planes):
    """The keyframes keep the IMU's integral (metric) and the EKF's velocity, here 20 % short
    (a filter lagging behind the motion); the inertial bundle adjustment's chained keyframes
    come out with the velocities of the truth, within 3 cm/s (the EKF's were off by up to
    33 cm/s on the weave), and every pose within the bound."""
    rng = np.random.default_rng(1)
    params = VisualOdometryParams(
        max_corners=300, corner_min_distance_px=8, inertial_bundle_adjustment=True
    )
    vo = MonocularVO(INTRINSICS, params)
    errors, truth = [], {}
    for k in range(111):
        t = k / 30.0
        p = _smooth_path([t])[0]
        v = (_smooth_path([t + 1e-4])[0] - _smooth_path([t - 1e-4])[0]) / 2e-4
        truth[round(t, 6)] = v
        X = camera_pose(p)
        prior = X.copy()
        prior[:3, 3] += rng.normal(0, 0.002, 3)
        gray = render_planes(planes, INTRINSICS, X, background=90)[0]
        r = vo.process(t, gray, prior, 0.8 * v, np.r_[v, p - P0])
        if r.X_WC is not None and r.status != "static":
            errors.append(np.linalg.norm(r.X_WC[:3, 3] - p))
    assert vo.n_initialisations == 1 and max(errors) < POSITION_BOUND_M, max(errors)
    refined = [kf for kf in vo.keyframes if not np.array_equal(kf.v_W, kf.v_prior)]
    assert len(refined) >= 4
    v_error = [np.linalg.norm(kf.v_W - truth[round(kf.time_s, 6)]) for kf in refined]
    prior_error = [np.linalg.norm(kf.v_prior - truth[round(kf.time_s, 6)]) for kf in refined]
    assert max(v_error) < 0.03, v_error
    assert max(prior_error) > 0.2, prior_error


@pytest.mark.parametrize("gyro", [False, True])
def test_the_initialisations_depths_with_the_essential_matrixs_or_the_gyros_rotation(planes, gyro):
    """A 0.3 m climb in front of the wall 3.5 m away, the prior exact but for 2 mm of
    position noise: with the essential matrix's relative rotation (0.16 deg off here: a small
    pitch and the vertical baseline look alike on far points) the wall's points come out 3 %
    too far; with the gyro's (the prior's), within 1 % (``init_rotation``)."""
    rng = np.random.default_rng(2)
    params = VisualOdometryParams(
        max_corners=300,
        corner_min_distance_px=8,
        init_rotation="gyro" if gyro else "essential_matrix",
    )
    vo = MonocularVO(INTRINSICS, params)
    for k, p in enumerate([P0] * 6 + [P0 + [0, 0, 0.3 * k / 30] for k in range(1, 31)]):
        X = camera_pose(p)
        prior = X.copy()
        prior[:3, 3] += rng.normal(0, 0.002, 3)
        vo.process(k / 30.0, render_planes(planes, INTRINSICS, X, background=90)[0], prior)
    assert vo.n_initialisations == 1
    wall = vo.points[np.abs(vo.points[:, 0] - 3.5) < 0.4]
    assert len(wall) > 100
    depth_ratio = np.median(wall[:, 0]) / 3.5  # the camera is at x = 0
    if gyro:
        assert abs(depth_ratio - 1.0) < 0.01, depth_ratio
    else:
        assert depth_ratio > 1.02, depth_ratio
