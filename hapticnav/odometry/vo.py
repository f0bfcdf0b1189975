"""PTAM-like monocular visual odometry (plain numpy/OpenCV, no Drake).

The paper's vehicle localises itself with PTAM (Klein & Murray, ISMAR 2007): a map of 3-D
points triangulated at keyframes, against which every frame is tracked. This is a compact
version of that idea with the perception package's building blocks:

- **Initialisation** (metric scale from the IMU). The first frame is keyframe 0, posed at the
  EKF's estimate (the known start pose at t = 0). Its Shi-Tomasi corners
  (:func:`hapticnav.perception.keyframes.detect_corners`) are tracked frame to frame by
  pyramidal LK with a forward-backward check. While their image motion stays below
  ``static_threshold_px`` (median) after the best pure rotation is taken out (Kabsch on the
  bearing vectors), the camera has not translated: keyframe 0's position with that rotation
  is the measurement ("static"; a vehicle rocking on the floor only rotates). Once the EKF's
  IMU-propagated position moved ``init_baseline_m`` from keyframe 0, the essential matrix
  (USAC MAGSAC++) and ``cv2.recoverPose`` give the inliers and the direction of the
  translation; with ``init_rotation`` "gyro" (the default) the relative rotation is the EKF's
  and the direction is solved again given it (:func:`translation_given_rotation`), with
  "essential_matrix" both are the essential matrix's; its length is the EKF's displacement
  (the metric scale). The tracked corners
  are triangulated (:func:`hapticnav.perception.triangulation.triangulate_rays`,
  :func:`~hapticnav.perception.triangulation.filter_points`) into the first map points.
- **Tracking the map** (PTAM, ORB-SLAM). Each frame, first the map points tracked in the
  previous frame are followed by LK, starting at their projection with the EKF's predicted
  pose, and give a first pose (PnP). Then the whole map is projected with that pose: every
  point that should be visible (in the image and in range, and seen by a keyframe from a
  similar distance and direction) is searched by LK from that keyframe's image and pixel,
  starting at its projection, and kept within a few pixels of it. The keyframes nearest in
  position and viewing direction are searched first. So a point created at any keyframe is
  measured again whenever the camera looks at it again, and a return to a mapped place re-uses
  the old points (no drift accumulates there). The pose is ``cv2.solvePnPRansac`` on all the
  measured points, refined by Levenberg-Marquardt on the inliers (``cv2.solvePnPRefineLM``).
  Points predicted visible often but rarely found are culled (ORB-SLAM).
- **Mapping**. A new keyframe is taken when the camera is ``keyframe_baseline_m`` from every
  keyframe (PTAM), or fewer than ``keyframe_min_tracked`` points, or fewer than
  :data:`KEYFRAME_TRACKED_FRACTION` of those the newest keyframe observed, are measured
  (ORB-SLAM). It records the points it observes; new corners (away from them) are matched
  into a partner keyframe with :func:`hapticnav.perception.matching.match_keyframes` (LK +
  USAC + the known-pose gate) and triangulated with the two VO poses. The points it observes
  are triangulated again from the keyframe that first saw them where the longer baseline
  widens their parallax (a more accurate depth). Where that
  match leaves fewer than ``keyframe_min_tracked`` points tracked (a near curved surface
  seen from keyframes apart: the patches no longer match), candidate points are triangulated
  too (VINS, SVO): each keyframe's corners away from the map are followed frame to frame by
  LK and triangulated from that keyframe once their rays pass the triangulation filter.
- **Static frames and the IMU**. A frame is claimed static only while the EKF's velocity is
  below ``static_max_speed_m_per_s``: a take-off the image cannot yet tell from rocking would
  otherwise teach the EKF the climb's acceleration as an accelerometer bias, and the metric
  scale taken from its displacement would be that much short.
- **The pose's uncertainty**. Each pose carries the standard deviations of its own fit
  (:func:`pose_fit_sigmas`: the PnP's covariance with :data:`FIT_PIXEL_SIGMA_PX` per point and
  the attitude prior), at least the fixed ``position_sigma_m`` / ``attitude_sigma_deg``
  (:meth:`VoFrameResult.measurement_sigmas`): a pose from few points, bunched in the image or
  far, goes to the EKF with a larger std and weighs less. While tracking, a pose from fewer
  than ``min_inliers`` but at least :data:`THIN_MIN_INLIERS` inliers is kept if that std is
  within :data:`THIN_MAX_SIGMA_M` (:func:`thin_pose_accepted`; near a plain wall the few
  corners carry the pose until new points are triangulated).
- **Plane tracking** (:mod:`hapticnav.odometry.plane_tracking`). Where the map gives no pose
  while tracking (close to a flat picture: a few magnified shapes, too few corners), the pose
  comes from the homography of the plane's region of the last posed frame into the current
  image (the plane fitted to the map points that frame's pose was fitted to, or an earlier
  frame's where they are too few; ECC alignment),
  with a std that grows with the distance moved from that frame; refused where anything in
  the region moves off the homography (parallax: not one plane). Status ``plane``, counted
  in :attr:`MonocularVO.n_plane_frames`; the map is searched meanwhile and taken up again.
- **Loss and relocalisation on the kept map**. Fewer than ``min_inliers`` PnP inliers (thin
  tracking aside), or a
  pose that jumps more than 0.5 m / 20 deg from the prediction, is a loss: the frame reports
  ``lost`` (no pose). The map is kept: each frame it is searched at the EKF's predicted pose
  (wider radius, all pyramid levels, more keyframes; a success reports ``relocalised``). After
  :data:`RELOCALISE_FRAMES` failed frames a new initialisation starts beside the kept map (its
  keyframes and points join it: all are in W, the scale from the EKF), while the search of
  the kept map goes on. Counted in :attr:`MonocularVO.n_lost`,
  :attr:`MonocularVO.n_relocalised` and :attr:`MonocularVO.n_initialisations`; never silent.

- **Local bundle adjustment** (PTAM's mapping thread, ORB-SLAM's local BA;
  :mod:`hapticnav.odometry.bundle_adjustment`). At each keyframe that adds points, the newest
  :data:`BA_WINDOW_KEYFRAMES` keyframes and the points they observe are refined jointly on
  their reprojection errors, the other keyframes that observe those points held fixed (the
  gauge), each free keyframe's rotation tied to the EKF's attitude when it was taken.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np

from hapticnav.common.rotation import rotation_angle_rad, rotation_exp, rotation_log
from hapticnav.odometry import plane_tracking
from hapticnav.odometry.bundle_adjustment import InertialChain, bundle_adjust
from hapticnav.odometry.params import VisualOdometryParams
from hapticnav.perception.camera_model import (
    CameraIntrinsics,
    invert_pose,
    pose_from_rotation_translation,
)
from hapticnav.perception.keyframes import Keyframe, detect_corners
from hapticnav.perception.matching import MatchParams, match_keyframes, predict_pixels
from hapticnav.perception.triangulation import (
    TriangulationFilter,
    filter_points,
    reprojection_error_px,
    triangulate_rays,
)

#: Numeric codes of :attr:`VoFrameResult.status` (the ``diagnostics`` output).
STATUS_CODES = {
    "uninitialised": 0,
    "static": 1,
    "initialising": 2,
    "initialised": 3,
    "tracking": 4,
    "lost": 5,
    "relocalised": 6,
    "plane": 7,
}
#: Largest jump from the predicted pose a tracked pose may make (else: lost), m and rad.
MAX_JUMP_M = 0.5
MAX_JUMP_RAD = math.radians(20.0)
#: The map search (each frame): keyframes searched (nearest in position and viewing
#: direction first), LK pyramid levels (from the pose of the tracks, good to a pixel or two),
#: the largest distance of a find from its projection, px, and the forward-backward threshold
#: as a multiple of ``fb_max_error_px`` (an older keyframe's patch is less alike).
SEARCH_KEYFRAMES = 8
SEARCH_LEVELS = 2
SEARCH_RADIUS_PX = 6.0
SEARCH_FB_FACTOR = 1.5
#: The tracked points are searched from their keyframes too (their pixel from the keyframe's
#: patch replaces the frame-to-frame track's).
SEARCH_TRACKED = True
#: Map points projecting within this of the image border are not searched, px.
SEARCH_MARGIN_PX = 8.0
#: A keyframe's distance score: metres plus this times its optical axis' angle to the
#: camera's, m/rad.
KEYFRAME_ANGLE_WEIGHT_M_PER_RAD = 1.0
#: A map point is searched from a keyframe that saw it from a distance within this factor of
#: the camera's and a direction within this angle (LK follows a translated patch only).
MAX_SCALE_CHANGE = 1.35
MAX_VIEW_CHANGE_RAD = math.radians(30.0)
#: Without a pose from the tracks (relocalising), the search radius (doubling over
#: RELOCALISE_FRAMES of loss, as the prior's error grows) and the keyframes searched.
RELOCALISE_RADIUS_PX = 30.0
RELOCALISE_KEYFRAMES = 12
#: Frames after a loss during which the VO only relocalises against its map; after them a
#: new initialisation starts beside the kept map (0.5 s at 30 Hz).
RELOCALISE_FRAMES = 15
#: Map points predicted visible this often but found in fewer than this fraction of those
#: frames are not searched any more (ORB-SLAM's culling of points that do not repeat).
CULL_MIN_VISIBLE = 10
CULL_FOUND_RATIO = 0.25
#: A new keyframe when fewer points than this fraction of those the newest keyframe observed
#: are tracked (ORB-SLAM's rule; PTAM's distance rule is ``keyframe_baseline_m``).
KEYFRAME_TRACKED_FRACTION = 0.6
#: The pose's final refinement: the std of a point's reprojection error (Huber beyond it),
#: px, the std of the EKF's attitude prediction, rad (0: no attitude prior), and the
#: Gauss-Newton iterations. The prediction is the filter's attitude carried by the gyro from
#: the last pose: its error is an offset that drifts slowly, not white noise, and it is smaller
#: than a pose's own (on the vision-only experiment the VO's attitudes scatter 0.3 deg RMS
#: about the filter's, which is the nearer to the truth). The same std weighs the rotation
#: prior of the bundle adjustment's keyframes (also the EKF's attitude at each keyframe).
REPROJECTION_SIGMA_PX = 1.0
PRIOR_ATTITUDE_SIGMA_RAD = math.radians(0.1)
PRIOR_ITERATIONS = 4
#: A pose's standard deviations (:func:`pose_fit_sigmas`) take this error per point, px: the
#: measured pixel's (LK, about a pixel) plus its map point's across its ray (triangulated from
#: tracked poses: a few pixels), beside its depth error (:meth:`MonocularVO._depth_sigmas`)
#: and the attitude prior's std. Without the depth term, about 1.5 mm with 150 points spread
#: over the image at 2-5 m (the fixed ``position_sigma_m`` floor, 1 cm, then applies); 5 cm
#: with 25 bunched at 3 m (a plain wall's few corners).
FIT_PIXEL_SIGMA_PX = 3.0
#: Thin tracking: while tracking (not relocalising), a pose from fewer than ``min_inliers``
#: but at least this many inliers is kept when its fit's position std is within
#: THIN_MAX_SIGMA_M (it goes to the EKF with that std): near a plain wall the map's few
#: corners carry the pose through until new points are triangulated, and at the paper's
#: target, 0.5 m away, its 4-15 corners in view hold it. PnP's minimum: with 4 or 5 points
#: RANSAC cannot outvote a wrong match; the EKF prediction's jump bound (MAX_JUMP_M) and the
#: EKF's innovation gate are then the checks.
THIN_MIN_INLIERS = 4
THIN_MAX_SIGMA_M = 0.05
#: Plane tracking (:mod:`hapticnav.odometry.plane_tracking`): where the map's points no
#: longer give a pose while tracking (a flat picture seen from close by: a few magnified
#: shapes, too few corners), the image is aligned by a homography with a reference frame (the
#: last one posed on the map) over the plane fitted to the map points that frame's pose was
#: fitted to, and the pose solved from it. The plane needs PLANE_MIN_POINTS points, and at
#: least PLANE_MIN_FRACTION of them within PLANE_TOLERANCE of their median depth of it; the
#: alignment needs a correlation coefficient of PLANE_MIN_CORRELATION over the image and in
#: each of its textured blocks (:func:`plane_tracking.block_correlations`: one plane in view,
#: nothing off it moved by parallax); the pose a position std
#: (:meth:`MonocularVO._track_plane`) of at most THIN_MAX_SIGMA_M. The reference moves to the
#: current frame when less than PLANE_REANCHOR_OVERLAP of the image still shows the
#: reference's view, or the distance to the plane changed by a factor beyond
#: PLANE_REANCHOR_SCALE (ECC aligns small changes of scale).
PLANE_TRACKING = True
PLANE_MIN_POINTS = 5
PLANE_MIN_FRACTION = 0.7
PLANE_TOLERANCE = 0.05
PLANE_MIN_CORRELATION = 0.9
PLANE_REANCHOR_OVERLAP = 0.8
PLANE_REANCHOR_SCALE = 1.15
#: A plane tracking's reference is the last frame posed on the map, or where its points give
#: no plane (a thin pose on the last few corners: fewer than PLANE_MIN_POINTS), the newest of
#: the PLANE_REFERENCE_FRAMES posed before it (a third of a second at 30 Hz) whose points do.
PLANE_REFERENCE_FRAMES = 10
#: Rounds of the map refinement at each new keyframe (:meth:`MonocularVO._refine_map`), and
#: the smallest ratio of the eigenvalues of a point's normal matrix (its rays' spread) for it
#: to be triangulated again.
REFINE_ITERATIONS = 2
REFINE_MIN_CONDITION = 1e-3
#: The map refinement at each new keyframe: a local bundle adjustment
#: (:mod:`hapticnav.odometry.bundle_adjustment`, PTAM's and ORB-SLAM's) of the newest
#: BA_WINDOW_KEYFRAMES keyframes (those not holding the gauge) and the points they observe,
#: every other keyframe observing those points held fixed; at most BA_ITERATIONS LM
#: iterations, observations with BA_SIGMA_PX (LK's pixel) and a Huber threshold of
#: BA_HUBER_PX. Where fewer than BA_MIN_FIXED_OBSERVATIONS observations of the window's points
#: come from fixed keyframes (the gauge would float), the window's two oldest are held fixed
#: too. False: the alternating refinement (:meth:`MonocularVO._refine_map`).
BUNDLE_ADJUSTMENT = True
BA_WINDOW_KEYFRAMES = 6
BA_ITERATIONS = 8
BA_SIGMA_PX = 1.0
BA_HUBER_PX = 2.0
BA_MIN_FIXED_OBSERVATIONS = 30
#: The inertial bundle adjustment (``inertial_bundle_adjustment``): the keyframes of the last
#: INERTIAL_WINDOW_S (the scale fit's window) in a chain of intervals of at most
#: INERTIAL_MAX_INTERVAL_S. Each interval's factor has the std of an acceleration error of
#: INERTIAL_ACCEL_SIGMA beyond the chain's shared offset (the filter's bias random walk and
#: its tilt's change over seconds) and floors of INERTIAL_POSITION_SIGMA_M and
#: INERTIAL_VELOCITY_SIGMA_M_PER_S (a keyframe's integral is taken at the camera's instant,
#: between the IMU's samples); the shared offset's prior std is INERTIAL_OFFSET_SIGMA (the
#: EKF's initial accelerometer bias std is 0.1).
INERTIAL_WINDOW_S = 4.0
INERTIAL_MAX_INTERVAL_S = 2.0
INERTIAL_ACCEL_SIGMA = 0.02
INERTIAL_POSITION_SIGMA_M = 0.002
INERTIAL_VELOCITY_SIGMA_M_PER_S = 0.005
INERTIAL_OFFSET_SIGMA = 0.05
#: Each chained keyframe's velocity has a prior at the EKF's when it was taken, whose error is
#: the map's scale error times the speed (INERTIAL_VELOCITY_PRIOR_FRACTION) beside a floor
#: (INERTIAL_VELOCITY_PRIOR_SIGMA_M_PER_S): a keyframe taken at rest or hovering is known to
#: be still whatever the map's scale, and the IMU's velocity changes from it are metric.
INERTIAL_VELOCITY_PRIOR_SIGMA_M_PER_S = 0.01
INERTIAL_VELOCITY_PRIOR_FRACTION = 0.1
#: At a new keyframe a map point it observes is triangulated again (from its first keyframe
#: and the new one) when that widens its rays' parallax by this factor.
RETRIANGULATE_PARALLAX_GAIN = 1.25
#: Depth assumed for LK predictions before the map has points, m.
DEFAULT_DEPTH_M = 3.0
#: Mean focal length of the paper's camera (752 x 480 px, 71 x 49 deg), px.
PAPER_FOCAL_PX = 526.9
#: Percentile of the rotation-only residuals compared with ``static_threshold_px`` (the
#: median: near floor points at a few decimetres magnify a mm of sliding on the floor).
STATIC_PERCENTILE = 50.0
#: Keyframes searched (newest first) for the partner of a new keyframe.
PARTNER_SEARCH = 12
#: A keyframe taken for too few tracks needs at least this distance to the nearest one, m.
MIN_KEYFRAME_SPACING_M = 0.05
#: Candidate points (VINS, SVO): corners of a keyframe not in the map are followed frame to
#: frame by LK and triangulated at a later keyframe once their rays are far enough apart; a
#: candidate not triangulated within this many keyframes of its own is dropped.
CANDIDATE_MAX_KEYFRAMES = 8


def pose_jacobian(p_C: np.ndarray, R_WC: np.ndarray, fx: float, fy: float) -> np.ndarray:
    """The (2N, 6) Jacobian of the pixels of camera-frame points ``p_C`` (N, 3) with respect to
    the pose's perturbation ``[d_theta, d_c]`` (``R <- R exp(d_theta)``, ``c <- c + d_c``,
    ``c`` the camera's centre in W)."""
    z = p_C[:, 2]
    x, y = p_C[:, 0] / z, p_C[:, 1] / z
    # d(u, v)/d p_C, then p_C(delta) = p_C + [p_C]x d_theta - R^T d_c.
    J_proj = np.zeros((len(z), 2, 3))
    J_proj[:, 0, 0] = fx / z
    J_proj[:, 0, 2] = -fx * x / z
    J_proj[:, 1, 1] = fy / z
    J_proj[:, 1, 2] = -fy * y / z
    px, py, pz = p_C[:, 0], p_C[:, 1], p_C[:, 2]
    skew_p = np.zeros((len(z), 3, 3))
    skew_p[:, 0, 1], skew_p[:, 0, 2] = -pz, py
    skew_p[:, 1, 0], skew_p[:, 1, 2] = pz, -px
    skew_p[:, 2, 0], skew_p[:, 2, 1] = -py, px
    return np.concatenate((J_proj @ skew_p, -J_proj @ R_WC.T[None]), axis=2).reshape(-1, 6)


def point_information(
    p_C: np.ndarray,
    R_WC: np.ndarray,
    fx: float,
    fy: float,
    pixel_sigma_px: float,
    rays_W: np.ndarray | None = None,
    depth_sigma_m: np.ndarray | None = None,
) -> np.ndarray:
    """The (N, 2, 2) information matrices of the pixels of camera-frame points ``p_C``: the
    inverse of ``pixel_sigma^2 I`` plus each map point's depth error (std ``depth_sigma_m``
    along the unit ``rays_W`` of the keyframe that triangulated it) as it moves the pixel in
    this camera (nothing where this camera looks along that ray; most where it sees it from
    the side)."""
    n = len(p_C)
    info = np.broadcast_to(np.eye(2) / pixel_sigma_px**2, (n, 2, 2)).copy()
    if rays_W is None or depth_sigma_m is None or not n:
        return info
    z = p_C[:, 2]
    r_C = rays_W @ R_WC  # the rays in this camera's frame
    # d(u, v) / d(point along its ray): the projection's Jacobian times the ray.
    g = np.empty((n, 2))
    g[:, 0] = fx * (r_C[:, 0] - p_C[:, 0] / z * r_C[:, 2]) / z
    g[:, 1] = fy * (r_C[:, 1] - p_C[:, 1] / z * r_C[:, 2]) / z
    g *= np.asarray(depth_sigma_m, float)[:, None]
    # (s^2 I + g g^T)^-1 = (I - g g^T / (s^2 + |g|^2)) / s^2 (Sherman-Morrison).
    s2 = pixel_sigma_px**2
    info -= g[:, :, None] * g[:, None, :] / (s2 * (s2 + np.sum(g * g, axis=1)))[:, None, None]
    return info


def translation_given_rotation(R_C1C0, xn0, xn1, t_hint) -> np.ndarray | None:
    """The unit translation ``t`` of camera 1 from camera 0 (``p_C1 = R p_C0 + t``) given
    their rotation, from normalised image points ``xn0``, ``xn1`` (N, 2): the epipolar
    constraint ``x1 . (t x R x0) = 0`` is linear in ``t``, ``t . (R x0 x x1) = 0``, solved by
    the smallest right singular vector (Kneip et al., "Robust real-time visual odometry with a
    single camera and an IMU", BMVC 2011), its sign that of ``t_hint``; None with fewer than
    eight points or a degenerate system."""
    if len(xn0) < 8:
        return None
    x0 = np.column_stack((xn0, np.ones(len(xn0)))) @ np.asarray(R_C1C0, float).T
    x1 = np.column_stack((xn1, np.ones(len(xn1))))
    A = np.cross(x0, x1)
    _, sv, vt = np.linalg.svd(A, full_matrices=False)
    if not np.all(np.isfinite(sv)) or sv[-2] <= 10.0 * sv[-1]:
        return None
    t = vt[-1]
    return -t if float(t @ np.asarray(t_hint, float)) < 0 else t


def pose_fit_sigmas(
    X_WC: np.ndarray,
    points_W: np.ndarray,
    intrinsics: CameraIntrinsics,
    pixel_sigma_px: float,
    attitude_prior_sigma_rad: float = 0.0,
    rays_W: np.ndarray | None = None,
    depth_sigma_m: np.ndarray | None = None,
) -> tuple[float, float]:
    """The standard deviations of a camera pose fitted to map points ``points_W`` (N, 3):
    ``(position m, attitude rad)``, the square roots of the largest eigenvalue of each block
    of the fit's covariance ``(sum J_i^T W_i J_i + prior)^-1`` (``J``: :func:`pose_jacobian`;
    ``W_i``: :func:`point_information`, the pixel noise and, given ``rays_W`` and
    ``depth_sigma_m``, the points' depth errors; the prior: an attitude std, 0 for none). Few
    points, points bunched in the image, far or poorly triangulated give a large covariance;
    infinite where the fit is degenerate (fewer than three points, all in front of the
    camera)."""
    p_C = (np.asarray(points_W, float) - X_WC[:3, 3]) @ X_WC[:3, :3]
    if len(p_C) < 3 or np.any(p_C[:, 2] <= 1e-3):
        return math.inf, math.inf
    fx, fy = intrinsics.fx, intrinsics.fy
    J = pose_jacobian(p_C, X_WC[:3, :3], fx, fy).reshape(-1, 2, 6)
    W = point_information(p_C, X_WC[:3, :3], fx, fy, pixel_sigma_px, rays_W, depth_sigma_m)
    H = np.einsum("nai,nab,nbj->ij", J, W, J)
    if attitude_prior_sigma_rad > 0:
        H[:3, :3] += np.eye(3) / attitude_prior_sigma_rad**2
    try:
        cov = np.linalg.inv(H)
    except np.linalg.LinAlgError:
        return math.inf, math.inf
    ev_th = np.linalg.eigvalsh(0.5 * (cov[:3, :3] + cov[:3, :3].T))
    ev_p = np.linalg.eigvalsh(0.5 * (cov[3:, 3:] + cov[3:, 3:].T))
    if ev_th[0] <= 0 or ev_p[0] <= 0:
        return math.inf, math.inf
    return math.sqrt(ev_p[-1]), math.sqrt(ev_th[-1])


def thin_pose_accepted(
    n_inliers: int, position_sigma_m: float, min_inliers: int, thin_min_inliers: int
) -> bool:
    """Whether a fitted pose is kept: ``min_inliers`` inliers or more (and a finite fit), or
    at least ``thin_min_inliers`` with the fit's position std within
    :data:`THIN_MAX_SIGMA_M`."""
    if not math.isfinite(position_sigma_m):
        return False
    if n_inliers >= min_inliers:
        return True
    return n_inliers >= thin_min_inliers and position_sigma_m <= THIN_MAX_SIGMA_M


def _widest_parallax(d: np.ndarray, ids: np.ndarray, n_points: int) -> np.ndarray:
    """(n_points,) the parallax of each point from its observations' unit rays ``d`` (M, 3)
    (point ``ids``, M): twice the widest angle of a ray from their mean (exact for two rays;
    0 for a point without observations)."""
    mean = np.zeros((n_points, 3))
    np.add.at(mean, ids, d)
    mean /= np.maximum(np.linalg.norm(mean, axis=1, keepdims=True), 1e-12)
    dev = np.arccos(np.clip(np.einsum("ni,ni->n", d, mean[ids]), -1.0, 1.0))
    widest = np.zeros(n_points)
    np.maximum.at(widest, ids, 2.0 * dev)
    return widest


@dataclass
class VoFrameResult:
    """What :meth:`MonocularVO.process` found in one frame."""

    time_s: float
    status: str
    # Pose of the camera in W (4x4), or None (no measurement this frame).
    X_WC: np.ndarray | None = None
    n_tracked: int = 0  # map points (or init corners) followed by LK
    n_refound: int = 0  # map points re-found from their keyframe
    n_inliers: int = 0  # PnP inliers
    reprojection_rms_px: float = math.nan
    new_keyframe: bool = False
    n_new_points: int = 0
    ms: float = 0.0
    # True for a "static" frame: the pose is the first keyframe's (no image motion), known to
    # within the static threshold (its stds are ``static_sigma_*``).
    static: bool = False
    # Ids of the map points the pose was computed from (the PnP inliers).
    inlier_ids: np.ndarray | None = None
    # Standard deviations of the pose from its fit (:func:`pose_fit_sigmas` with
    # FIT_PIXEL_SIGMA_PX), m and rad; NaN without a fitted pose.
    fit_position_sigma_m: float = math.nan
    fit_attitude_sigma_rad: float = math.nan

    @property
    def has_pose(self) -> bool:
        return self.X_WC is not None

    def measurement_sigmas(self, params: VisualOdometryParams) -> tuple[float, float]:
        """The stds reported with the pose, ``(position m, attitude rad)``: a static frame's
        ``static_*_sigma``; otherwise the fit's (:attr:`fit_position_sigma_m`), at least
        ``position_sigma_m`` / ``attitude_sigma_deg`` (what the fit's model leaves out: the
        map's drift)."""
        if self.static:
            return params.static_position_sigma_m, math.radians(params.static_attitude_sigma_deg)
        sigma_p, sigma_th = params.position_sigma_m, math.radians(params.attitude_sigma_deg)
        if math.isfinite(self.fit_position_sigma_m):
            sigma_p = max(sigma_p, self.fit_position_sigma_m)
        if math.isfinite(self.fit_attitude_sigma_rad):
            sigma_th = max(sigma_th, self.fit_attitude_sigma_rad)
        return sigma_p, sigma_th


class _Kf:
    """A keyframe: its image, pose and the map points it observed (ids and pixels)."""

    __slots__ = (
        "time_s",
        "gray",
        "X_WC",
        "obs_ids",
        "obs_uv",
        "fixed",
        "R_prior",
        "imu_W",
        "v_W",
        "v_prior",
    )

    def __init__(self, time_s, gray, X_WC, obs_ids=None, obs_uv=None, fixed=False, R_prior=None):
        self.time_s, self.gray, self.X_WC = time_s, gray, X_WC
        # The odometry's IMU integral ``[v (3), p (3)]`` at its capture (None: unknown) and the
        # body's velocity there (the EKF's, then the inertial bundle adjustment's), in W.
        self.imu_W: np.ndarray | None = None
        self.v_W: np.ndarray | None = None
        self.v_prior: np.ndarray | None = None  # the EKF's velocity (v_W's prior)
        # The EKF's attitude when it was taken (the bundle adjustment's rotation prior).
        self.R_prior = X_WC[:3, :3].copy() if R_prior is None else np.asarray(R_prior, float)
        # An initialisation's two keyframes hold the map's gauge (pose and metric scale).
        self.fixed = fixed
        self.obs_ids = np.zeros(0, int) if obs_ids is None else np.asarray(obs_ids, int)
        self.obs_uv = (
            np.zeros((0, 2), np.float32) if obs_uv is None else np.asarray(obs_uv, np.float32)
        )


class _PlaneReference:
    """Plane tracking's reference: a posed frame, the plane (``n_W . p = d_W``) it sees, the
    plane's distance std, the frame's position std, the plane's region of its image (a uint8
    mask) and its grid of textured pixels there."""

    __slots__ = ("gray", "X_WC", "n_W", "d_W", "d_sigma_m", "sigma_m", "mask", "grid")

    def __init__(self, gray, X_WC, n_W, d_W, d_sigma_m, sigma_m, mask, grid):
        self.gray, self.X_WC, self.n_W, self.d_W = gray, X_WC, n_W, d_W
        self.d_sigma_m, self.sigma_m, self.mask, self.grid = d_sigma_m, sigma_m, mask, grid


class MonocularVO:
    """The visual odometry (see the module docstring).

    Args:
        intrinsics: the camera's pinhole intrinsics (images must have its size).
        params: scenario ``odometry.visual_odometry``.
    """

    def __init__(
        self,
        intrinsics: CameraIntrinsics,
        params: VisualOdometryParams | None = None,
        body_origin_C=None,
    ):
        if not isinstance(intrinsics, CameraIntrinsics):
            raise ValueError(f"intrinsics must be CameraIntrinsics; got {type(intrinsics)}")
        self.params = params if params is not None else VisualOdometryParams()
        o = np.zeros(3) if body_origin_C is None else np.asarray(body_origin_C, float).reshape(-1)
        if o.shape != (3,) or not np.all(np.isfinite(o)):
            raise ValueError(f"body_origin_C must be a finite 3-vector; got {body_origin_C!r}")
        self.body_origin_C = o
        # This frame's IMU integral and body velocity (process' arguments): a new keyframe's.
        self._imu_now: np.ndarray | None = None
        self._v_now: np.ndarray | None = None
        self.K = intrinsics.K
        self.intrinsics = intrinsics
        p = self.params
        self._lk = dict(
            winSize=(p.lk_window_px, p.lk_window_px),
            maxLevel=p.lk_levels - 1,
            criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03),
        )
        self._tri = TriangulationFilter(
            min_depth_m=0.1,
            min_parallax_deg=p.min_parallax_deg,
            max_range_m=p.max_depth_m,
            z_floor_min_m=-math.inf,
            max_ray_gap_per_depth=0.01,
        )
        self._match = MatchParams(
            lk_window_px=p.lk_window_px,
            lk_levels=p.lk_levels,
            fb_max_error_px=p.fb_max_error_px,
            known_pose_gate_px=2.0,
        )
        # The static threshold is given for the paper's camera (f = 528 px): scaled with the
        # focal length, it is the same angle at any resolution.
        self._static_threshold_px = (
            p.static_threshold_px * intrinsics.focal_mean_px / PAPER_FOCAL_PX
        )
        self.n_initialisations = 0
        self.n_lost = 0
        self.n_relocalised = 0
        self.n_plane_frames = 0
        self.n_frames = 0
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Drops the map: the next frame starts a new initialisation."""
        self.keyframes: list[_Kf] = []
        self.points = np.zeros((0, 3))
        self.anchor_kf = np.zeros(0, dtype=int)
        self.anchor_uv = np.zeros((0, 2), np.float32)
        self.n_visible = np.zeros(0, dtype=int)
        self.n_found = np.zeros(0, dtype=int)
        self.parallax_rad = np.zeros(0)
        self.prev_gray = None
        self.prev_X_WC = None
        self._prev_prior = None
        self._clear_candidates()
        self._restart()

    def _clear_candidates(self) -> None:
        # Candidate points: the keyframe each was detected in, its pixel there and now.
        self.cand_kf = np.zeros(0, dtype=int)
        self.cand_uv0 = np.zeros((0, 2), np.float32)
        self.cand_uv = np.zeros((0, 2), np.float32)

    def _restart(self) -> None:
        """A new initialisation from the next frame; the map (if any) is kept."""
        self.state = "uninitialised"
        self.track_ids = np.zeros(0, dtype=int)
        self.track_uv = np.zeros((0, 2), np.float32)
        self._init_kf: _Kf | None = None
        self._init_uv0 = None
        self._init_uv = None
        self._lost_frames = 0
        # Plane tracking: its reference (None: not plane tracking) and the last frame posed on
        # the map (gray, X_WC, the position std reported with it m, ids and pixels of the
        # points it was fitted to), from which a reference is made.
        self._plane: _PlaneReference | None = None
        self._plane_last = None  # the last plane pose and the prior at its frame
        self._last_posed = None
        # The frames posed before it, newest last (PLANE_REFERENCE_FRAMES, same tuples).
        self._posed_before: deque = deque(maxlen=PLANE_REFERENCE_FRAMES)

    @property
    def n_landmarks(self) -> int:
        return len(self.points)

    @property
    def n_keyframes(self) -> int:
        return len(self.keyframes)

    @property
    def init_keyframe(self) -> _Kf | None:
        """The first keyframe of the running (or last) initialisation."""
        return self._init_kf

    @property
    def gauge_position_W(self) -> np.ndarray | None:
        """The centre of the first keyframe of the newest initialisation (the map's gauge: the
        EKF's pose when the map was started), m; None without a map."""
        fixed = [kf for kf in self.keyframes if kf.fixed]
        return fixed[-2].X_WC[:3, 3].copy() if len(fixed) >= 2 else None

    def rescale(self, factor: float, about_W) -> None:
        """Scales the map about the point ``about_W`` (3, m in W): every map point and every
        keyframe centre (and the last pose, the LK prediction's start) moves to
        ``about_W + factor (x - about_W)``; rotations are kept. A similarity of the map and
        its cameras: every pixel each keyframe and the current camera project is unchanged
        (the camera-frame points scale by ``factor``), and every distance in the map scales by
        ``factor``. The visual-inertial scale correction calls it with the inverse of the
        map's scale against the IMU's (:mod:`hapticnav.odometry.scale_correction`)."""
        factor = float(factor)
        if not (math.isfinite(factor) and factor > 0):
            raise ValueError(f"rescale factor must be a number > 0; got {factor!r}")
        a = np.asarray(about_W, dtype=float).reshape(-1)
        if a.shape != (3,) or not np.all(np.isfinite(a)):
            raise ValueError(f"rescale about_W must be a finite 3-vector; got {about_W!r}")
        if len(self.points):
            self.points = a + factor * (self.points - a)
        for kf in self.keyframes:
            kf.X_WC = kf.X_WC.copy()
            kf.X_WC[:3, 3] = a + factor * (kf.X_WC[:3, 3] - a)
            if kf.v_W is not None:
                kf.v_W = factor * kf.v_W
        if self.prev_X_WC is not None:
            self.prev_X_WC = self.prev_X_WC.copy()
            self.prev_X_WC[:3, 3] = a + factor * (self.prev_X_WC[:3, 3] - a)

        def scaled(posed):
            gray, X, sigma, ids, uv = posed
            X = X.copy()
            X[:3, 3] = a + factor * (X[:3, 3] - a)
            return gray, X, sigma, ids, uv

        if self._last_posed is not None:
            self._last_posed = scaled(self._last_posed)
        self._posed_before = deque(map(scaled, self._posed_before), maxlen=PLANE_REFERENCE_FRAMES)
        if self._plane is not None:
            pr = self._plane
            pr.X_WC = pr.X_WC.copy()
            pr.X_WC[:3, 3] = a + factor * (pr.X_WC[:3, 3] - a)
            pr.d_W = float(pr.n_W @ a + factor * (pr.d_W - pr.n_W @ a))
            pr.d_sigma_m *= factor
        if self._plane_last is not None:
            X = self._plane_last[0].copy()
            X[:3, 3] = a + factor * (X[:3, 3] - a)
            self._plane_last = (X, self._plane_last[1])

    # ------------------------------------------------------------------ helpers
    def _track(self, img0, img1, uv0, guess, fb_max, levels=None):
        """LK ``uv0`` (N, 2) from img0 into img1 starting at ``guess``; (uv1, ok)."""
        if len(uv0) == 0:
            return np.zeros((0, 2), np.float32), np.zeros(0, bool)
        lk = self._lk if levels is None else dict(self._lk, maxLevel=int(levels))
        p0 = uv0.reshape(-1, 1, 2).astype(np.float32)
        g = guess.reshape(-1, 1, 2).astype(np.float32).copy()
        g[..., 0] = np.clip(g[..., 0], 0, self.intrinsics.width - 1)
        g[..., 1] = np.clip(g[..., 1], 0, self.intrinsics.height - 1)
        p1, st, _ = cv2.calcOpticalFlowPyrLK(
            img0, img1, p0, g, flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **lk
        )
        p0b, st2, _ = cv2.calcOpticalFlowPyrLK(
            img1, img0, p1, p0.copy(), flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **lk
        )
        fb = np.linalg.norm((p0b - p0).reshape(-1, 2), axis=1)
        uv1 = p1.reshape(-1, 2)
        ok = st.reshape(-1).astype(bool) & st2.reshape(-1).astype(bool) & (fb < fb_max)
        ok &= self.intrinsics.in_image(uv1, margin_px=2.0)
        return uv1, ok

    def _project(self, X_WC, points_W):
        """(uv (N, 2), depth (N,)) of world points in a camera."""
        p_C = (points_W - X_WC[:3, 3]) @ X_WC[:3, :3]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = self.intrinsics.project(p_C) if len(p_C) else np.zeros((0, 2))
        return uv, p_C[:, 2] if len(p_C) else np.zeros(0)

    def _detect(self, gray, exclude_uv=None):
        mask = None
        if exclude_uv is not None and len(exclude_uv):
            mask = np.full(gray.shape, 255, np.uint8)
            r = int(self.params.corner_min_distance_px)
            for u, v in np.round(exclude_uv).astype(int):
                cv2.circle(mask, (int(u), int(v)), r, 0, -1)
        return detect_corners(
            gray,
            max_corners=self.params.max_corners,
            quality=self.params.corner_quality,
            min_distance_px=self.params.corner_min_distance_px,
            mask=mask,
        ).reshape(-1, 2)

    # ------------------------------------------------------------------ main
    def process(
        self,
        time_s: float,
        gray: np.ndarray,
        X_WC_prior: np.ndarray,
        v_WC_prior: np.ndarray | None = None,
        imu_integral_W: np.ndarray | None = None,
    ) -> VoFrameResult:
        """Processes one grayscale frame captured at ``time_s`` with the EKF's pose prior.

        Args:
            time_s: capture time, s.
            gray: uint8 (H, W) image of the intrinsics' size.
            X_WC_prior: 4x4 camera pose predicted by the EKF at the capture time (used for
                the LK starting guesses and the map's projection, the initial keyframe's pose
                and the metric scale).
            v_WC_prior: the EKF's velocity of the camera in W, m/s (None: unknown, taken as
                at rest); a frame is claimed static only below
                ``static_max_speed_m_per_s``.
            imu_integral_W: the odometry's IMU integral at the capture, ``[v (3), p (3)]``:
                the IMU's acceleration in W (gravity removed) integrated once and twice, m/s
                and m (None: unknown). With ``inertial_bundle_adjustment`` and
                ``v_WC_prior``, the keyframes' differences of it tie them in the bundle
                adjustment.
        """
        start = time.perf_counter()
        gray = np.ascontiguousarray(gray)
        if gray.dtype != np.uint8 or gray.shape != (self.intrinsics.height, self.intrinsics.width):
            raise ValueError(
                f"gray must be uint8 {self.intrinsics.height} x {self.intrinsics.width}; got "
                f"{gray.dtype} {gray.shape}"
            )
        X_prior = np.asarray(X_WC_prior, dtype=float)
        if X_prior.shape != (4, 4) or not np.all(np.isfinite(X_prior)):
            raise ValueError(f"X_WC_prior must be a finite 4x4 pose; got {X_prior!r}")
        self.n_frames += 1
        self._speed = 0.0
        if v_WC_prior is not None:
            v = np.asarray(v_WC_prior, dtype=float).reshape(-1)
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise ValueError(f"v_WC_prior must be a finite 3-vector; got {v_WC_prior!r}")
            self._speed = float(np.linalg.norm(v))
        self._imu_now = self._v_now = None
        if imu_integral_W is not None and v_WC_prior is not None:
            m = np.asarray(imu_integral_W, dtype=float).reshape(-1)
            if m.shape != (6,) or not np.all(np.isfinite(m)):
                raise ValueError(f"imu_integral_W must be a finite 6-vector; got {m!r}")
            self._imu_now, self._v_now = m.copy(), v.copy()
        result = None
        if self.state in ("uninitialised", "initialising") and self._lost_frames:
            # Lost for longer than RELOCALISE_FRAMES and re-initialising: the kept map is still
            # searched at the predicted pose each frame; a success resumes tracking on it.
            result = self._relocalise(time_s, gray, X_prior)
        if result is None:
            if self.state == "uninitialised":
                result = self._start(time_s, gray, X_prior)
            elif self.state == "initialising":
                result = self._initialise(time_s, gray, X_prior)
            else:
                result = self._tracking(time_s, gray, X_prior)
        self.prev_gray = gray
        self._prev_prior = X_prior
        if result.X_WC is not None:
            self.prev_X_WC = result.X_WC
        else:
            self.prev_X_WC = X_prior
        result.ms = 1e3 * (time.perf_counter() - start)
        return result

    def _start(self, t, gray, X_prior) -> VoFrameResult:
        corners = self._detect(gray)
        if len(corners) < 2 * self.params.min_inliers:
            status = "lost" if self._lost_frames else "uninitialised"
            return VoFrameResult(t, status, n_tracked=len(corners))
        self._init_kf = self._stamped(_Kf(t, gray, X_prior.copy()))
        self._init_uv0 = corners.astype(np.float32)
        self._init_uv = corners.astype(np.float32).copy()
        self.state = "initialising"
        if self._lost_frames:
            # Re-initialising after a loss: the prior is the EKF's IMU-propagated pose, not a
            # known one; no pose until the new initialisation (or a relocalisation) succeeds.
            return VoFrameResult(t, "lost", n_tracked=len(corners))
        return VoFrameResult(t, "static", X_WC=X_prior.copy(), n_tracked=len(corners), static=True)

    def _initialise(self, t, gray, X_prior) -> VoFrameResult:
        p = self.params
        kf0 = self._init_kf
        waiting = "lost" if self._lost_frames else "initialising"
        guess = predict_pixels(
            self.intrinsics, self.prev_X_WC, X_prior, self._init_uv, DEFAULT_DEPTH_M
        )
        uv, ok = self._track(self.prev_gray, gray, self._init_uv, guess, p.fb_max_error_px)
        self._init_uv0, self._init_uv = self._init_uv0[ok], uv[ok].astype(np.float32)
        n = len(self._init_uv)
        if n < 2 * p.min_inliers:
            lost = self._lost_frames
            self._restart()  # too few corners survived: start again from the next frame
            self._lost_frames = lost
            return VoFrameResult(t, waiting, n_tracked=n)
        R_C1C0, residual = self._rotation_only(self._init_uv0, self._init_uv)
        at_rest = self._speed < p.static_max_speed_m_per_s
        if residual < self._static_threshold_px and at_rest and not self._lost_frames:
            # No translation: the camera only rotated (a vehicle rocking on the floor).
            X_WC = kf0.X_WC.copy()
            X_WC[:3, :3] = kf0.X_WC[:3, :3] @ R_C1C0.T
            return VoFrameResult(t, "static", X_WC=X_WC, n_tracked=n, static=True)
        baseline = float(np.linalg.norm(X_prior[:3, 3] - kf0.X_WC[:3, 3]))
        if baseline < p.init_baseline_m:
            return VoFrameResult(t, waiting, n_tracked=n)
        # Two-view geometry: rotation and translation direction, metric scale from the EKF.
        xn0 = self.intrinsics.normalize(self._init_uv0)
        xn1 = self.intrinsics.normalize(self._init_uv)
        E, mask = cv2.findEssentialMat(
            xn0,
            xn1,
            np.eye(3),
            method=cv2.USAC_MAGSAC,
            prob=0.999,
            threshold=1.0 / self.intrinsics.focal_mean_px,
        )
        if E is None or E.shape != (3, 3):
            return VoFrameResult(t, waiting, n_tracked=n)
        _, R, t_dir, mask = cv2.recoverPose(E, xn0, xn1, np.eye(3), mask=mask)
        inl = mask.reshape(-1).astype(bool)
        X_C1C0 = np.eye(4)
        X_C1C0[:3, :3] = R
        X_C1C0[:3, 3] = t_dir.reshape(3) * baseline
        if self.params.init_rotation == "gyro":
            # The relative rotation is the EKF's (the gyro's, to a few hundredths of a degree
            # over the baseline), the direction the images' given it: with far points a small
            # rotation and the baseline look alike, and the essential matrix's rotation error
            # (0.1-0.2 deg on a 0.25 m climb) tilts every ray pair's parallax alike, biasing
            # every depth, hence the map's scale, by a few per cent.
            R = X_prior[:3, :3].T @ kf0.X_WC[:3, :3]
            t_known = translation_given_rotation(R, xn0[inl], xn1[inl], t_dir.reshape(3))
            if t_known is not None:
                X_C1C0[:3, :3] = R
                X_C1C0[:3, 3] = t_known * baseline
        X_WC1 = kf0.X_WC @ invert_pose(X_C1C0)
        # Cross-check the direction against the EKF's displacement (a wrong decomposition or a
        # degenerate scene): fall back to the EKF's pose if they disagree by more than 15 deg.
        d_vo = X_WC1[:3, 3] - kf0.X_WC[:3, 3]
        d_ekf = X_prior[:3, 3] - kf0.X_WC[:3, 3]
        cos = float(d_vo @ d_ekf) / (np.linalg.norm(d_vo) * np.linalg.norm(d_ekf) + 1e-12)
        if cos < math.cos(math.radians(15.0)):
            X_WC1 = X_prior.copy()
        tri = triangulate_rays(kf0.X_WC, X_WC1, xn0[inl], xn1[inl])
        keep = filter_points(tri, self._tri)
        pts, par = tri.points_W[keep], tri.parallax_rad[keep]
        uv0, uv1 = self._init_uv0[inl][keep], self._init_uv[inl][keep]
        if len(pts):
            err = np.maximum(
                reprojection_error_px(pts, kf0.X_WC, self.intrinsics, uv0),
                reprojection_error_px(pts, X_WC1, self.intrinsics, uv1),
            )
            good = err < p.pnp_threshold_px
            pts, par, uv0, uv1 = pts[good], par[good], uv0[good], uv1[good]
        if len(pts) < 2 * p.min_inliers:
            return VoFrameResult(t, waiting, n_tracked=n)
        ids = self._add_points(pts, len(self.keyframes), uv0, par)
        kf0.obs_ids, kf0.obs_uv = ids, uv0.astype(np.float32)
        kf0.fixed = True
        self.keyframes.append(kf0)
        self.keyframes.append(self._stamped(_Kf(t, gray, X_WC1.copy(), ids, uv1, fixed=True)))
        self.track_ids = ids
        self.track_uv = uv1.astype(np.float32)
        self._seed_candidates(gray, len(self.keyframes) - 1)
        self.state = "tracking"
        self._lost_frames = 0
        self.n_initialisations += 1
        return VoFrameResult(
            t,
            "initialised",
            X_WC=X_WC1,
            n_tracked=n,
            n_inliers=len(pts),
            new_keyframe=True,
            n_new_points=len(pts),
            inlier_ids=ids,
        )

    def _add_points(self, pts, k_anchor, uv, parallax_rad) -> np.ndarray:
        """Appends map points first seen (at ``uv``) in keyframe ``k_anchor``, triangulated
        with rays ``parallax_rad`` apart; their ids."""
        n0 = len(self.points)
        self.parallax_rad = np.concatenate([self.parallax_rad, parallax_rad])
        self.points = np.vstack([self.points, pts])
        self.anchor_kf = np.concatenate([self.anchor_kf, np.full(len(pts), k_anchor)])
        self.anchor_uv = np.vstack([self.anchor_uv, np.asarray(uv, np.float32)])
        self.n_visible = np.concatenate([self.n_visible, np.ones(len(pts), int)])
        self.n_found = np.concatenate([self.n_found, np.ones(len(pts), int)])
        return np.arange(n0, n0 + len(pts))

    def _rotation_only(self, uv0, uv1):
        """Best pure rotation ``R_C1C0`` between two views of the same corners (Kabsch on
        the bearing vectors) and the :data:`STATIC_PERCENTILE` percentile of the pixel
        residuals of that model."""
        b0 = np.column_stack((self.intrinsics.normalize(uv0), np.ones(len(uv0))))
        b1 = np.column_stack((self.intrinsics.normalize(uv1), np.ones(len(uv1))))
        b0 /= np.linalg.norm(b0, axis=1, keepdims=True)
        b1 /= np.linalg.norm(b1, axis=1, keepdims=True)
        U, _, Vt = np.linalg.svd(b0.T @ b1)
        D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
        R = Vt.T @ D @ U.T
        predicted = self.intrinsics.project(b0 @ R.T)
        residual = np.linalg.norm(predicted - uv1, axis=1)
        return R, float(np.percentile(residual, STATIC_PERCENTILE))

    def _lost(self, t, n_tracked=0, n_refound=0, n_inliers=0) -> VoFrameResult:
        # PTAM-like recovery: the map is kept and searched at the EKF's predicted pose each
        # frame (relocalisation); after RELOCALISE_FRAMES failed frames a new initialisation
        # starts beside it (its points join the same map, all in W), while the search of the
        # kept map goes on.
        if self._lost_frames == 0:
            self.n_lost += 1
        self._lost_frames += 1
        self._clear_candidates()
        self.track_ids = np.zeros(0, dtype=int)
        self.track_uv = np.zeros((0, 2), np.float32)
        if self._lost_frames > RELOCALISE_FRAMES and self.state == "tracking":
            lost = self._lost_frames
            self._restart()
            self._lost_frames = lost
        return VoFrameResult(
            t, "lost", n_tracked=n_tracked, n_refound=n_refound, n_inliers=n_inliers
        )

    def _jumped(self, X_WC, X_prior) -> bool:
        jump = np.linalg.norm(X_WC[:3, 3] - X_prior[:3, 3])
        return jump > MAX_JUMP_M or rotation_angle_rad(X_WC[:3, :3], X_prior[:3, :3]) > MAX_JUMP_RAD

    def _depth_sigmas(self, ids):
        """The unit rays (N, 3) from the keyframe that first saw map points ``ids`` and the
        std of their depth along them, m: the range times the angle of
        :data:`REPROJECTION_SIGMA_PX` on each of two rays over their parallax (a point
        triangulated from rays 2 deg apart at 2 m: 5 cm per pixel)."""
        centres = np.array([kf.X_WC[:3, 3] for kf in self.keyframes])[self.anchor_kf[ids]]
        rays = self.points[ids] - centres
        rng = np.linalg.norm(rays, axis=1)
        rays /= np.maximum(rng, 1e-9)[:, None]
        angle = math.sqrt(2.0) * REPROJECTION_SIGMA_PX / self.intrinsics.focal_mean_px
        return rays, rng * angle / np.maximum(self.parallax_rad[ids], 1e-3)

    def _pnp(self, ids, uv, X_guess, min_inliers=None):
        """Camera pose from map points ``ids`` seen at ``uv``: RANSAC PnP from ``X_guess``,
        Levenberg-Marquardt on the inliers; ``(X_WC, inlier mask, rms px)`` or None (fewer
        than ``min_inliers`` inliers, by default ``params.min_inliers``)."""
        p = self.params
        need = p.min_inliers if min_inliers is None else int(min_inliers)
        X_CW0 = invert_pose(X_guess)
        rvec0, _ = cv2.Rodrigues(X_CW0[:3, :3])
        tvec0 = X_CW0[:3, 3].reshape(3, 1).copy()
        obj = self.points[ids].astype(np.float64)
        img = np.asarray(uv, np.float64).reshape(-1, 2)
        found, rvec, tvec, inliers = cv2.solvePnPRansac(
            obj,
            img,
            self.K,
            None,
            rvec0.copy(),
            tvec0.copy(),
            useExtrinsicGuess=True,
            iterationsCount=100,
            reprojectionError=p.pnp_threshold_px,
            confidence=0.999,
            flags=cv2.SOLVEPNP_ITERATIVE,
        )
        if not found or inliers is None or len(inliers) < need:
            return None
        inl = inliers.reshape(-1)
        refined = cv2.solvePnPRefineLM(obj[inl], img[inl], self.K, None, rvec.copy(), tvec.copy())
        # On a degenerate inlier set the LM can diverge to NaN: keep RANSAC's pose then, and
        # refuse a pose that is not finite at all.
        if np.isfinite(refined[0]).all() and np.isfinite(refined[1]).all():
            rvec, tvec = refined
        elif not (np.isfinite(rvec).all() and np.isfinite(tvec).all()):
            return None
        R_CW, _ = cv2.Rodrigues(rvec)
        X_CW = np.eye(4)
        X_CW[:3, :3] = R_CW
        X_CW[:3, 3] = tvec.reshape(3)
        X_WC = invert_pose(X_CW)
        # Inliers of the refined pose (the LM pose may take a few RANSAC outliers in).
        err = reprojection_error_px(obj, X_WC, self.intrinsics, img)
        mask = err < p.pnp_threshold_px
        if mask.sum() < need:
            return None
        return X_WC, mask, float(np.sqrt(np.mean(err[mask] ** 2)))

    def _refine_with_attitude_prior(self, X_WC, points_W, uv, R_WC_prior):
        """Gauss-Newton on the pose: the reprojection errors (std
        :data:`REPROJECTION_SIGMA_PX`, Huber beyond it) plus the EKF's attitude (std
        :data:`PRIOR_ATTITUDE_SIGMA_RAD`, the gyro-propagated prediction). The prior matters
        only where the points leave the pose ill-determined: with far points alone a sideways
        translation and a yaw look alike, and the attitude tells them apart."""
        R = X_WC[:3, :3].copy()
        c = X_WC[:3, 3].copy()
        fx, fy = self.intrinsics.fx, self.intrinsics.fy
        w_prior = 1.0 / PRIOR_ATTITUDE_SIGMA_RAD**2
        for _ in range(PRIOR_ITERATIONS):
            p_C = (points_W - c) @ R
            z = p_C[:, 2]
            if np.any(z <= 1e-3):
                return X_WC
            x, y = p_C[:, 0] / z, p_C[:, 1] / z
            r = np.column_stack(
                (fx * x + self.intrinsics.cx - uv[:, 0], fy * y + self.intrinsics.cy - uv[:, 1])
            )
            J = pose_jacobian(p_C, R, fx, fy)
            e = r.reshape(-1)
            a = np.abs(e) / REPROJECTION_SIGMA_PX
            w = np.where(a <= 1.0, 1.0, 1.0 / np.maximum(a, 1e-12)) / REPROJECTION_SIGMA_PX**2
            H = J.T @ (w[:, None] * J)
            g = J.T @ (w * e)
            # The attitude prior: residual log(R_prior^T R) + d_theta.
            phi = rotation_log(R_WC_prior.T @ R)
            H[:3, :3] += w_prior * np.eye(3)
            g[:3] += w_prior * phi
            try:
                delta = -np.linalg.solve(H, g)
            except np.linalg.LinAlgError:
                return X_WC
            R = R @ rotation_exp(delta[:3])
            c = c + delta[3:]
            if np.linalg.norm(delta) < 1e-7:
                break
        out = np.eye(4)
        out[:3, :3] = R
        out[:3, 3] = c
        return out

    def _follow(self, gray, X_prior):
        """Stage 1: the map points tracked in the previous frame, followed by LK from it."""
        ids = self.track_ids
        if not len(ids):
            return ids, np.zeros((0, 2), np.float32)
        guess, _ = self._project(X_prior, self.points[ids])
        bad = ~np.all(np.isfinite(guess), axis=1)
        guess[bad] = self.track_uv[bad]
        uv, ok = self._track(
            self.prev_gray, gray, self.track_uv, guess, self.params.fb_max_error_px
        )
        return ids[ok], uv[ok]

    def _follow_candidates(self, gray, X_WC, X_prior) -> None:
        """The candidate points followed by LK from the previous frame (the guess: their
        pixel moved by the camera's motion at the depth of the tracked points); a candidate
        whose track fails is dropped."""
        if not len(self.cand_kf):
            return
        depth = self._median_track_depth(self.prev_X_WC)
        guess = predict_pixels(self.intrinsics, self.prev_X_WC, X_WC, self.cand_uv, depth)
        uv, ok = self._track(self.prev_gray, gray, self.cand_uv, guess, self.params.fb_max_error_px)
        self.cand_kf, self.cand_uv0 = self.cand_kf[ok], self.cand_uv0[ok]
        self.cand_uv = uv[ok].astype(np.float32)

    def _median_track_depth(self, X_WC) -> float:
        """Median depth of the tracked map points in camera ``X_WC``, m (a default without)."""
        if X_WC is None or not len(self.track_ids):
            return DEFAULT_DEPTH_M
        _, depth = self._project(X_WC, self.points[self.track_ids])
        depth = depth[depth > 0.1]
        return float(np.median(depth)) if len(depth) else DEFAULT_DEPTH_M

    def _triangulate(self, X_WC_a, X_WC_b, uv_a, uv_b):
        """The points of pixels ``uv_a`` / ``uv_b`` seen from ``X_WC_a`` / ``X_WC_b``, and
        which of them pass the triangulation checks: ``(Triangulation, (N,) bool)``."""
        intrinsics = self.intrinsics
        tri = triangulate_rays(
            X_WC_a, X_WC_b, intrinsics.normalize(uv_a), intrinsics.normalize(uv_b)
        )
        return tri, filter_points(tri, self._tri)

    def _triangulate_candidates(self, kf_new, k_new) -> int:
        """The candidates triangulated between the keyframe they were detected in and the new
        keyframe where their rays pass the triangulation filter (parallax, ray gap) and both
        reprojections fit: new map points observed by both keyframes; how many. The others
        stay candidates (their parallax grows as the camera moves) unless too old."""
        if len(self.cand_kf) and len(self.track_uv):
            # Not where a map point is tracked already (the new keyframe's matches).
            gap = np.linalg.norm(self.cand_uv[:, None] - self.track_uv[None], axis=2).min(axis=1)
            far = gap > self.params.corner_min_distance_px
            self.cand_kf, self.cand_uv0, self.cand_uv = (
                self.cand_kf[far],
                self.cand_uv0[far],
                self.cand_uv[far],
            )
        if not len(self.cand_kf):
            return 0
        done = np.zeros(len(self.cand_kf), bool)
        n_new = 0
        for k in np.unique(self.cand_kf):
            src = self.keyframes[int(k)]
            sel = np.nonzero(self.cand_kf == k)[0]
            uv0, uv1 = self.cand_uv0[sel], self.cand_uv[sel]
            tri, good = self._triangulate(src.X_WC, kf_new.X_WC, uv0, uv1)
            err = np.maximum(
                reprojection_error_px(tri.points_W, src.X_WC, self.intrinsics, uv0),
                reprojection_error_px(tri.points_W, kf_new.X_WC, self.intrinsics, uv1),
            )
            good &= err < self.params.pnp_threshold_px
            if not np.any(good):
                continue
            done[sel[good]] = True
            ids = self._add_points(tri.points_W[good], int(k), uv0[good], tri.parallax_rad[good])
            src.obs_ids = np.concatenate([src.obs_ids, ids])
            src.obs_uv = np.vstack([src.obs_uv, uv0[good]])
            kf_new.obs_ids = np.concatenate([kf_new.obs_ids, ids])
            kf_new.obs_uv = np.vstack([kf_new.obs_uv, uv1[good]])
            self.track_ids = np.concatenate([self.track_ids, ids])
            self.track_uv = np.vstack([self.track_uv, uv1[good]])
            n_new += int(np.sum(good))
        keep = ~done & (self.cand_kf > k_new - CANDIDATE_MAX_KEYFRAMES)
        self.cand_kf, self.cand_uv0, self.cand_uv = (
            self.cand_kf[keep],
            self.cand_uv0[keep],
            self.cand_uv[keep],
        )
        return n_new

    def _seed_candidates(self, gray, k_new) -> None:
        """New candidates: the new keyframe's corners away from the tracked points and the
        candidates (at most ``max_corners`` candidates in all)."""
        room = self.params.max_corners - len(self.cand_kf)
        if room <= 0:
            return
        corners = self._detect(gray, exclude_uv=np.vstack([self.track_uv, self.cand_uv]))[:room]
        corners = corners.astype(np.float32)
        self.cand_kf = np.concatenate([self.cand_kf, np.full(len(corners), k_new)])
        self.cand_uv0 = np.vstack([self.cand_uv0, corners])
        self.cand_uv = np.vstack([self.cand_uv, corners.copy()])

    def _search_map(self, gray, X_WC, exclude_ids, radius_px, levels, n_keyframes):
        """Stage 2, the map search: every map point (not in ``exclude_ids``, not culled) that
        should be visible from ``X_WC`` (in the image, in range, seen from a similar distance
        and direction by a keyframe) is searched by LK from that keyframe's image and pixel,
        starting at its projection; a find within ``radius_px`` of it is a measurement.
        Keyframes nearest in position and viewing direction are searched first (each point
        from the first one that observed it). Returns (ids, uv, ids considered)."""
        empty = (np.zeros(0, int), np.zeros((0, 2), np.float32), np.zeros(0, int))
        n = len(self.points)
        if not n or not self.keyframes:
            return empty
        uv, depth = self._project(X_WC, self.points)
        with np.errstate(invalid="ignore"):
            candidate = (depth > 0.1) & (depth < self.params.max_depth_m)
            candidate &= self.intrinsics.in_image(uv, margin_px=SEARCH_MARGIN_PX)
        candidate &= ~(
            (self.n_visible >= CULL_MIN_VISIBLE)
            & (self.n_found < CULL_FOUND_RATIO * self.n_visible)
        )
        candidate[exclude_ids] = False
        if not np.any(candidate):
            return empty
        p_now = X_WC[:3, 3]
        z_now = X_WC[:3, 2]
        score = [
            np.linalg.norm(kf.X_WC[:3, 3] - p_now)
            + KEYFRAME_ANGLE_WEIGHT_M_PER_RAD
            * math.acos(float(np.clip(kf.X_WC[:3, 2] @ z_now, -1, 1)))
            for kf in self.keyframes
        ]
        tried = np.zeros(n, bool)
        out_ids, out_uv = [], []
        for k in np.argsort(score)[:n_keyframes]:
            kf = self.keyframes[k]
            if not len(kf.obs_ids):
                continue
            sel = candidate[kf.obs_ids] & ~tried[kf.obs_ids]
            ids, src = kf.obs_ids[sel], kf.obs_uv[sel]
            if not len(ids):
                continue
            # Seen from a similar distance and direction (the patch is then alike).
            ray_kf = self.points[ids] - kf.X_WC[:3, 3]
            ray_now = self.points[ids] - p_now
            d_kf = np.linalg.norm(ray_kf, axis=1)
            d_now = np.linalg.norm(ray_now, axis=1)
            ratio = d_now / np.maximum(d_kf, 1e-9)
            cos = np.sum(ray_kf * ray_now, axis=1) / np.maximum(d_kf * d_now, 1e-12)
            alike = (ratio > 1.0 / MAX_SCALE_CHANGE) & (ratio < MAX_SCALE_CHANGE)
            alike &= cos > math.cos(MAX_VIEW_CHANGE_RAD)
            ids, src = ids[alike], src[alike]
            if not len(ids):
                continue
            tried[ids] = True
            found, ok = self._track(
                kf.gray, gray, src, uv[ids], SEARCH_FB_FACTOR * self.params.fb_max_error_px, levels
            )
            ok &= np.linalg.norm(found - uv[ids], axis=1) < radius_px
            out_ids.append(ids[ok])
            out_uv.append(found[ok])
        considered = np.nonzero(tried)[0]
        if not out_ids:
            return empty[0], empty[1], considered
        return np.concatenate(out_ids), np.concatenate(out_uv).astype(np.float32), considered

    def _locate(self, gray, X_prior, ids, uv, relocalising):
        """Pose from stage-1 tracks ``ids``/``uv`` and the map search; (X_WC, ids, uv, n_refound,
        rms, (position, attitude) fit stds) or None (with n_refound)."""
        p = self.params
        # Thin tracking (not relocalising): a pose from fewer inliers, if its fit is tight.
        need = p.min_inliers if relocalising else min(p.min_inliers, THIN_MIN_INLIERS)
        X_coarse, coarse = X_prior, False
        if len(ids) >= need:
            pose = self._pnp(ids, uv, X_prior, need)
            if pose is not None and not self._jumped(pose[0], X_prior):
                X_coarse, coarse = pose[0], True
                ids, uv = ids[pose[1]], uv[pose[1]]
        if coarse:
            radius, levels, n_kf = SEARCH_RADIUS_PX, SEARCH_LEVELS, SEARCH_KEYFRAMES
        else:
            # No pose from the tracks: the prior's error (a few cm, a degree) is searched over.
            grow = min(self._lost_frames, RELOCALISE_FRAMES) / RELOCALISE_FRAMES
            radius = RELOCALISE_RADIUS_PX * (1.0 + grow)
            levels, n_kf = p.lk_levels - 1, RELOCALISE_KEYFRAMES
            if not relocalising:
                ids, uv = ids[:0], uv[:0]  # too few to trust on their own
        # Every visible point is measured from its keyframe, the tracked ones too (a chain of
        # frame-to-frame LK drifts, a keyframe's patch does not); a tracked point no keyframe
        # saw alike keeps its tracked pixel.
        exclude = ids[:0] if coarse and SEARCH_TRACKED else ids
        s_ids, s_uv, considered = self._search_map(gray, X_coarse, exclude, radius, levels, n_kf)
        rest = ~np.isin(ids, s_ids)
        ids, uv = ids[rest], uv[rest]
        all_ids = np.concatenate([ids, s_ids]).astype(int)
        all_uv = np.concatenate([uv.reshape(-1, 2), s_uv.reshape(-1, 2)]).astype(np.float64)
        if len(all_ids) < need:
            return None, len(s_ids)
        pose = self._pnp(all_ids, all_uv, X_coarse, need)
        if pose is None or self._jumped(pose[0], X_prior):
            return None, len(s_ids)
        X_WC, mask, rms = pose
        used = all_ids[mask]
        rays, depth_sigma = self._depth_sigmas(used)
        if PRIOR_ATTITUDE_SIGMA_RAD > 0:
            X_WC = self._refine_with_attitude_prior(
                X_WC, self.points[used], all_uv[mask], X_prior[:3, :3]
            )
        sigmas = pose_fit_sigmas(
            X_WC,
            self.points[used],
            self.intrinsics,
            FIT_PIXEL_SIGMA_PX,
            PRIOR_ATTITUDE_SIGMA_RAD,
            rays,
            depth_sigma,
        )
        if not thin_pose_accepted(int(mask.sum()), sigmas[0], p.min_inliers, need):
            return None, len(s_ids)
        # The culling counters (only on a frame with a pose: a covered or blurred image says
        # nothing about the points).
        self.n_visible[considered] += 1
        self.n_visible[ids] += 1
        self.n_found[all_ids[mask]] += 1
        n_refound = int(np.sum(mask[len(ids) :]))
        return (X_WC, all_ids[mask], all_uv[mask], n_refound, rms, sigmas), len(s_ids)

    def _relocalise(self, t, gray, X_prior) -> VoFrameResult | None:
        """The kept map searched at the predicted pose; a "relocalised" result or None."""
        if not len(self.points):
            return None
        none = np.zeros(0, int)
        found, _ = self._locate(gray, X_prior, none, np.zeros((0, 2)), relocalising=True)
        if found is None:
            return None
        X_WC, ids, uv, n_refound, rms, sigmas = found
        self._lost_frames = 0
        self.n_relocalised += 1
        self.state = "tracking"
        self._init_kf = None
        self._plane = self._plane_last = None
        sigma = max(sigmas[0], self.params.position_sigma_m)
        self._set_posed((gray, X_WC, sigma, ids, uv))
        self.track_ids, self.track_uv = ids, uv.astype(np.float32)
        return VoFrameResult(
            t,
            "relocalised",
            X_WC=X_WC,
            n_refound=n_refound,
            n_inliers=len(ids),
            reprojection_rms_px=rms,
            inlier_ids=ids,
            fit_position_sigma_m=sigmas[0],
            fit_attitude_sigma_rad=sigmas[1],
        )

    def _tracking(self, t, gray, X_prior) -> VoFrameResult:
        p = self.params
        ids, uv = self._follow(gray, X_prior)
        n_tracked = len(ids)
        # While plane tracking the map comes back as from a loss (min_inliers, the wide search).
        relocalising = self._lost_frames > 0 or self._plane is not None
        found, n_searched = self._locate(gray, X_prior, ids, uv, relocalising=relocalising)
        if found is None:
            if PLANE_TRACKING and (not self._lost_frames or self._plane is not None):
                plane = self._track_plane(t, gray, X_prior, n_tracked)
                if plane is not None:
                    self._lost_frames = 0
                    # The map's tracks end here (the next frame searches the map afresh).
                    self._clear_candidates()
                    self.track_ids = np.zeros(0, dtype=int)
                    self.track_uv = np.zeros((0, 2), np.float32)
                    return plane
            return self._lost(t, n_tracked, n_searched)
        X_WC, ids, uv, n_refound, rms, sigmas = found
        self._plane = self._plane_last = None
        self._set_posed((gray, X_WC, max(sigmas[0], p.position_sigma_m), ids, uv))
        self._follow_candidates(gray, X_WC, X_prior)
        self.track_ids = ids
        self.track_uv = uv.astype(np.float32)
        status = "tracking"
        if self._lost_frames:
            status = "relocalised"
            self.n_relocalised += 1
            self._lost_frames = 0
        result = VoFrameResult(
            t,
            status,
            X_WC=X_WC,
            n_tracked=n_tracked,
            n_refound=n_refound,
            n_inliers=len(ids),
            reprojection_rms_px=rms,
            inlier_ids=ids,
            fit_position_sigma_m=sigmas[0],
            fit_attitude_sigma_rad=sigmas[1],
        )
        # A new keyframe (and new map points): far from every keyframe, or too few points
        # tracked (PTAM's distance rule; ORB-SLAM's: fewer than a fraction of the points the
        # newest keyframe observed).
        dist = min(np.linalg.norm(kf.X_WC[:3, 3] - X_WC[:3, 3]) for kf in self.keyframes)
        newest = len(self.keyframes[-1].obs_ids)
        few = len(ids) < max(p.keyframe_min_tracked, KEYFRAME_TRACKED_FRACTION * newest)
        if dist > p.keyframe_baseline_m or (few and dist > MIN_KEYFRAME_SPACING_M):
            result.new_keyframe = True
            result.n_new_points = self._add_keyframe(t, gray, X_WC, X_prior[:3, :3])
        return result

    def _set_posed(self, posed) -> None:
        """Records a frame posed on the map (see ``_last_posed``)."""
        if self._last_posed is not None:
            self._posed_before.append(self._last_posed)
        self._last_posed = posed

    def _plane_reference(self):
        """The frame a plane tracking starts from and its plane (:meth:`_view_plane`): the
        last posed frame, else the newest of those before it (:data:`PLANE_REFERENCE_FRAMES`)
        whose points give a plane; ``(posed, plane)`` or None."""
        if self._last_posed is None:
            return None
        for posed in (self._last_posed, *reversed(self._posed_before)):
            plane = self._view_plane(posed[1], posed[3])
            if plane is not None:
                return posed, plane
        return None

    def _view_plane(self, X_WC, ids):
        """The plane of the map points ``ids`` (those a pose of camera ``X_WC`` was fitted
        to): ``(n_W, d_W, distance std m, (N,) bool)``, or None where fewer than
        :data:`PLANE_MIN_POINTS` or than :data:`PLANE_MIN_FRACTION` of them lie within
        :data:`PLANE_TOLERANCE` of their median depth of one plane, or it is seen edge-on
        (more than 60 deg from the optical axis); the last item says which points lie on it.
        The distance's std is the larger of the points' RMS distance to the plane and their
        median depth std (:meth:`_depth_sigmas`): their errors are those of one map, not
        independent."""
        ids = np.asarray(ids, int)
        if len(ids) < PLANE_MIN_POINTS:
            return None
        _, depth = self._project(X_WC, self.points[ids])
        tolerance = PLANE_TOLERANCE * float(np.median(depth))
        fit = plane_tracking.fit_plane(self.points[ids], tolerance)
        if fit is None:
            return None
        n_W, d_W, inl, rms = fit
        if inl.sum() < max(PLANE_MIN_POINTS, PLANE_MIN_FRACTION * len(ids)):
            return None
        if abs(float(n_W @ X_WC[:3, 2])) < 0.5:
            return None
        _, depth_sigma = self._depth_sigmas(ids[inl])
        return n_W, d_W, max(rms, float(np.median(depth_sigma))), inl

    def _track_plane(self, t, gray, X_prior, n_tracked) -> VoFrameResult | None:
        """The pose from the image of a plane (:data:`PLANE_TRACKING`): the homography of the
        plane's region of the reference frame into this image, predicted from the last pose
        moved as ``X_prior`` moved since the last frame and refined by ECC
        (:func:`plane_tracking.align_homography`), then PnP on the reference's grid of textured
        pixels put on the plane and carried by the homography, refined with the attitude
        prior. Its position std combines the fit's (:func:`pose_fit_sigmas`, each grid point
        to ``FIT_PIXEL_SIGMA_PX``), the reference's (as reported with it: at least
        ``position_sigma_m``) and the plane distance's relative error times the distance moved
        from the reference (the homography's translation is known relative to that distance).
        A "plane" result, or None."""
        if self._plane is None:
            reference = self._plane_reference()
            if reference is None:
                return None
            (ref_gray, X_ref, sigma_ref, ref_ids, ref_uv), plane = reference
            n_W, d_W, d_sigma, on_plane = plane
            mask = plane_tracking.region_mask(ref_gray.shape, ref_uv[~on_plane])
            grid = plane_tracking.texture_grid(ref_gray, mask)
            if grid is None:
                return None
            self._plane = _PlaneReference(ref_gray, X_ref, n_W, d_W, d_sigma, sigma_ref, mask, grid)
        pr = self._plane
        # The prediction: the prior's attitude (the gyro's and gravity's, absolute: it holds the
        # attitude the homography alone lets drift), and the last position moved as the prior
        # moved since (the EKF follows these poses; where it is off them, its motion is still
        # the IMU's). The last plane pose if any (a frame it failed in has only the prior),
        # else the last tracked frame's.
        last = self._plane_last
        if last is None and self.prev_X_WC is not None and self._prev_prior is not None:
            last = (self.prev_X_WC, self._prev_prior)
        X_pred = X_prior.copy()
        if last is not None:
            X_pred[:3, 3] = last[0][:3, 3] + X_prior[:3, 3] - last[1][:3, 3]
        H0 = plane_tracking.plane_homography(self.K, pr.X_WC, X_pred, pr.n_W, pr.d_W)
        aligned = plane_tracking.align_homography(pr.gray, gray, H0, pr.mask)
        if aligned is None or aligned[1] < PLANE_MIN_CORRELATION:
            return None
        H, _ = aligned
        # One plane in view: every textured block of the image is explained by the homography
        # (an object off the plane, moved by parallax, is not).
        blocks = plane_tracking.block_correlations(pr.gray, gray, H, pr.mask)
        if np.isfinite(blocks).sum() < 2 or np.nanmin(blocks) < PLANE_MIN_CORRELATION:
            return None
        uv = plane_tracking.apply_homography(H, pr.grid)
        pts = plane_tracking.points_on_plane(self.intrinsics, pr.X_WC, pr.grid, pr.n_W, pr.d_W)
        inside = np.all(np.isfinite(uv), axis=1) & self.intrinsics.in_image(uv)
        inside &= np.all(np.isfinite(pts), axis=1)
        if inside.sum() < 4:
            return None
        pts, uv = pts[inside], uv[inside]
        X_CW0 = invert_pose(X_pred)
        rvec, _ = cv2.Rodrigues(X_CW0[:3, :3])
        tvec = X_CW0[:3, 3].reshape(3, 1).copy()
        ok, rvec, tvec = cv2.solvePnP(
            pts, uv, self.K, None, rvec, tvec, useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE
        )
        if not (ok and np.isfinite(rvec).all() and np.isfinite(tvec).all()):
            return None
        R_CW, _ = cv2.Rodrigues(rvec)
        X_WC = invert_pose(pose_from_rotation_translation(R_CW, tvec.reshape(3)))
        if PRIOR_ATTITUDE_SIGMA_RAD > 0:
            X_WC = self._refine_with_attitude_prior(X_WC, pts, uv, X_pred[:3, :3])
        if self._jumped(X_WC, X_pred):
            return None
        fit_p, fit_th = pose_fit_sigmas(
            X_WC, pts, self.intrinsics, FIT_PIXEL_SIGMA_PX, PRIOR_ATTITUDE_SIGMA_RAD
        )
        _, d_ref = plane_tracking.plane_in_camera(pr.X_WC, pr.n_W, pr.d_W)
        moved = float(np.linalg.norm(X_WC[:3, 3] - pr.X_WC[:3, 3]))
        sigma_p = math.sqrt(fit_p**2 + pr.sigma_m**2 + (pr.d_sigma_m / d_ref * moved) ** 2)
        if not sigma_p <= THIN_MAX_SIGMA_M:
            return None
        _, d_now = plane_tracking.plane_in_camera(X_WC, pr.n_W, pr.d_W)
        ratio = d_now / max(d_ref, 1e-9)
        overlap = self.intrinsics.in_image(
            plane_tracking.apply_homography(
                np.linalg.inv(H), plane_tracking.image_grid(self.intrinsics)
            )
        ).mean()
        if (
            overlap < PLANE_REANCHOR_OVERLAP
            or not 1.0 / PLANE_REANCHOR_SCALE < ratio < PLANE_REANCHOR_SCALE
        ):
            # The plane's region carried into this image: what it excludes (around the points
            # off the plane) is carried; what the reference did not see is the plane's.
            h, w = gray.shape
            excluded = cv2.warpPerspective(255 - pr.mask, H, (w, h), flags=cv2.INTER_NEAREST)
            mask = 255 - excluded
            grid = plane_tracking.texture_grid(gray, mask)
            if grid is not None:
                self._plane = _PlaneReference(
                    gray, X_WC, pr.n_W, pr.d_W, pr.d_sigma_m, sigma_p, mask, grid
                )
        self._plane_last = (X_WC, X_prior)
        self.n_plane_frames += 1
        return VoFrameResult(
            t,
            "plane",
            X_WC=X_WC,
            n_tracked=n_tracked,
            n_inliers=int(inside.sum()),
            fit_position_sigma_m=sigma_p,
            fit_attitude_sigma_rad=fit_th,
        )

    def _retriangulate(self, kf) -> int:
        """The map points a new keyframe observes, triangulated again from the keyframe they
        were first seen in and this one where that gives them a wider parallax (a longer
        baseline: a more accurate depth) and both reprojections fit; how many."""
        ids, uv = kf.obs_ids, kf.obs_uv
        n_done = 0
        for k in np.unique(self.anchor_kf[ids]):
            anchor = self.keyframes[int(k)]
            if anchor is kf:
                continue
            sel = self.anchor_kf[ids] == k
            sid = ids[sel]
            uv_a, uv_k = self.anchor_uv[sid], uv[sel]
            tri, better = self._triangulate(anchor.X_WC, kf.X_WC, uv_a, uv_k)
            better &= tri.parallax_rad > RETRIANGULATE_PARALLAX_GAIN * self.parallax_rad[sid]
            err = np.maximum(
                reprojection_error_px(tri.points_W, anchor.X_WC, self.intrinsics, uv_a),
                reprojection_error_px(tri.points_W, kf.X_WC, self.intrinsics, uv_k),
            )
            better &= err < self.params.pnp_threshold_px
            self.points[sid[better]] = tri.points_W[better]
            self.parallax_rad[sid[better]] = tri.parallax_rad[better]
            n_done += int(np.sum(better))
        return n_done

    def _add_keyframe(self, t, gray, X_WC, R_prior=None) -> int:
        p = self.params
        # Partner: the newest keyframe at least half the keyframe baseline away (enough
        # parallax to triangulate), else the farthest of the last few.
        partner = None
        recent = self.keyframes[-PARTNER_SEARCH:]
        for kf in reversed(recent):
            if np.linalg.norm(kf.X_WC[:3, 3] - X_WC[:3, 3]) >= 0.5 * p.keyframe_baseline_m:
                partner = kf
                break
        if partner is None:
            partner = max(recent, key=lambda kf: np.linalg.norm(kf.X_WC[:3, 3] - X_WC[:3, 3]))
        kf_new = self._stamped(
            _Kf(t, gray, X_WC.copy(), self.track_ids.copy(), self.track_uv.copy(), R_prior=R_prior)
        )
        self.keyframes.append(kf_new)
        k_new = len(self.keyframes) - 1
        self._retriangulate(kf_new)
        n_new = self._match_new_points(t, gray, X_WC, kf_new, k_new, partner)
        if len(self.track_ids) < p.keyframe_min_tracked:
            n_new += self._triangulate_candidates(kf_new, k_new)
        self._seed_candidates(gray, k_new)
        if n_new:
            if BUNDLE_ADJUSTMENT:
                self._bundle_adjust()
            else:
                self._refine_map()
        return n_new

    def _stamped(self, kf: _Kf) -> _Kf:
        """``kf`` with this frame's IMU integral and velocity (the inertial factors')."""
        if self._imu_now is not None:
            # This frame's own arrays (process copies them); v_W is replaced, never changed.
            kf.imu_W, kf.v_W, kf.v_prior = self._imu_now, self._v_now, self._v_now
        return kf

    def _inertial_chain(self, free_kf: np.ndarray) -> InertialChain | None:
        """The IMU's factors between the newest keyframes (:data:`INERTIAL_WINDOW_S`; an
        interval longer than :data:`INERTIAL_MAX_INTERVAL_S`, or a keyframe without the IMU's
        integral, ends the chain), or None where fewer than three or none free."""
        kfs = self.keyframes
        nodes: list[int] = []
        for k in range(len(kfs) - 1, -1, -1):
            kf = kfs[k]
            if kf.imu_W is None or kfs[-1].time_s - kf.time_s > INERTIAL_WINDOW_S:
                break
            if nodes and not 0.0 < kfs[nodes[-1]].time_s - kf.time_s <= INERTIAL_MAX_INTERVAL_S:
                break
            nodes.append(k)
        nodes.reverse()
        if len(nodes) < 3 or not np.any(free_kf[nodes]):
            return None
        m = np.array([kfs[k].imu_W for k in nodes])
        dt = np.diff([kfs[k].time_s for k in nodes])
        v_imu, p_imu = m[:, :3], m[:, 3:]
        q = INERTIAL_ACCEL_SIGMA
        v_prior = np.array([kfs[k].v_prior for k in nodes])
        speed = np.linalg.norm(v_prior, axis=1)
        return InertialChain(
            nodes=np.array(nodes),
            dp_W=p_imu[1:] - p_imu[:-1] - v_imu[:-1] * dt[:, None],
            dv_W=v_imu[1:] - v_imu[:-1],
            dt_s=dt,
            sigma_p_m=np.hypot(0.5 * q * dt**2, INERTIAL_POSITION_SIGMA_M),
            sigma_v_m_per_s=np.hypot(q * dt, INERTIAL_VELOCITY_SIGMA_M_PER_S),
            v_W=np.array([kfs[k].v_W for k in nodes]),
            body_origin_C=self.body_origin_C,
            accel_offset_sigma=INERTIAL_OFFSET_SIGMA,
            v_prior_W=v_prior,
            v_prior_sigma=np.hypot(
                INERTIAL_VELOCITY_PRIOR_SIGMA_M_PER_S, INERTIAL_VELOCITY_PRIOR_FRACTION * speed
            ),
        )

    def _bundle_adjust(self) -> None:
        """The local bundle adjustment at a new keyframe (:data:`BUNDLE_ADJUSTMENT`): the
        window's keyframes and their points refined jointly; observations whose reprojection
        error then exceeds ``pnp_threshold_px`` are dropped from their keyframe, and the
        points' parallax is updated from all their rays. Not applied where it would move a
        keyframe by more than the tracking's jump bound."""
        kfs = self.keyframes
        if len(kfs) < 3 or not len(self.points):
            return
        free_k = [k for k in range(len(kfs)) if not kfs[k].fixed][-BA_WINDOW_KEYFRAMES:]
        if not free_k:
            return
        free_kf = np.zeros(len(kfs), bool)
        free_kf[free_k] = True
        chain = None
        if self.params.inertial_bundle_adjustment:
            chain = self._inertial_chain(free_kf)
        free_pt = np.zeros(len(self.points), bool)
        for k in free_k:
            free_pt[kfs[k].obs_ids] = True
        obs_kf = np.concatenate([np.full(len(kf.obs_ids), k) for k, kf in enumerate(kfs)])
        obs_pt = np.concatenate([kf.obs_ids for kf in kfs])
        obs_uv = np.vstack([kf.obs_uv for kf in kfs]).astype(np.float64)
        sel = free_pt[obs_pt]
        obs_kf, obs_pt, obs_uv = obs_kf[sel], obs_pt[sel], obs_uv[sel]
        # Only points whose rays are apart (parallax) are refined: along a ray the depth of a
        # point seen from nearly one direction is free, and would go where the noise takes it.
        free_pt &= self._well_conditioned(obs_kf, obs_pt, obs_uv)
        sel = free_pt[obs_pt]
        obs_kf, obs_pt, obs_uv = obs_kf[sel], obs_pt[sel], obs_uv[sel]
        if np.sum(~free_kf[obs_kf]) < BA_MIN_FIXED_OBSERVATIONS:
            free_kf[free_k[:2]] = False
            if not np.any(free_kf):
                return
        R_WC = np.array([kf.X_WC[:3, :3] for kf in kfs])
        c_W = np.array([kf.X_WC[:3, 3] for kf in kfs])
        res = bundle_adjust(
            R_WC,
            c_W,
            self.points,
            obs_kf,
            obs_pt,
            obs_uv,
            free_kf,
            free_pt,
            self.K,
            sigma_px=BA_SIGMA_PX,
            huber_px=BA_HUBER_PX,
            iterations=BA_ITERATIONS,
            R_WC_prior=np.array([kf.R_prior for kf in kfs]),
            rotation_prior_sigma_rad=PRIOR_ATTITUDE_SIGMA_RAD,
            inertial=chain,
        )
        if not res.iterations:
            return
        new_X = [pose_from_rotation_translation(res.R_WC[k], res.c_W[k]) for k in range(len(kfs))]
        if any(self._jumped(new_X[k], kfs[k].X_WC) for k in np.nonzero(free_kf)[0]):
            return
        for k in np.nonzero(free_kf)[0]:
            kfs[k].X_WC = new_X[k]
        if chain is not None:
            for k, v in zip(chain.nodes, res.v_W, strict=True):
                kfs[k].v_W = v
        self.points = res.points_W
        # Observations the refined map does not explain are dropped; the parallax of the
        # refined points is that of all their rays (twice the widest from their mean).
        for kf in kfs:
            if not len(kf.obs_ids):
                continue
            err = reprojection_error_px(
                self.points[kf.obs_ids], kf.X_WC, self.intrinsics, kf.obs_uv
            )
            keep = err < self.params.pnp_threshold_px
            kf.obs_ids, kf.obs_uv = kf.obs_ids[keep], kf.obs_uv[keep]
        self._update_parallax(np.nonzero(free_pt)[0])

    def _well_conditioned(self, obs_kf, obs_pt, obs_uv) -> np.ndarray:
        """(N,) bool: the map points whose observations' rays are apart, the smallest
        eigenvalue of the sum of their projectors ``I - d d^T`` above
        :data:`REFINE_MIN_CONDITION` times the largest."""
        kfs = self.keyframes
        R = np.array([kf.X_WC[:3, :3] for kf in kfs])[obs_kf]
        rays_C = np.column_stack((self.intrinsics.normalize(obs_uv), np.ones(len(obs_uv))))
        d = np.einsum("nij,nj->ni", R, rays_C)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        A = np.zeros((len(self.points), 3, 3))
        np.add.at(A, obs_pt, np.eye(3)[None] - d[:, :, None] * d[:, None, :])
        ok = np.zeros(len(self.points), bool)
        idx = np.unique(obs_pt)
        ev = np.linalg.eigvalsh(A[idx])
        ok[idx] = ev[:, 0] > REFINE_MIN_CONDITION * ev[:, 2]
        return ok

    def _update_parallax(self, idx) -> None:
        """The parallax of map points ``idx``: at least twice the widest angle of a keyframe
        ray observing them from their rays' mean direction (exact for two rays)."""
        kfs = self.keyframes
        ids = np.concatenate([kf.obs_ids for kf in kfs])
        which = np.concatenate([np.full(len(kf.obs_ids), k) for k, kf in enumerate(kfs)])
        on = np.zeros(len(self.points), bool)
        on[idx] = True
        sel = on[ids]
        ids, which = ids[sel], which[sel]
        if not len(ids):
            return
        centres = np.array([kf.X_WC[:3, 3] for kf in kfs])
        d = self.points[ids] - centres[which]
        d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
        widest = _widest_parallax(d, ids, len(self.points))
        self.parallax_rad[idx] = np.maximum(self.parallax_rad[idx], widest[idx])

    def _match_new_points(self, t, gray, X_WC, kf_new, k_new, partner) -> int:
        """New map points: the new keyframe's corners (away from the tracked points and the
        candidates) matched into the partner keyframe and triangulated; how many."""
        p = self.params
        corners = self._detect(gray, exclude_uv=self.track_uv)
        if len(corners) < self._match.min_matches:
            return 0
        _, depth = self._project(X_WC, self.points[self.track_ids])
        depth_prior = float(np.median(depth)) if len(depth) else DEFAULT_DEPTH_M
        kf1 = Keyframe(time_s=t, gray=gray, X_WC=X_WC, corners=corners)
        kf2 = Keyframe(time_s=partner.time_s, gray=partner.gray, X_WC=partner.X_WC)
        match = match_keyframes(
            kf1,
            kf2,
            self.intrinsics,
            self._match,
            corner_depths_m=np.full(len(corners), max(depth_prior, 0.2)),
        )
        if not match.ok:
            return 0
        uv1, uv2 = match.uv_1, match.uv_2
        tri, keep = self._triangulate(X_WC, partner.X_WC, uv1, uv2)
        pts, par, uv1, uv2 = tri.points_W[keep], tri.parallax_rad[keep], uv1[keep], uv2[keep]
        if not len(pts):
            return 0
        err = np.maximum(
            reprojection_error_px(pts, X_WC, self.intrinsics, uv1),
            reprojection_error_px(pts, partner.X_WC, self.intrinsics, uv2),
        )
        good = err < p.pnp_threshold_px
        pts, par, uv1, uv2 = pts[good], par[good], uv1[good], uv2[good]
        ids = self._add_points(pts, k_new, uv1, par)
        kf_new.obs_ids = np.concatenate([kf_new.obs_ids, ids])
        kf_new.obs_uv = np.vstack([kf_new.obs_uv, uv1.astype(np.float32)])
        partner.obs_ids = np.concatenate([partner.obs_ids, ids])
        partner.obs_uv = np.vstack([partner.obs_uv, uv2.astype(np.float32)])
        self.track_ids = np.concatenate([self.track_ids, ids])
        self.track_uv = np.vstack([self.track_uv, uv1.astype(np.float32)])
        return len(pts)

    def _refine_map(self) -> None:
        """A poor man's bundle adjustment at each new keyframe, :data:`REFINE_ITERATIONS`
        rounds of: every map point seen by two keyframes or more triangulated from all its
        keyframe observations (the midpoint of the rays, weighted by inverse squared range:
        a least-squares fit of the angular errors); then every keyframe pose but the
        initialisations' (the gauge: pose and metric scale) refined by Levenberg-Marquardt on
        its observations. Observations whose reprojection error exceeds
        ``pnp_threshold_px`` are dropped from their keyframe."""
        kfs = self.keyframes
        if len(kfs) < 3 or not len(self.points):
            return
        for _ in range(REFINE_ITERATIONS):
            ids = np.concatenate([kf.obs_ids for kf in kfs])
            uv = np.vstack([kf.obs_uv for kf in kfs]).astype(np.float64)
            which = np.concatenate([np.full(len(kf.obs_ids), k) for k, kf in enumerate(kfs)])
            centres = np.array([kf.X_WC[:3, 3] for kf in kfs])
            rotations = np.array([kf.X_WC[:3, :3] for kf in kfs])
            rays_C = np.column_stack((self.intrinsics.normalize(uv), np.ones(len(uv))))
            d = np.einsum("nij,nj->ni", rotations[which], rays_C)
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            c = centres[which]
            rng = np.linalg.norm(self.points[ids] - c, axis=1)
            w = 1.0 / np.maximum(rng, 0.1) ** 2
            P = np.eye(3)[None] - d[:, :, None] * d[:, None, :]
            A = np.zeros((len(self.points), 3, 3))
            b = np.zeros((len(self.points), 3))
            np.add.at(A, ids, w[:, None, None] * P)
            np.add.at(b, ids, w[:, None] * np.einsum("nij,nj->ni", P, c))
            count = np.bincount(ids, minlength=len(self.points))
            solve = count >= 2
            # Well conditioned only with rays apart (parallax): the smallest eigenvalue of A
            # relative to the largest.
            ev = np.linalg.eigvalsh(A[solve])
            good = ev[:, 0] > REFINE_MIN_CONDITION * ev[:, 2]
            idx = np.nonzero(solve)[0][good]
            new = np.linalg.solve(A[idx], b[idx][:, :, None])[:, :, 0]
            old_points = self.points[idx].copy()
            self.points[idx] = new
            # Depth check: every observation in front of its camera, else keep the old point.
            depth = np.einsum("ni,ni->n", self.points[ids] - c, rotations[which][:, :, 2])
            behind = np.zeros(len(self.points), bool)
            behind[ids[depth <= 0.1]] = True
            back = behind[idx]
            self.points[idx[back]] = old_points[back]
            # The parallax of the points triangulated from all their rays: twice the widest
            # angle of a ray from their mean (exact for two rays).
            widest = _widest_parallax(d, ids, len(self.points))
            moved = idx[~back]
            self.parallax_rad[moved] = np.maximum(self.parallax_rad[moved], widest[moved])
            # Motion-only refinement of the keyframes that do not hold the gauge.
            for kf in kfs:
                if kf.fixed or len(kf.obs_ids) < self.params.min_inliers:
                    continue
                X_CW = invert_pose(kf.X_WC)
                rvec, _ = cv2.Rodrigues(X_CW[:3, :3])
                tvec = X_CW[:3, 3].reshape(3, 1).copy()
                obj = self.points[kf.obs_ids].astype(np.float64)
                img = kf.obs_uv.astype(np.float64)
                rvec, tvec = cv2.solvePnPRefineLM(obj, img, self.K, None, rvec, tvec)
                if not (np.isfinite(rvec).all() and np.isfinite(tvec).all()):
                    continue  # diverged (as in _pnp): the keyframe keeps its pose
                R_CW, _ = cv2.Rodrigues(rvec)
                X = np.eye(4)
                X[:3, :3] = R_CW
                X[:3, 3] = tvec.reshape(3)
                X_WC = invert_pose(X)
                if not self._jumped(X_WC, kf.X_WC):
                    kf.X_WC = X_WC
                err = reprojection_error_px(obj, kf.X_WC, self.intrinsics, img)
                keep = err < self.params.pnp_threshold_px
                kf.obs_ids, kf.obs_uv = kf.obs_ids[keep], kf.obs_uv[keep]
