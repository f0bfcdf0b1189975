"""Plane tracking: a camera pose from the image of a plane (plain numpy/OpenCV, no Drake).

Close to a flat picture the camera sees a few magnified shapes with a handful of corners:
too few for PnP on map points, but their edges fill the image. The image of a plane in two
cameras is related by a homography (Hartley & Zisserman, Multiple View Geometry, 13.1): for a
plane ``n_r . x_r = d_r`` in the reference camera's frame, a reference pixel ``u_r`` is seen
at ``u_c ~ K (R_cr + t_cr n_r^T / d_r) K^-1 u_r``. With the plane known (fitted to the VO's
map points) the homography is predicted from the EKF's attitude and motion, refined by direct
alignment of the plane's region of the two images (Evangelidis & Psarakis' ECC,
``cv2.findTransformECC``, on a two-level image pyramid, every pixel weighing: edges, not
corners, carry it), checked block by block (one homography explains one plane: what is off it
moves by parallax), and the current pose solved by PnP on reference pixels spread over the
region's texture, put on the plane and carried into the current image by the homography. The
VO's use of it: :meth:`hapticnav.odometry.vo.MonocularVO._track_plane`.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from hapticnav.perception.camera_model import CameraIntrinsics

#: Downscale factors of the alignment's pyramid, coarse first (1/4, then 1/2 resolution).
ALIGN_SCALES = (4, 2)
#: ECC iterations and convergence threshold per pyramid level.
ALIGN_ITERATIONS = 15
ALIGN_EPS = 1e-3
#: Gaussian smoothing of both images inside ECC (kernel size, px at each level).
ALIGN_BLUR_PX = 3
#: A pixel is texture where its gradient (Sobel, at 1/4 resolution) exceeds this, gray levels.
TEXTURE_GRADIENT = 40.0
#: Reference pixels on a grid of this many per side over the textured part of the image,
#: within this fraction of the image's size from its borders.
GRID_SIDE = 4
GRID_MARGIN = 0.1
#: A block of the planarity check needs this std of gray levels (else it is plain: noise).
BLOCK_MIN_STD = 12.0
#: The plane's region of the reference image excludes discs of this radius (a fraction of the
#: image's width) around the map points off the plane.
REGION_MARGIN = 0.08


def plane_in_camera(X_WC: np.ndarray, n_W: np.ndarray, d_W: float) -> tuple[np.ndarray, float]:
    """The plane ``n_W . p = d_W`` (unit ``n_W``) in the frame of camera ``X_WC``:
    ``(n_C, d_C)`` with ``n_C . p_C = d_C`` and ``d_C > 0`` (the camera's distance to it)."""
    n_C = X_WC[:3, :3].T @ n_W
    d_C = float(d_W - n_W @ X_WC[:3, 3])
    if d_C < 0:
        n_C, d_C = -n_C, -d_C
    return n_C, d_C


def plane_homography(K, X_WC_ref, X_WC_cur, n_W, d_W) -> np.ndarray:
    """The 3x3 homography taking the pixels of the plane ``n_W . p = d_W`` in camera
    ``X_WC_ref`` to its pixels in camera ``X_WC_cur`` (normalised: ``H[2, 2] = 1``)."""
    n_r, d_r = plane_in_camera(X_WC_ref, n_W, d_W)
    R_cr = X_WC_cur[:3, :3].T @ X_WC_ref[:3, :3]
    t_cr = X_WC_cur[:3, :3].T @ (X_WC_ref[:3, 3] - X_WC_cur[:3, 3])
    H = K @ (R_cr + np.outer(t_cr, n_r) / max(d_r, 1e-9)) @ np.linalg.inv(K)
    return H / H[2, 2]


def fit_plane(points_W: np.ndarray, tolerance_m: float, iterations: int = 60):
    """A plane through most of ``points_W`` (N, 3): RANSAC on triples (a fixed seed: the same
    points give the same plane), then least squares on the points within ``tolerance_m``.
    Returns ``(n_W, d_W, inlier mask, rms m)`` or None (fewer than three points, or all
    collinear)."""
    pts = np.asarray(points_W, float)
    if len(pts) < 3:
        return None
    rng = np.random.default_rng(0)
    best = None
    for _ in range(iterations):
        a, b, c = pts[rng.choice(len(pts), 3, replace=False)]
        n = np.cross(b - a, c - a)
        norm = np.linalg.norm(n)
        if norm < 1e-9:
            continue
        n /= norm
        inl = np.abs(pts @ n - n @ a) < tolerance_m
        if best is None or inl.sum() > best.sum():
            best = inl
    if best is None or best.sum() < 3:
        return None
    q = pts[best]
    centre = q.mean(axis=0)
    _, s, Vt = np.linalg.svd(q - centre)
    if s[1] < 1e-6 * max(s[0], 1e-12):
        return None
    n = Vt[2]
    d = float(n @ centre)
    dist = np.abs(pts @ n - d)
    inl = dist < tolerance_m
    return n, d, inl, float(np.sqrt(np.mean(dist[inl] ** 2)))


def _downscale(gray, factor):
    return cv2.resize(gray, None, fx=1.0 / factor, fy=1.0 / factor, interpolation=cv2.INTER_AREA)


def _scaled(H, factor):
    """A full-resolution homography at ``1 / factor`` resolution."""
    S = np.diag([1.0 / factor, 1.0 / factor, 1.0])
    return S @ H @ np.linalg.inv(S)


def align_homography(ref_gray, cur_gray, H0, mask=None) -> tuple[np.ndarray, float] | None:
    """The homography from ``ref_gray`` to ``cur_gray`` (uint8, same size) refined from
    ``H0`` by ECC over :data:`ALIGN_SCALES` on the reference's pixels where ``mask`` (uint8,
    None: all) is non-zero; ``(H, correlation coefficient at the finest level)`` or None (ECC
    did not converge, or a degenerate result)."""
    H = np.asarray(H0, float)
    corr = math.nan
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, ALIGN_ITERATIONS, ALIGN_EPS)
    for factor in ALIGN_SCALES:
        ref, cur = _downscale(ref_gray, factor), _downscale(cur_gray, factor)
        W = _scaled(H, factor).astype(np.float32)
        m = None
        if mask is not None:
            m = cv2.resize(mask, (ref.shape[1], ref.shape[0]), interpolation=cv2.INTER_NEAREST)
        try:
            corr, W = cv2.findTransformECC(
                ref, cur, W, cv2.MOTION_HOMOGRAPHY, criteria, m, ALIGN_BLUR_PX
            )
        except cv2.error:
            return None
        H = _scaled(W.astype(float), 1.0 / factor)
        if not np.all(np.isfinite(H)) or abs(H[2, 2]) < 1e-9:
            return None
        H /= H[2, 2]
    return H, float(corr)


def texture_grid(gray: np.ndarray, mask=None, side: int = GRID_SIDE) -> np.ndarray | None:
    """Pixels (side^2, 2) on a grid spanning the textured part of ``gray`` (where the
    gradient exceeds :data:`TEXTURE_GRADIENT` and ``mask``, uint8, None: everywhere, is
    non-zero: 5th to 95th percentile of those pixels in each axis, within
    :data:`GRID_MARGIN` of the image's size from its borders), or None without texture. A
    plain image region tells the alignment nothing, so the pose's points (and the spread its
    uncertainty is computed from) are where the edges are."""
    small = _downscale(gray, ALIGN_SCALES[0]).astype(np.float32)
    gx = cv2.Sobel(small, cv2.CV_32F, 1, 0, ksize=3) / 8.0
    gy = cv2.Sobel(small, cv2.CV_32F, 0, 1, ksize=3) / 8.0
    textured = np.hypot(gx, gy) > TEXTURE_GRADIENT / 4.0
    if mask is not None:
        small_mask = cv2.resize(mask, (small.shape[1], small.shape[0]), cv2.INTER_NEAREST)
        textured &= small_mask > 0
    v, u = np.nonzero(textured)
    if len(u) < 20:
        return None
    f = ALIGN_SCALES[0]
    h, w = gray.shape
    u0, u1 = np.clip(np.percentile(u, [5, 95]) * f, GRID_MARGIN * w, (1 - GRID_MARGIN) * w)
    v0, v1 = np.clip(np.percentile(v, [5, 95]) * f, GRID_MARGIN * h, (1 - GRID_MARGIN) * h)
    if u1 - u0 < 4 * f or v1 - v0 < 4 * f:
        return None
    uu, vv = np.meshgrid(np.linspace(u0, u1, side), np.linspace(v0, v1, side))
    return np.column_stack((uu.ravel(), vv.ravel()))


def points_on_plane(
    intrinsics: CameraIntrinsics, X_WC: np.ndarray, pixels: np.ndarray, n_W, d_W
) -> np.ndarray:
    """The points in W (N, 3) of the plane ``n_W . p = d_W`` seen at ``pixels`` (N, 2) by
    camera ``X_WC`` (rays parallel to the plane give non-finite rows)."""
    n_C, d_C = plane_in_camera(X_WC, n_W, d_W)
    rays = np.column_stack((intrinsics.normalize(pixels), np.ones(len(pixels))))
    with np.errstate(divide="ignore", invalid="ignore"):
        p_C = rays * (d_C / (rays @ n_C))[:, None]
    return p_C @ X_WC[:3, :3].T + X_WC[:3, 3]


def apply_homography(H: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """``pixels`` (N, 2) mapped by ``H``."""
    p = np.column_stack((pixels, np.ones(len(pixels)))) @ H.T
    with np.errstate(divide="ignore", invalid="ignore"):
        return p[:, :2] / p[:, 2:3]


def image_grid(intrinsics: CameraIntrinsics, side: int = 5) -> np.ndarray:
    """Pixels (side^2, 2) on a grid spanning the image within :data:`GRID_MARGIN` of its size
    from its borders (the overlap of two views is the fraction of one's grid the homography
    puts in the other)."""
    w, h = intrinsics.width, intrinsics.height
    uu, vv = np.meshgrid(
        np.linspace(GRID_MARGIN * w, (1 - GRID_MARGIN) * w, side),
        np.linspace(GRID_MARGIN * h, (1 - GRID_MARGIN) * h, side),
    )
    return np.column_stack((uu.ravel(), vv.ravel()))


def block_correlations(
    ref_gray, cur_gray, H, mask=None, blocks: int = 4, factor: int = 4
) -> np.ndarray:
    """The normalised cross-correlation of ``ref_gray`` and ``cur_gray`` mapped onto it by
    ``H`` (ref to cur) in each of ``blocks`` x ``blocks`` blocks of the reference, at
    ``1 / factor`` resolution, over the pixels seen in ``cur_gray`` and in ``mask`` (uint8,
    None: all); NaN where a block has under half of its pixels there or is plain (a std
    under :data:`BLOCK_MIN_STD` gray levels). One homography explains the image of one plane:
    an object off the plane, moved by parallax, shows as a block that does not correlate."""
    ref = _downscale(ref_gray, factor).astype(np.float32)
    cur = _downscale(cur_gray, factor)
    Hs = _scaled(H, factor)
    h, w = ref.shape
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    warped = cv2.warpPerspective(cur, Hs, (w, h), flags=flags).astype(np.float32)
    seen = cv2.warpPerspective(np.full(cur.shape, 255, np.uint8), Hs, (w, h), flags=flags)
    seen = cv2.erode(seen, np.ones((5, 5), np.uint8)) == 255  # off the border's interpolation
    if mask is not None:
        seen &= cv2.resize(mask, (w, h), interpolation=cv2.INTER_NEAREST) > 0
    out = np.full((blocks, blocks), np.nan)
    for i in range(blocks):
        for j in range(blocks):
            sl = (
                slice(i * h // blocks, (i + 1) * h // blocks),
                slice(j * w // blocks, (j + 1) * w // blocks),
            )
            m = seen[sl]
            if m.mean() < 0.5:
                continue
            a, b = ref[sl][m], warped[sl][m]
            if a.std() < BLOCK_MIN_STD or b.std() < BLOCK_MIN_STD:
                continue
            a, b = a - a.mean(), b - b.mean()
            out[i, j] = float(a @ b / math.sqrt(float(a @ a) * float(b @ b)))
    return out


def region_mask(shape, off_plane_pixels: np.ndarray, margin: float = REGION_MARGIN) -> np.ndarray:
    """A uint8 mask (``shape``: rows, columns) of the plane's region of an image: all of it but
    the discs of radius ``margin`` times the image's width around ``off_plane_pixels`` (N, 2),
    the pixels of the map points seen there that are not on the plane."""
    h, w = shape
    mask = np.full((h, w), 255, np.uint8)
    r = max(1, int(round(margin * w)))
    for u, v in np.round(np.asarray(off_plane_pixels, float)).astype(int).reshape(-1, 2):
        cv2.circle(mask, (int(u), int(v)), r, 0, -1)
    return mask
