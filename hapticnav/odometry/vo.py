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
  (USAC MAGSAC++) and ``cv2.recoverPose`` give the rotation and the direction of the
  translation; its length is the EKF's displacement (the metric scale). The tracked corners
  are triangulated (:func:`hapticnav.perception.triangulation.triangulate_rays`,
  :func:`~hapticnav.perception.triangulation.filter_points`) into the first map points.
- **Tracking**. Each frame, the map points tracked in the previous frame are followed by LK,
  starting at their projection with the EKF's predicted pose; map points not tracked any more
  but projecting into the image are *re-found* by LK from the keyframe they were created in
  (so returning to a mapped place re-uses the old points: no drift accumulates there). The
  pose is ``cv2.solvePnPRansac`` against the 3-D points, refined by Levenberg-Marquardt on the
  inliers (``cv2.solvePnPRefineLM``).
- **Mapping**. A new keyframe is taken when the camera is ``keyframe_baseline_m`` from every
  keyframe or fewer than ``keyframe_min_tracked`` points are tracked. New corners (away from
  the tracked ones) are matched into the previous keyframe with
  :func:`hapticnav.perception.matching.match_keyframes` (LK + USAC + the known-pose gate) and
  triangulated with the two VO poses.
- **Loss, relocalisation and re-initialisation**. Fewer than ``min_inliers`` PnP inliers, or
  a pose that jumps more than 0.5 m / 20 deg from the prediction, is a loss: the frame reports
  ``lost`` (no pose). As PTAM does, the VO first tries to relocalise against its map (map
  points re-found from the nearest keyframes at the EKF's predicted pose; a success reports
  ``relocalised``); after :data:`RELOCALISE_FRAMES` failed frames it drops the map and
  re-initialises as above. Counted in :attr:`MonocularVO.n_lost`,
  :attr:`MonocularVO.n_relocalised` and :attr:`MonocularVO.n_initialisations`; never silent.

No bundle adjustment (PTAM's mapping thread): the map points keep their triangulated positions.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import cv2
import numpy as np

from hapticnav.common.rotation import rotation_angle_rad
from hapticnav.odometry.params import VisualOdometryParams
from hapticnav.perception.camera_model import CameraIntrinsics, invert_pose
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
}
#: Largest jump from the predicted pose a tracked pose may make (else: lost), m and rad.
MAX_JUMP_M = 0.5
MAX_JUMP_RAD = math.radians(20.0)
#: Keyframes searched for map points to re-find, per frame (the nearest ones), and when
#: few points are tracked (or relocalising).
REFIND_KEYFRAMES = 3
REFIND_KEYFRAMES_FEW = 8
#: Frames after a loss during which the VO tries to relocalise against its map before it
#: drops the map and re-initialises (0.5 s at 30 Hz).
RELOCALISE_FRAMES = 15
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

    @property
    def has_pose(self) -> bool:
        return self.X_WC is not None


class _Kf:
    __slots__ = ("time_s", "gray", "X_WC")

    def __init__(self, time_s, gray, X_WC):
        self.time_s, self.gray, self.X_WC = time_s, gray, X_WC


class MonocularVO:
    """The visual odometry (see the module docstring).

    Args:
        intrinsics: the camera's pinhole intrinsics (images must have its size).
        params: scenario ``odometry.visual_odometry``.
    """

    def __init__(self, intrinsics: CameraIntrinsics, params: VisualOdometryParams | None = None):
        if not isinstance(intrinsics, CameraIntrinsics):
            raise ValueError(f"intrinsics must be CameraIntrinsics; got {type(intrinsics)}")
        self.params = params if params is not None else VisualOdometryParams()
        self.params.validate("visual_odometry")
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
        self.n_frames = 0
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Drops the map: the next frame starts a new initialisation."""
        self.state = "uninitialised"
        self.keyframes: list[_Kf] = []
        self.points = np.zeros((0, 3))
        self.anchor_kf = np.zeros(0, dtype=int)
        self.anchor_uv = np.zeros((0, 2), np.float32)
        self.track_ids = np.zeros(0, dtype=int)
        self.track_uv = np.zeros((0, 2), np.float32)
        self.prev_gray = None
        self.prev_X_WC = None
        self._init_uv0 = None
        self._init_uv = None
        self._lost_frames = 0

    @property
    def n_landmarks(self) -> int:
        return len(self.points)

    @property
    def n_keyframes(self) -> int:
        return len(self.keyframes)

    # ------------------------------------------------------------------ helpers
    def _track(self, img0, img1, uv0, guess, fb_max):
        """LK ``uv0`` (N, 2) from img0 into img1 starting at ``guess``; (uv1, ok)."""
        if len(uv0) == 0:
            return np.zeros((0, 2), np.float32), np.zeros(0, bool)
        p0 = uv0.reshape(-1, 1, 2).astype(np.float32)
        g = guess.reshape(-1, 1, 2).astype(np.float32).copy()
        g[..., 0] = np.clip(g[..., 0], 0, self.intrinsics.width - 1)
        g[..., 1] = np.clip(g[..., 1], 0, self.intrinsics.height - 1)
        p1, st, _ = cv2.calcOpticalFlowPyrLK(
            img0, img1, p0, g, flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **self._lk
        )
        p0b, st2, _ = cv2.calcOpticalFlowPyrLK(
            img1, img0, p1, p0.copy(), flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **self._lk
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
    def process(self, time_s: float, gray: np.ndarray, X_WC_prior: np.ndarray) -> VoFrameResult:
        """Processes one grayscale frame captured at ``time_s`` with the EKF's pose prior.

        Args:
            time_s: capture time, s.
            gray: uint8 (H, W) image of the intrinsics' size.
            X_WC_prior: 4x4 camera pose predicted by the EKF at the capture time (used for
                the LK starting guesses, the initial keyframe's pose and the metric scale).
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
        if self.state == "uninitialised":
            result = self._start(time_s, gray, X_prior)
        elif self.state == "initialising":
            result = self._initialise(time_s, gray, X_prior)
        else:
            result = self._tracking(time_s, gray, X_prior)
        self.prev_gray = gray
        if result.X_WC is not None:
            self.prev_X_WC = result.X_WC
        else:
            self.prev_X_WC = X_prior
        result.ms = 1e3 * (time.perf_counter() - start)
        return result

    def _start(self, t, gray, X_prior) -> VoFrameResult:
        corners = self._detect(gray)
        if len(corners) < 2 * self.params.min_inliers:
            return VoFrameResult(t, "uninitialised", n_tracked=len(corners))
        self.keyframes = [_Kf(t, gray, X_prior.copy())]
        self._init_uv0 = corners.astype(np.float32)
        self._init_uv = corners.astype(np.float32).copy()
        self.state = "initialising"
        return VoFrameResult(t, "static", X_WC=X_prior.copy(), n_tracked=len(corners), static=True)

    def _initialise(self, t, gray, X_prior) -> VoFrameResult:
        p = self.params
        kf0 = self.keyframes[0]
        guess = predict_pixels(
            self.intrinsics, self.prev_X_WC, X_prior, self._init_uv, DEFAULT_DEPTH_M
        )
        uv, ok = self._track(self.prev_gray, gray, self._init_uv, guess, p.fb_max_error_px)
        self._init_uv0, self._init_uv = self._init_uv0[ok], uv[ok].astype(np.float32)
        n = len(self._init_uv)
        if n < 2 * p.min_inliers:
            self.reset()  # too few corners survived: start again from the next frame
            return VoFrameResult(t, "initialising", n_tracked=n)
        R_C1C0, residual = self._rotation_only(self._init_uv0, self._init_uv)
        if residual < self._static_threshold_px:
            # No translation: the camera only rotated (a vehicle rocking on the floor).
            X_WC = kf0.X_WC.copy()
            X_WC[:3, :3] = kf0.X_WC[:3, :3] @ R_C1C0.T
            return VoFrameResult(t, "static", X_WC=X_WC, n_tracked=n, static=True)
        baseline = float(np.linalg.norm(X_prior[:3, 3] - kf0.X_WC[:3, 3]))
        if baseline < p.init_baseline_m:
            return VoFrameResult(t, "initialising", n_tracked=n)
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
            return VoFrameResult(t, "initialising", n_tracked=n)
        _, R, t_dir, mask = cv2.recoverPose(E, xn0, xn1, np.eye(3), mask=mask)
        inl = mask.reshape(-1).astype(bool)
        X_C1C0 = np.eye(4)
        X_C1C0[:3, :3] = R
        X_C1C0[:3, 3] = t_dir.reshape(3) * baseline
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
        pts = tri.points_W[keep]
        uv0, uv1 = self._init_uv0[inl][keep], self._init_uv[inl][keep]
        if len(pts):
            err = np.maximum(
                reprojection_error_px(pts, kf0.X_WC, self.intrinsics, uv0),
                reprojection_error_px(pts, X_WC1, self.intrinsics, uv1),
            )
            good = err < p.pnp_threshold_px
            pts, uv0, uv1 = pts[good], uv0[good], uv1[good]
        if len(pts) < 2 * p.min_inliers:
            return VoFrameResult(t, "initialising", n_tracked=n)
        self.keyframes.append(_Kf(t, gray, X_WC1.copy()))
        self.points = pts.copy()
        self.anchor_kf = np.zeros(len(pts), dtype=int)
        self.anchor_uv = uv0.astype(np.float32)
        self.track_ids = np.arange(len(pts))
        self.track_uv = uv1.astype(np.float32)
        self.state = "tracking"
        self.n_initialisations += 1
        return VoFrameResult(
            t,
            "initialised",
            X_WC=X_WC1,
            n_tracked=n,
            n_inliers=len(pts),
            new_keyframe=True,
            n_new_points=len(pts),
        )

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
        # PTAM-like recovery: keep the map and try to relocalise against it (re-finding map
        # points from the nearest keyframes at the EKF's predicted pose) for a few frames;
        # only then drop it and re-initialise.
        if self._lost_frames == 0:
            self.n_lost += 1
        self._lost_frames += 1
        self.track_ids = np.zeros(0, dtype=int)
        self.track_uv = np.zeros((0, 2), np.float32)
        if self._lost_frames > RELOCALISE_FRAMES:
            self.reset()
        return VoFrameResult(
            t, "lost", n_tracked=n_tracked, n_refound=n_refound, n_inliers=n_inliers
        )

    def _tracking(self, t, gray, X_prior) -> VoFrameResult:
        p = self.params
        # 1. Follow the tracked map points from the previous frame.
        ids = self.track_ids
        guess, _ = self._project(X_prior, self.points[ids])
        bad = ~np.all(np.isfinite(guess), axis=1)
        guess[bad] = self.track_uv[bad]
        uv, ok = self._track(self.prev_gray, gray, self.track_uv, guess, p.fb_max_error_px)
        ids, uv = ids[ok], uv[ok]
        n_tracked = len(ids)
        # 2. Re-find map points that project into the image but are not tracked.
        refound_ids, refound_uv = self._refind(gray, X_prior, ids)
        all_ids = np.concatenate([ids, refound_ids]).astype(int)
        all_uv = np.concatenate([uv.reshape(-1, 2), refound_uv.reshape(-1, 2)]).astype(np.float64)
        if len(all_ids) < p.min_inliers:
            return self._lost(t, n_tracked, len(refound_ids))
        # 3. Pose by PnP + RANSAC against the 3-D points, from the predicted pose.
        X_CW0 = invert_pose(X_prior)
        rvec0, _ = cv2.Rodrigues(X_CW0[:3, :3])
        tvec0 = X_CW0[:3, 3].reshape(3, 1).copy()
        obj = self.points[all_ids].astype(np.float64)
        found, rvec, tvec, inliers = cv2.solvePnPRansac(
            obj,
            all_uv,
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
        if not found or inliers is None or len(inliers) < p.min_inliers:
            return self._lost(
                t, n_tracked, len(refound_ids), 0 if inliers is None else len(inliers)
            )
        inl = inliers.reshape(-1)
        rvec, tvec = cv2.solvePnPRefineLM(obj[inl], all_uv[inl], self.K, None, rvec, tvec)
        R_CW, _ = cv2.Rodrigues(rvec)
        X_CW = np.eye(4)
        X_CW[:3, :3] = R_CW
        X_CW[:3, 3] = tvec.reshape(3)
        X_WC = invert_pose(X_CW)
        jump = np.linalg.norm(X_WC[:3, 3] - X_prior[:3, 3])
        if jump > MAX_JUMP_M or rotation_angle_rad(X_WC[:3, :3], X_prior[:3, :3]) > MAX_JUMP_RAD:
            return self._lost(t, n_tracked, len(refound_ids), len(inl))
        err = reprojection_error_px(obj[inl], X_WC, self.intrinsics, all_uv[inl])
        rms = float(np.sqrt(np.mean(err**2)))
        self.track_ids = all_ids[inl]
        self.track_uv = all_uv[inl].astype(np.float32)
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
            n_refound=len(refound_ids),
            n_inliers=len(inl),
            reprojection_rms_px=rms,
        )
        # 4. A new keyframe (and new map points) when far from all keyframes or few tracks.
        dist = min(np.linalg.norm(kf.X_WC[:3, 3] - X_WC[:3, 3]) for kf in self.keyframes)
        few = len(inl) < p.keyframe_min_tracked and dist > MIN_KEYFRAME_SPACING_M
        if dist > p.keyframe_baseline_m or few:
            result.new_keyframe = True
            result.n_new_points = self._add_keyframe(t, gray, X_WC)
        return result

    def _refind(self, gray, X_prior, tracked_ids):
        empty = (np.zeros(0, int), np.zeros((0, 2), np.float32))
        if not len(self.points):
            return empty
        candidate = np.ones(len(self.points), bool)
        candidate[tracked_ids] = False
        uv, depth = self._project(X_prior, self.points)
        with np.errstate(invalid="ignore"):
            candidate &= (depth > 0.1) & (depth < self.params.max_depth_m)
            candidate &= self.intrinsics.in_image(uv, margin_px=10.0)
        if not np.any(candidate):
            return empty
        p_now = X_prior[:3, 3]
        kf_dist = np.array([np.linalg.norm(kf.X_WC[:3, 3] - p_now) for kf in self.keyframes])
        n_kf = REFIND_KEYFRAMES
        if len(tracked_ids) < self.params.keyframe_min_tracked:
            n_kf = REFIND_KEYFRAMES_FEW
        near = set(np.argsort(kf_dist)[:n_kf].tolist())
        out_ids, out_uv = [], []
        for k in near:
            sel = np.nonzero(candidate & (self.anchor_kf == k))[0]
            if not len(sel):
                continue
            found, ok = self._track(
                self.keyframes[k].gray,
                gray,
                self.anchor_uv[sel],
                uv[sel],
                1.5 * self.params.fb_max_error_px,
            )
            ok &= np.linalg.norm(found - uv[sel], axis=1) < 40.0
            out_ids.append(sel[ok])
            out_uv.append(found[ok])
        if not out_ids:
            return empty
        return np.concatenate(out_ids), np.concatenate(out_uv).astype(np.float32)

    def _add_keyframe(self, t, gray, X_WC) -> int:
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
        self.keyframes.append(_Kf(t, gray, X_WC.copy()))
        k_new = len(self.keyframes) - 1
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
        tri = triangulate_rays(
            X_WC, partner.X_WC, self.intrinsics.normalize(uv1), self.intrinsics.normalize(uv2)
        )
        keep = filter_points(tri, self._tri)
        pts, uv1, uv2 = tri.points_W[keep], uv1[keep], uv2[keep]
        if not len(pts):
            return 0
        err = np.maximum(
            reprojection_error_px(pts, X_WC, self.intrinsics, uv1),
            reprojection_error_px(pts, partner.X_WC, self.intrinsics, uv2),
        )
        good = err < p.pnp_threshold_px
        pts, uv1 = pts[good], uv1[good]
        n0 = len(self.points)
        self.points = np.vstack([self.points, pts])
        self.anchor_kf = np.concatenate([self.anchor_kf, np.full(len(pts), k_new)])
        self.anchor_uv = np.vstack([self.anchor_uv, uv1.astype(np.float32)])
        self.track_ids = np.concatenate([self.track_ids, np.arange(n0, n0 + len(pts))])
        self.track_uv = np.vstack([self.track_uv, uv1.astype(np.float32)])
        return len(pts)
