"""Search along the epipolar segment of a depth interval: a per-corner starting guess for LK.

With the relative pose of two cameras known, a pixel of the first image can only appear in the
second on its *epipolar segment*: the projections of the points of its ray whose depth lies in
an interval ``[near, far]`` (e.g. the triangulation filter's minimum depth and maximum range).
With ``p_C2 = R p_C1 + t`` and the pixel's normalised ray ``r`` (``r_z = 1``), the point at
inverse depth ``rho = 1 / z`` is seen at ``pi(R r + rho t)``, which traces a straight line
segment in the second image as ``rho`` goes from ``1 / far`` to ``1 / near``.

Pyramidal LK from a single guess only recovers motions within its pyramid's reach (about
``window / 2 * 2^(levels - 1)`` px), while the segment of a real scene can span hundreds of
pixels (a 0.19 m stereo baseline at f = 995 px: 38 px at 5 m, 270 px at 0.7 m). Deeper
pyramids do not help on real images: at 1/32 of a 741 px image there is nothing left to track.
So every corner's segment is clipped to the image and searched exhaustively on a coarse
pyramid level: the patch of the corner is compared (zero-mean normalised cross-correlation) with
patches sampled along the segment every ``step`` coarse pixels, and the best one is LK's
starting guess. The guess is within about one coarse pixel of the match, a residual that LK's
pyramid reaches from there at full resolution (see :func:`lk_levels_for_residual`).

Pure numpy/OpenCV (one gather per chunk of corners, no Python loop over pixels or corners).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from hapticnav.perception.camera_model import CameraIntrinsics, relative_pose

#: A point of the ray is "in front" of the second camera when its depth ratio
#: ``z_2 / z_1`` exceeds this (dimensionless); closer to zero its projection diverges.
MIN_DEPTH_RATIO = 1e-3

#: Corners x samples x patch pixels gathered at once (bounds the memory: an int32 index and a
#: float32 value per entry, ~16 MB).
MAX_SAMPLES_PER_CHUNK = 2_000_000

#: Row length of the sample maps given to ``cv2.remap`` (which needs < 2^15 rows and columns).
REMAP_COLUMNS = 4096
#: ``cv2.remap``'s limit on each side of its maps (2^15).
REMAP_MAX_SIDE = 32768


@dataclass
class EpipolarSegments:
    """Epipolar segments of N pixels in the second image (all pixel arrays full resolution).

    Attributes:
        start_uv: (N, 2) end of the segment at the far bound of the depth interval, px.
        end_uv: (N, 2) end at the near bound (or where the segment leaves the image), px.
        valid: (N,) False where no part of the segment is in front of the second camera and
            inside its image.
    """

    start_uv: np.ndarray
    end_uv: np.ndarray
    valid: np.ndarray

    @property
    def length_px(self) -> np.ndarray:
        """(N,) segment lengths, px (0 for invalid segments)."""
        length = np.linalg.norm(self.end_uv - self.start_uv, axis=1)
        return np.where(self.valid, length, 0.0)


def epipolar_segments(
    intrinsics: CameraIntrinsics,
    X_WC_from,
    X_WC_to,
    pixels,
    depth_range_m: tuple[float, float],
    margin_px: float = 0.0,
) -> EpipolarSegments:
    """The part inside image 2 of each pixel's epipolar segment for depths in ``depth_range_m``.

    Args:
        intrinsics: the camera (the same for both images).
        X_WC_from: 4x4 pose of the camera of ``pixels``.
        X_WC_to: 4x4 pose of the camera whose image is searched.
        pixels: (N, 2) pixels in the first image.
        depth_range_m: ``(near, far)`` depth interval along the first camera's axis, m
            (``0 < near < far``, ``far`` may be inf).
        margin_px: the image rectangle used for clipping is shrunk by this, px.

    Returns:
        An :class:`EpipolarSegments`.
    """
    near, far = float(depth_range_m[0]), float(depth_range_m[1])
    uv = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    n = len(uv)
    X = relative_pose(X_WC_to, X_WC_from)
    R, t = X[:3, :3], X[:3, 3]
    rays = np.column_stack((intrinsics.normalize(uv), np.ones(n)))
    a = rays @ R.T  # R r: the direction of the point at infinity
    rho_lo = np.full(n, 1.0 / far if math.isfinite(far) else 0.0)
    rho_hi = np.full(n, 1.0 / near)
    # Keep z(rho) = a_z + rho t_z above MIN_DEPTH_RATIO.
    if t[2] < 0.0:
        rho_hi = np.minimum(rho_hi, (a[:, 2] - MIN_DEPTH_RATIO) / -t[2])
    elif t[2] > 0.0:
        rho_lo = np.maximum(rho_lo, (MIN_DEPTH_RATIO - a[:, 2]) / t[2])
    valid = rho_hi >= rho_lo
    if not np.any(valid):
        zeros = np.zeros((n, 2))
        return EpipolarSegments(zeros, zeros.copy(), valid)
    rho_lo = np.where(valid, rho_lo, 0.0)
    rho_hi = np.where(valid, rho_hi, 0.0)

    def project(rho):
        p = a + rho[:, None] * t
        z = np.where(valid, p[:, 2], 1.0)
        return np.column_stack(
            (
                intrinsics.fx * p[:, 0] / z + intrinsics.cx,
                intrinsics.fy * p[:, 1] / z + intrinsics.cy,
            )
        )

    q0, q1 = project(rho_lo), project(rho_hi)
    # Liang-Barsky clipping of q0 + s (q1 - q0), s in [0, 1], to the image rectangle.
    d = q1 - q0
    s_lo, s_hi = np.zeros(n), np.ones(n)
    low = np.array([margin_px, margin_px])
    high = np.array([intrinsics.width - 1.0 - margin_px, intrinsics.height - 1.0 - margin_px])
    with np.errstate(divide="ignore", invalid="ignore"):
        for k in range(2):
            for p, q in ((-d[:, k], q0[:, k] - low[k]), (d[:, k], high[k] - q0[:, k])):
                parallel = np.abs(p) < 1e-12
                valid &= ~(parallel & (q < 0.0))
                s = q / np.where(parallel, 1.0, p)
                entering = ~parallel & (p < 0.0)
                leaving = ~parallel & (p > 0.0)
                s_lo = np.where(entering, np.maximum(s_lo, s), s_lo)
                s_hi = np.where(leaving, np.minimum(s_hi, s), s_hi)
    valid &= s_lo <= s_hi
    start = q0 + s_lo[:, None] * d
    end = q0 + s_hi[:, None] * d
    start[~valid] = 0.0
    end[~valid] = 0.0
    return EpipolarSegments(start, end, valid)


def pyramid_level(gray: np.ndarray, level: int) -> np.ndarray:
    """``gray`` halved ``level`` times with ``cv2.pyrDown`` (float32)."""
    image = gray
    for _ in range(level):
        image = cv2.pyrDown(image)
    return image.astype(np.float32)


def _to_level(uv: np.ndarray, level: int) -> np.ndarray:
    """Full-resolution pixel -> pixel of pyramid ``level`` (pixel centres at integers)."""
    return (uv + 0.5) / float(2**level) - 0.5


def _from_level(uv: np.ndarray, level: int) -> np.ndarray:
    return (uv + 0.5) * float(2**level) - 0.5


def _normalised_patches(image: np.ndarray, centres: np.ndarray, offsets: np.ndarray):
    """Zero-mean unit-norm patches (M, P) float32 around ``centres`` (M, 2) of ``image``
    (float32, or uint8: its samples rounded to grey levels) and their norms (M,)."""
    m, n_pixels = len(centres), len(offsets)
    if 0 < m < REMAP_MAX_SIDE and n_pixels < REMAP_MAX_SIDE:
        # One row of samples per patch.
        map_x = (centres[:, None, 0] + offsets[None, :, 0]).astype(np.float32)
        map_y = (centres[:, None, 1] + offsets[None, :, 1]).astype(np.float32)
        patches = cv2.remap(
            image, map_x, map_y, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
        )
    else:
        # cv2.remap needs fewer than 2^15 rows and columns: lay the samples out in rows of
        # REMAP_COLUMNS and cut the padding off afterwards.
        total = m * n_pixels
        rows = max(1, -(-total // REMAP_COLUMNS))
        map_x = np.zeros(rows * REMAP_COLUMNS, np.float32)
        map_y = np.zeros(rows * REMAP_COLUMNS, np.float32)
        map_x[:total] = (centres[:, None, 0] + offsets[None, :, 0]).reshape(-1)
        map_y[:total] = (centres[:, None, 1] + offsets[None, :, 1]).reshape(-1)
        sampled = cv2.remap(
            image,
            map_x.reshape(rows, REMAP_COLUMNS),
            map_y.reshape(rows, REMAP_COLUMNS),
            interpolation=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )
        patches = sampled.reshape(-1)[:total].reshape(m, n_pixels)
    if patches.dtype != np.float32:
        patches = patches.astype(np.float32)  # a uint8 image's samples
    patches -= patches.mean(axis=1, keepdims=True)
    norms = np.sqrt(np.einsum("ij,ij->i", patches, patches))
    patches /= np.maximum(norms, 1e-6)[:, None]
    return patches, norms


def sample_patches(image: np.ndarray, uv, patch_px: int) -> tuple[np.ndarray, np.ndarray]:
    """The zero-mean, unit-norm ``patch_px`` square patches (M, patch_px^2) of ``image`` at
    ``uv`` (M, 2) px (sub-pixel, bilinear) and their zero-mean norms (M,), for
    :func:`patches_ncc`. A uint8 image is sampled as it is (each bilinear sample rounded to a
    grey level): no float copy of the whole image is made for a few patches."""
    image = np.asarray(image)
    if image.dtype != np.uint8:
        image = image.astype(np.float32, copy=False)
    return _normalised_patches(image, np.asarray(uv), _offsets(patch_px))


@functools.lru_cache(maxsize=8)
def _offsets(patch_px: int) -> np.ndarray:
    """(P, 2) pixel offsets of a ``patch_px`` square patch around its centre (read-only)."""
    h = patch_px // 2
    grid = np.arange(-h, h + 1, dtype=np.float64)
    offsets = np.stack(np.meshgrid(grid, grid), axis=-1).reshape(-1, 2)
    offsets.flags.writeable = False
    return offsets


def patches_ncc(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Zero-mean NCC (M,) of two sets of :func:`sample_patches`; -1 where either patch is
    plain (zero-mean RMS below 1 grey level)."""
    (patches_a, norm_a), (patches_b, norm_b) = a, b
    ncc = np.einsum("ij,ij->i", patches_a, patches_b)
    plain = np.minimum(norm_a, norm_b) < math.sqrt(patches_a.shape[1])
    return np.where(plain, -1.0, ncc)


def patch_ncc(image_a: np.ndarray, uv_a, image_b: np.ndarray, uv_b, patch_px: int) -> np.ndarray:
    """Zero-mean normalised cross-correlation (M,) of the ``patch_px`` square patches of
    ``image_a`` at ``uv_a`` (M, 2) px and ``image_b`` at ``uv_b`` (sub-pixel, bilinear);
    -1 where either patch is plain (zero-mean RMS below 1 grey level)."""
    return patches_ncc(
        sample_patches(image_a, uv_a, patch_px), sample_patches(image_b, uv_b, patch_px)
    )


@dataclass
class SearchResult:
    """Best match of each corner along its segment.

    Attributes:
        uv: (N, 2) best position in the second image, full-resolution px (NaN if not found).
        ncc: (N,) its normalised cross-correlation (-1..1; -inf if not searched).
        second_ncc: (N,) the best score farther than a patch from it (-inf if none).
        found: (N,) True when a segment was searched and the best score passed ``min_ncc``.
    """

    uv: np.ndarray
    ncc: np.ndarray
    second_ncc: np.ndarray
    found: np.ndarray


def patch_norms(image: np.ndarray, patch_px: int) -> np.ndarray:
    """Norm of the zero-mean ``patch_px`` x ``patch_px`` patch centred on every pixel (float32).

    ``sqrt(sum (I - mean)^2) = P sqrt(E[I^2] - E[I]^2)`` from two box filters, so the NCC of a
    zero-mean unit template with the patch at ``c`` is ``sum(T I) / norm[c]`` (the template's
    zero mean removes the patch's mean from the sum).
    """
    size = (patch_px, patch_px)
    mean = cv2.boxFilter(image, cv2.CV_32F, size, borderType=cv2.BORDER_REPLICATE)
    mean_sq = cv2.boxFilter(image * image, cv2.CV_32F, size, borderType=cv2.BORDER_REPLICATE)
    return patch_px * np.sqrt(np.maximum(mean_sq - mean * mean, 0.0))


def search_segments(
    level_from: np.ndarray,
    level_to: np.ndarray,
    level: int,
    pixels,
    segments: EpipolarSegments,
    *,
    patch_px: int,
    step_px: float,
    min_ncc: float,
    min_margin: float = 0.0,
    min_contrast: float = 2.0,
    norms_to: np.ndarray | None = None,
) -> SearchResult:
    """Exhaustive NCC search of every pixel's patch along its segment on a pyramid level.

    The template is sampled at the pixel's sub-pixel position; the candidates at the integer
    pixels nearest to the samples along the segment (a guess for LK, which refines it).

    Args:
        level_from: pyramid ``level`` of the first image (float32, :func:`pyramid_level`).
        level_to: the same level of the second image.
        level: the pyramid level (0 = full resolution).
        pixels: (N, 2) full-resolution pixels in the first image.
        segments: their :class:`EpipolarSegments` in the second image.
        patch_px: side of the compared patch at that level, px (odd).
        step_px: spacing of the samples along the segment at that level, px.
        min_ncc: a best score below this is "not found".
        min_margin: "not found" unless ``best - second >= min_margin * (1 - second)``, with
            ``second`` the best score farther than a patch from the best (0 = off).
        min_contrast: a patch whose zero-mean RMS (grey levels) is below this is
            textureless: "not found" (template) or skipped (candidate).
        norms_to: :func:`patch_norms` of ``level_to`` if already computed.

    Returns:
        A :class:`SearchResult` in full-resolution pixels.
    """
    uv = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    n = len(uv)
    best_uv = np.full((n, 2), np.nan)
    best_ncc = np.full(n, -np.inf)
    second_ncc = np.full(n, -np.inf)
    if n == 0:
        return SearchResult(best_uv, best_ncc, second_ncc, np.zeros(0, bool))
    h = patch_px // 2
    offsets = _offsets(patch_px)
    n_pixels = len(offsets)
    rows_to, cols_to = level_to.shape
    if rows_to < patch_px or cols_to < patch_px:
        # No candidate patch fits in the searched image.
        return SearchResult(best_uv, best_ncc, second_ncc, np.zeros(n, bool))
    if norms_to is None:
        norms_to = patch_norms(level_to, patch_px)
    min_norm = min_contrast * math.sqrt(n_pixels)
    start = _to_level(segments.start_uv, level)
    end = _to_level(segments.end_uv, level)
    length = np.where(segments.valid, np.linalg.norm(end - start, axis=1), 0.0)
    n_samples = np.where(segments.valid, np.floor(length / step_px).astype(np.int64) + 2, 0)

    templates, norms = _normalised_patches(level_from, _to_level(uv, level), offsets)
    todo = np.flatnonzero(segments.valid & (norms >= min_norm))
    if len(todo) == 0:
        return SearchResult(best_uv, best_ncc, second_ncc, np.zeros(n, bool))
    # Chunks of corners with similar sample counts, bounded in size: a chunk from ``i`` ends
    # before the first ``j`` with ``(j - i + 1) * n_samples * P`` above the bound (with the
    # counts sorted, the product only grows with ``j``).
    todo = todo[np.argsort(n_samples[todo])]
    todo_samples = n_samples[todo] * n_pixels
    # Every patch whose centre lies inside the image, without copying: (rows, cols, P, P).
    windows = np.lib.stride_tricks.sliding_window_view(level_to, (patch_px, patch_px))
    i = 0
    while i < len(todo):
        over = np.flatnonzero(
            np.arange(2, len(todo) - i + 1) * todo_samples[i + 1 :] > (MAX_SAMPLES_PER_CHUNK)
        )
        j = i + 1 + int(over[0]) if len(over) else len(todo)
        chunk = todo[i:j]
        s_max = int(n_samples[chunk].max())
        k = np.arange(s_max, dtype=np.float64)
        # Sample k at fraction min(k step / length, 1); the last sample is the segment's end.
        with np.errstate(divide="ignore", invalid="ignore"):
            frac = np.minimum(k[None, :] * step_px / length[chunk, None], 1.0)
        frac = np.where(np.isfinite(frac), frac, 0.0)
        centres = start[chunk, None, :] + frac[:, :, None] * (end - start)[chunk, None, :]
        # Integer centres whose whole patch lies inside the image.
        cu = np.clip(np.rint(centres[..., 0]), h, cols_to - 1 - h).astype(np.int32)
        cv = np.clip(np.rint(centres[..., 1]), h, rows_to - 1 - h).astype(np.int32)
        patches = windows[cv - h, cu - h].reshape(len(chunk), s_max, n_pixels)  # (C, S, P)
        dots = np.matmul(patches, templates[chunk][:, :, None])[..., 0]
        sample_norms = norms_to[cv, cu]
        scores = np.where(sample_norms >= min_norm, dots / np.maximum(sample_norms, 1e-6), -np.inf)
        scores[k[None, :] >= n_samples[chunk, None]] = -np.inf
        best = np.argmax(scores, axis=1)
        rows = np.arange(len(chunk))
        best_ncc[chunk] = scores[rows, best]
        # The runner-up: the best score farther than a patch from the best sample.
        near_best = np.abs(k[None, :] - best[:, None]) * step_px <= patch_px
        second_ncc[chunk] = np.max(np.where(near_best, -np.inf, scores), axis=1)
        best_uv[chunk] = _from_level(
            np.column_stack((cu[rows, best], cv[rows, best])).astype(np.float64), level
        )
        i = j
    found = np.isfinite(best_ncc) & (best_ncc >= min_ncc)
    # Distinctiveness: the best must beat the runner-up by ``min_margin`` of what is left to
    # a perfect score (1 - second): a repeated pattern along the segment is not trusted.
    second = np.maximum(second_ncc, -1.0)  # no runner-up: as distinct as can be
    with np.errstate(invalid="ignore"):
        found &= (best_ncc - second) >= min_margin * (1.0 - second)
    best_uv[~found] = np.nan
    return SearchResult(best_uv, best_ncc, second_ncc, found)


def lk_levels_for_residual(residual_px: float, window_px: int) -> int:
    """Pyramid levels LK needs to recover a motion of ``residual_px`` with its window.

    Level ``l`` (0-based) sees the motion shrunk by ``2^l`` and recovers up to about half a
    window there, so ``L`` levels reach ``window / 2 * 2^(L - 1)`` px.
    """
    reach = max(1.0, (window_px - 1) / 2.0)
    return max(1, 1 + math.ceil(math.log2(max(residual_px, reach) / reach)))


__all__ = [
    "EpipolarSegments",
    "SearchResult",
    "epipolar_segments",
    "lk_levels_for_residual",
    "patch_ncc",
    "patches_ncc",
    "sample_patches",
    "pyramid_level",
    "search_segments",
]
