"""Ray-based localisation of the identified target, each ray optionally carrying the target's
range from its outline and known size.

Paper, "Image-Target Localization": "the center of mass of the matching keypoints" of a
detection (:mod:`hapticnav.perception.target_detector`) gives an observation ray; the rays are
buffered and, once they have "a suitable spatial distribution", a least-squares point nearest
to all rays is the target; rays "far from the current estimation with respect to the
measurements' standard deviation" are discarded and the estimate repeated; new rays refine it.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np

from hapticnav.common.arrays import as_vector
from hapticnav.common.errors import (
    check_fields,
    check_finite,
    check_int,
    check_nonnegative,
    check_positive,
    check_range,
    dotted,
)


@dataclass
class LocalizerParams:
    """Parameters of :class:`TargetLocalizer`."""

    # Rays needed before the first estimate (paper: "a number of observation rays").
    min_rays: int = 5
    # "Suitable spatial distribution" (paper), both required: RMS angle of the rays about the
    # least-squares direction, deg ...
    min_spread_deg: float = 2.0
    # ... and largest distance between two ray origins, m.
    min_baseline_m: float = 0.2
    # A ray is discarded when its distance to the estimate exceeds this many standard
    # deviations of the other rays' distances (paper: "far from the current estimation with
    # respect to the measurements' standard deviation") ...
    reject_sigma: float = 3.0
    # ... and this absolute floor, m (so noise-free rays are never discarded).
    reject_floor_m: float = 0.01
    # Rays kept in the buffer (the oldest are dropped first).
    max_rays: int = 300
    # A ray without a range whose origin lies within this of the last buffered ray's origin
    # is not buffered, m (as the map's same-viewpoint guard: hovering in front of the target
    # must not flood the buffer with one viewpoint and squeeze out the spread; 0 = buffer
    # every ray). A ranged ray is always buffered: from the same viewpoint it still adds an
    # independent range, and the estimate does not rest on the spread.
    min_ray_spacing_m: float = 0.02
    # Weight of a ray's range residual against its perpendicular one, when the ray carries a
    # range (the target of known physical size, its outline's pose: see
    # :func:`plate_range_m`). A range from the outline's four corners (about 1 px each, on a
    # plate 100-300 px across) is several times less certain than the position across the
    # ray from its bearing: (1/4)^2 ~ 0.06. A ranged ray fixes the depth along itself, so
    # ``min_rays`` ranged rays give an estimate whatever their spread (an approach straight
    # at the target gives rays of almost one direction, which alone cannot place it).
    # 0 = rays only, the paper's method.
    range_weight: float = 0.06

    def validate(self, prefix: str = "localizer") -> None:
        """Check every value; raises ConfigError naming ``prefix.field``, value and range."""
        check_int(dotted(prefix, "min_rays"), self.min_rays, 2)
        check_int(dotted(prefix, "max_rays"), self.max_rays, self.min_rays)
        names = ("min_spread_deg", "min_baseline_m", "reject_floor_m", "min_ray_spacing_m")
        check_fields(check_nonnegative, prefix, self, names)
        check_range(dotted(prefix, "range_weight"), self.range_weight, 0.0, 1.0)
        check_positive(dotted(prefix, "reject_sigma"), self.reject_sigma)


def nearest_point_to_rays(
    origins: np.ndarray,
    dirs_unit: np.ndarray,
    ranges_m: np.ndarray | None = None,
    range_weight: float = 0.0,
    weights: np.ndarray | None = None,
) -> np.ndarray:
    """Least-squares point (3,) m minimising the summed squared distances to the rays.

    Solves ``sum_i (I - d_i d_i^T) p = sum_i (I - d_i d_i^T) o_i`` (lines, unit ``d_i``).
    With ``ranges_m`` (N,) (NaN where a ray has none) and ``range_weight`` w > 0, each ranged
    ray adds ``w (d_i . (p - o_i) - r_i)^2``: its range along itself. ``weights`` (N,) scale
    each ray's terms (default 1).
    """
    eye = np.eye(3)
    outer = dirs_unit[:, :, None] * dirs_unit[:, None, :]
    projectors = eye[None] - outer
    if weights is not None:
        projectors = projectors * weights[:, None, None]
    A = projectors.sum(axis=0)
    b = np.einsum("nij,nj->i", projectors, origins)
    if ranges_m is not None and range_weight > 0.0:
        ranged = np.isfinite(ranges_m)
        if ranged.any():
            d, o, r = dirs_unit[ranged], origins[ranged], ranges_m[ranged]
            k = range_weight * (np.ones(len(d)) if weights is None else weights[ranged])
            A = A + (k[:, None, None] * outer[ranged]).sum(axis=0)
            b = b + (k[:, None] * d * (np.einsum("ij,ij->i", d, o) + r)[:, None]).sum(axis=0)
    return np.linalg.solve(A, b)


def ray_distances(
    point: np.ndarray,
    origins: np.ndarray,
    dirs_unit: np.ndarray,
    ranges_m: np.ndarray | None = None,
    range_weight: float = 0.0,
    weights: np.ndarray | None = None,
) -> np.ndarray:
    """Distances (N,) m from ``point`` to the lines through ``origins`` along ``dirs_unit``;
    with ranges (as :func:`nearest_point_to_rays`), the residual
    ``sqrt(perpendicular^2 + w (along - r)^2)`` of each ranged ray; with ``weights``, each
    residual times ``sqrt(weight)``."""
    offset = point - origins
    along = np.einsum("ij,ij->i", offset, dirs_unit)
    squared = np.einsum("ij,ij->i", *(2 * [offset - along[:, None] * dirs_unit]))
    if ranges_m is not None and range_weight > 0.0:
        squared = squared + range_weight * np.nan_to_num((along - ranges_m) ** 2, nan=0.0)
    if weights is not None:
        squared = squared * weights
    return np.sqrt(squared)


#: An outline with a corner farther than this share of the image's larger side beyond the
#: image gives no range (:func:`plate_range_m`): its corners are extrapolated from keypoints
#: on the visible part, or the homography is degenerate, and a wrong scale there gives a
#: range far too short (a plate seen too near to be wholly in view).
OUTLINE_MAX_OUTSIDE_FRACTION = 0.1


def plate_range_m(corners_uv, size_m, camera_matrix, image_size_px=None) -> float:
    """Distance (m) from the camera to the centre of a planar rectangle of known size seen
    with its four corners at ``corners_uv`` (4, 2) px (top-left, top-right, bottom-right,
    bottom-left of the target image), by the planar pose (``cv2.SOLVEPNP_IPPE``) of the
    ``size_m`` (width, height) m rectangle; NaN when no pose is found, or, with
    ``image_size_px`` (width, height) given, when a corner lies beyond the image by more than
    ``OUTLINE_MAX_OUTSIDE_FRACTION`` of its larger side."""
    corners = np.asarray(corners_uv, np.float64).reshape(4, 2)
    if image_size_px is not None:
        width, height = float(image_size_px[0]), float(image_size_px[1])
        slack = OUTLINE_MAX_OUTSIDE_FRACTION * max(width, height)
        low, high = -0.5 - slack, np.array([width, height]) - 0.5 + slack
        if not (np.all(corners >= low) and np.all(corners <= high)):
            return math.nan
    w, h = 0.5 * float(size_m[0]), 0.5 * float(size_m[1])
    plate = np.array([[-w, -h, 0.0], [w, -h, 0.0], [w, h, 0.0], [-w, h, 0.0]])
    ok, _, tvec = cv2.solvePnP(
        plate,
        corners.reshape(4, 1, 2),
        np.asarray(camera_matrix, np.float64),
        None,
        flags=cv2.SOLVEPNP_IPPE,
    )
    if not ok or not np.all(np.isfinite(tvec)) or float(tvec[2, 0]) <= 0.0:
        return math.nan
    return float(np.linalg.norm(tvec))


def _weighted_median(points: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Per-coordinate weighted median (3,) of ``points`` (N, 3) with ``weights`` (N,)."""
    order = np.argsort(points, axis=0)
    cumulative = np.cumsum(weights[order], axis=0)
    half = 0.5 * cumulative[-1]
    rows = np.argmax(cumulative >= half, axis=0)
    return points[order[rows, np.arange(3)], np.arange(3)]


#: Ranges below this weigh as this, m (a ray from 10 cm would otherwise outweigh all others).
MIN_WEIGHT_RANGE_M = 0.3


class TargetLocalizer:
    """Least-squares intersection of buffered observation rays with iterative outlier rejection.

    Args:
        params: localiser parameters (default :class:`LocalizerParams`).
    """

    def __init__(self, params: LocalizerParams | None = None):
        self.params = params or LocalizerParams()
        self._origins: deque = deque(maxlen=self.params.max_rays)
        self._dirs: deque = deque(maxlen=self.params.max_rays)
        self._times: deque = deque(maxlen=self.params.max_rays)
        self._ranges: deque = deque(maxlen=self.params.max_rays)
        self._estimate: np.ndarray | None = None
        self._used = np.zeros(0, bool)
        self._dirty = False

    def __len__(self) -> int:
        """Number of buffered rays."""
        return len(self._origins)

    def clear(self) -> None:
        """Forget every ray and the estimate."""
        self._origins.clear()
        self._dirs.clear()
        self._times.clear()
        self._ranges.clear()
        self._estimate = None
        self._used = np.zeros(0, bool)
        self._dirty = False

    def add_ray(self, origin_W, dir_W, time_s: float, range_m: float | None = None) -> bool:
        """Buffer an observation ray: origin (3,) m (camera position) and direction (3,) in W,
        and optionally the target's range along it, m (None or NaN: a bearing only).

        Returns False (ray not buffered) when it has no range and its origin is within
        ``min_ray_spacing_m`` of the last buffered ray's origin.
        """
        origin = as_vector(origin_W, "origin_W")
        direction = as_vector(dir_W, "dir_W")
        norm = np.linalg.norm(direction)
        if norm <= 0.0:
            raise ValueError(f"dir_W must be a non-zero vector; got {direction.tolist()}")
        check_finite("time_s", time_s)
        time_s = float(time_s)
        if range_m is None:
            range_m = math.nan
        elif math.isnan(float(range_m)):
            range_m = math.nan
        else:
            check_finite("range_m", range_m)
            range_m = float(range_m)
            if range_m <= 0.0:
                raise ValueError(f"range_m must be > 0 m, None or NaN; got {range_m}")
        spacing = self.params.min_ray_spacing_m
        if spacing > 0 and self._origins and math.isnan(range_m):
            if np.linalg.norm(origin - self._origins[-1]) < spacing:
                return False
        self._origins.append(origin)
        self._dirs.append(direction / norm)
        self._times.append(time_s)
        self._ranges.append(float(range_m))
        self._dirty = True
        return True

    def rays(self) -> tuple[np.ndarray, np.ndarray]:
        """All buffered rays: origins (N, 3) m and unit directions (N, 3)."""
        if not self._origins:
            return np.zeros((0, 3)), np.zeros((0, 3))
        return np.array(self._origins), np.array(self._dirs)

    def ranges(self) -> np.ndarray:
        """The buffered rays' ranges (N,) m, NaN where a ray has none."""
        return np.array(self._ranges, float)

    def used_rays(self) -> tuple[np.ndarray, np.ndarray]:
        """The rays used by the current estimate (not discarded): origins, unit directions."""
        self.estimate()
        origins, dirs = self.rays()
        if len(self._used) != len(origins):
            return np.zeros((0, 3)), np.zeros((0, 3))
        return origins[self._used], dirs[self._used]

    def spread(self) -> tuple[float, float]:
        """Spread of the buffered rays: (RMS angle about the mean direction, deg; baseline, m).

        The angle is ``asin(sqrt(lambda_min / N))`` with ``lambda_min`` the smallest eigenvalue
        of ``sum (I - d d^T)``; the baseline is the largest distance between two origins.
        """
        origins, dirs = self.rays()
        return self._spread(origins, dirs)

    @staticmethod
    def _spread(origins, dirs) -> tuple[float, float]:
        n = len(origins)
        if n < 2:
            return 0.0, 0.0
        A = n * np.eye(3) - dirs.T @ dirs
        lam = max(float(np.linalg.eigvalsh(A)[0]), 0.0)
        angle = math.degrees(math.asin(min(1.0, math.sqrt(lam / n))))
        centred = origins - origins.mean(axis=0)
        # Extent of the origins along their principal axis (O(N); <= the largest pairwise
        # distance, and equal to it for origins on a line).
        _, _, vt = np.linalg.svd(centred, full_matrices=False)
        extent = centred @ vt[0]
        baseline = float(extent.max() - extent.min())
        return angle, baseline

    def estimate(self) -> tuple[np.ndarray | None, int]:
        """Target position (3,) m, or None before the rays' spread suffices; and rays used.

        Re-estimates from all buffered rays when rays were added: rays far from a robust first
        guess are set aside (``reject_sigma`` robust standard deviations); then the
        least-squares point, and the ray farthest from it is discarded while its distance
        exceeds ``reject_sigma`` standard deviations (RMS) of the other rays' distances and
        ``reject_floor_m``; repeated until no ray is discarded (at least ``min_rays`` kept).
        """
        if not self._dirty:
            return (None if self._estimate is None else self._estimate.copy()), int(
                self._used.sum()
            )
        self._dirty = False
        p = self.params
        origins, dirs = self.rays()
        ranges = self.ranges() if p.range_weight > 0.0 else np.full(len(origins), np.nan)
        w = p.range_weight
        n = len(origins)
        self._estimate = None
        self._used = np.zeros(n, bool)
        if n < p.min_rays:
            return None, 0
        angle, baseline = self._spread(origins, dirs)
        spread_ok = angle >= p.min_spread_deg and baseline >= p.min_baseline_m
        if not spread_ok and np.count_nonzero(np.isfinite(ranges)) < p.min_rays:
            return None, 0
        weights = self._weights(ranges)
        used = self._robust_initial_inliers(origins, dirs, ranges, weights)
        if np.count_nonzero(used) < p.min_rays:
            used = np.ones(n, bool)
        for _ in range(n):
            index = np.flatnonzero(used)
            try:
                point = nearest_point_to_rays(
                    origins[index], dirs[index], ranges[index], w, weights[index]
                )
            except np.linalg.LinAlgError:
                return None, 0
            distances = ray_distances(
                point, origins[index], dirs[index], ranges[index], w, weights[index]
            )
            if len(index) <= p.min_rays:
                break
            worst = int(np.argmax(distances))
            others = np.delete(distances, worst)
            sigma = float(np.sqrt(np.mean(others**2)))
            if distances[worst] > max(p.reject_sigma * sigma, p.reject_floor_m):
                used[index[worst]] = False
            else:
                break
        index = np.flatnonzero(used)
        point = nearest_point_to_rays(origins[index], dirs[index], ranges[index], w, weights[index])
        angle, _ = self._spread(origins[index], dirs[index])
        if angle < p.min_spread_deg and np.count_nonzero(np.isfinite(ranges[index])) < p.min_rays:
            return None, 0
        self._estimate = point
        self._used = used
        return point.copy(), int(used.sum())

    @staticmethod
    def _weights(ranges: np.ndarray) -> np.ndarray:
        """Inverse-variance weights of the rays: a ray's bearing and its range are both
        uncertain in proportion to the distance (a pixel subtends ``r / f``; the outline's
        scale error is a share of ``r``), so ``1 / r^2``, with ``r`` a ray's range, or the
        rays' median range where it has none (all 1 without ranges). Near views, which are
        far more precise, then dominate far ones."""
        ranged = np.isfinite(ranges)
        if not ranged.any():
            return np.ones(len(ranges))
        r = np.where(ranged, ranges, np.median(ranges[ranged]))
        r = np.maximum(r, MIN_WEIGHT_RANGE_M)
        w = 1.0 / (r * r)
        return w / w.max()

    def _robust_initial_inliers(
        self, origins: np.ndarray, dirs: np.ndarray, ranges: np.ndarray, weights: np.ndarray
    ) -> np.ndarray:
        """Rays consistent with a robust first guess (median of pairwise ray midpoints, or
        the weighted median of the ranged rays' points when at least ``min_rays`` carry a
        range).

        A least-squares start can be dragged far along the viewing direction by a few gross
        outliers (depth is the poorly constrained direction), after which inliers and outliers
        have similar distances; the median of up to 256 pairwise "intersections" (pairs with
        at least 1 deg between them; fixed seed, so results are reproducible) is not.
        """
        p = self.params
        n = len(origins)
        ranged = np.isfinite(ranges)
        if np.count_nonzero(ranged) >= p.min_rays:
            points = origins[ranged] + ranges[ranged, None] * dirs[ranged]
            guess = _weighted_median(points, weights[ranged])
            return self._consistent(guess, origins, dirs, ranges, weights)
        rng = np.random.default_rng(0)
        n_pairs = min(256, n * (n - 1) // 2)
        i = rng.integers(0, n, size=4 * n_pairs)
        j = rng.integers(0, n, size=4 * n_pairs)
        cos = np.einsum("ij,ij->i", dirs[i], dirs[j])
        keep = (i != j) & (cos < math.cos(math.radians(1.0)))
        i, j = i[keep][:n_pairs], j[keep][:n_pairs]
        if len(i) == 0:
            return np.ones(n, bool)
        d1, d2, w = dirs[i], dirs[j], origins[i] - origins[j]
        b = np.einsum("ij,ij->i", d1, d2)
        d = np.einsum("ij,ij->i", d1, w)
        e = np.einsum("ij,ij->i", d2, w)
        denominator = 1.0 - b * b
        s = (b * e - d) / denominator
        t = (e - b * d) / denominator
        midpoints = 0.5 * (origins[i] + s[:, None] * d1 + origins[j] + t[:, None] * d2)
        guess = np.median(midpoints, axis=0)
        return self._consistent(guess, origins, dirs, ranges, weights)

    def _consistent(self, guess, origins, dirs, ranges, weights) -> np.ndarray:
        """Rays within ``reject_sigma`` robust standard deviations of ``guess``."""
        p = self.params
        distances = ray_distances(guess, origins, dirs, ranges, p.range_weight, weights)
        sigma = 1.4826 * float(np.median(distances))
        return distances <= max(p.reject_sigma * sigma, p.reject_floor_m)

    def residual_rms_m(self) -> float:
        """RMS distance (m) of the used rays to the estimate (NaN without an estimate)."""
        estimate, _ = self.estimate()
        if estimate is None:
            return math.nan
        origins, dirs = self.used_rays()
        return float(np.sqrt(np.mean(ray_distances(estimate, origins, dirs) ** 2)))
