"""Two-view triangulation of normalised image points with known camera poses, and filters.

Paper, "Obstacle Localization": the pairs of normalised image points are triangulated with "a
robust least-squares solution [22]" given the two camera poses; points farther than 5 m from the
camera and points close to the floor are discarded ("3-D Occupancy Map"). We use the midpoint
method: the closed-form least-squares point of the two rays (the 2x2 normal equations of
``min_{s,t} |o1 + s d1 - o2 - t d2|^2``, vectorised over N), exact on noise-free data and
well-behaved with noise; degenerate (parallel) rays give NaN and are rejected by the parallax
filter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hapticnav.common.arrays import as_points, as_pose
from hapticnav.common.errors import (
    check_bool,
    check_fields,
    check_interval,
    check_nonnegative,
    check_positive,
    dotted,
)


@dataclass
class Triangulation:
    """Triangulated points and per-point quality measures (all arrays have N rows).

    Attributes:
        points_W: (N, 3) world points, m (NaN for parallel rays).
        parallax_rad: (N,) angle between the two viewing rays, rad.
        depth_1_m: (N,) z of the point in camera 1's frame, m (negative = behind).
        depth_2_m: (N,) z of the point in camera 2's frame, m.
        ray_gap_m: (N,) distance between the two rays at their closest points, m.
        p_WC1: (3,) position of camera 1, m.
        p_WC2: (3,) position of camera 2, m.
    """

    points_W: np.ndarray
    parallax_rad: np.ndarray
    depth_1_m: np.ndarray
    depth_2_m: np.ndarray
    ray_gap_m: np.ndarray
    p_WC1: np.ndarray
    p_WC2: np.ndarray

    def __len__(self) -> int:
        """Number of triangulated points."""
        return len(self.points_W)


@dataclass
class TriangulationFilter:
    """Rejection thresholds of :func:`filter_points`."""

    # Points closer than this to camera 1 or 2 along its optical axis are rejected, m
    # (> 0 also rejects points behind either camera).
    min_depth_m: float = 0.1
    # Minimum angle between the two viewing rays, deg (low parallax = ill-conditioned depth:
    # 1 deg at a 0.15 m baseline is ~8.6 m away).
    min_parallax_deg: float = 1.0
    # Points farther than this from camera 1 (the newest keyframe, i.e. the current
    # vehicle position) are rejected, m (paper, 3-D Occupancy Map: 5 m).
    max_range_m: float = 5.0
    # Points with world height z at or below this are "near the floor" and rejected, m
    # (paper, 3-D Occupancy Map: "all the points that are close to the floor have been
    # discarded"). Use -inf to keep everything.
    z_floor_min_m: float = 0.05
    # Maximum distance between the two rays relative to the depth (rad-like, dimensionless):
    # the midpoint's two rays must nearly intersect; 0.01 = 1 cm at 1 m.
    max_ray_gap_per_depth: float = 0.01
    # Points whose range error along camera 1's ray, for an angular error of
    # ``angular_noise_px`` on the other ray, exceeds this are rejected, m (inf = off). The
    # error is ``range * (angular_noise_px / f) / sin(parallax)``: it grows with the square
    # of the distance at a fixed baseline, so far points, which would land in the wrong
    # cube, are dropped while near ones (those the force field acts on) are kept. Default:
    # one 10 cm cube (our addition; the paper only rejects low parallax and > 5 m). With the
    # paper's 15 cm baseline it keeps points seen square-on up to ~4 m.
    max_range_error_m: float = 0.1
    # Angular error of a match used by ``max_range_error_m``, px (LK's typical accuracy;
    # converted to an angle with the focal length given to :func:`filter_points`).
    angular_noise_px: float = 0.5
    # Count the two keyframes' pose uncertainty in the error ``max_range_error_m`` bounds
    # (ours; the paper trusts the odometry's pose): each keyframe carries the standard
    # deviations of its camera position (m) and attitude (rad), and a point's expected error
    # (:func:`expected_error_m`) adds, to the match's range error, the range error the change
    # of the pose error between the two keyframes makes (``r sigma_rel / sin(parallax)``,
    # ``sigma_rel^2`` the difference of their variances: a drifting error) and the newest
    # camera's own error (``sigma_p``, ``r sigma_th`` across the ray). A pair across which
    # the odometry's uncertainty changed (a drift it noticed, a correction) then maps only its
    # near points, or none. False: the pose is taken as exact (the paper's method).
    pose_uncertainty: bool = True

    def validate(self, prefix: str = "triangulation") -> None:
        """Check every value; raises ConfigError naming ``prefix.field``, value and range."""
        check_fields(check_nonnegative, prefix, self, ("min_depth_m", "min_parallax_deg"))
        names = ("max_range_m", "max_ray_gap_per_depth", "angular_noise_px")
        check_fields(check_positive, prefix, self, names)
        check_interval(
            dotted(prefix, "z_floor_min_m"),
            self.z_floor_min_m,
            below=math.inf,
            inf=True,
            note="-inf keeps every height",
        )
        check_interval(
            dotted(prefix, "max_range_error_m"), self.max_range_error_m, above=0, inf=True
        )
        check_bool(dotted(prefix, "pose_uncertainty"), self.pose_uncertainty)


def triangulate_rays(X_WC1, X_WC2, xn1, xn2) -> Triangulation:
    """Least-squares (midpoint) triangulation of normalised image points from two posed cameras.

    Args:
        X_WC1: 4x4 pose of camera 1 in W (camera frame: x right, y down, z forward).
        X_WC2: 4x4 pose of camera 2 in W.
        xn1: (N, 2) normalised image coordinates in camera 1 (``[x, y, 1]`` is on the ray).
        xn2: (N, 2) normalised image coordinates in camera 2, same order as ``xn1``.

    Returns:
        A :class:`Triangulation`; exact (to rounding) for noise-free correspondences.
    """
    X1 = as_pose(X_WC1, "X_WC1")
    X2 = as_pose(X_WC2, "X_WC2")
    a1 = as_points(xn1, "xn1", dim=2)
    a2 = as_points(xn2, "xn2", dim=2)
    if len(a1) != len(a2):
        raise ValueError(f"xn1 and xn2 must have the same length; got {len(a1)} and {len(a2)}")
    n = len(a1)
    o1, o2 = X1[:3, 3], X2[:3, 3]
    d1 = np.column_stack((a1, np.ones(n))) @ X1[:3, :3].T  # unit-depth ray directions in W
    d2 = np.column_stack((a2, np.ones(n))) @ X2[:3, :3].T
    w = o1 - o2
    a = np.einsum("ij,ij->i", d1, d1)
    b = np.einsum("ij,ij->i", d1, d2)
    c = np.einsum("ij,ij->i", d2, d2)
    d = d1 @ w
    e = d2 @ w
    denominator = a * c - b * b
    cos_parallax = np.clip(b / np.sqrt(a * c), -1.0, 1.0)
    parallax = np.arccos(cos_parallax)
    degenerate = denominator <= 1e-15 * a * c
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(degenerate, np.nan, (b * e - c * d) / denominator)
        t = np.where(degenerate, np.nan, (a * e - b * d) / denominator)
    closest_1 = o1 + s[:, None] * d1
    closest_2 = o2 + t[:, None] * d2
    points = 0.5 * (closest_1 + closest_2)
    gap = np.linalg.norm(closest_1 - closest_2, axis=1)
    depth_1 = (points - o1) @ X1[:3, 2]
    depth_2 = (points - o2) @ X2[:3, 2]
    return Triangulation(
        points_W=points,
        parallax_rad=parallax,
        depth_1_m=depth_1,
        depth_2_m=depth_2,
        ray_gap_m=gap,
        p_WC1=o1.copy(),
        p_WC2=o2.copy(),
    )


def _pose_sigma(value, name: str) -> tuple[float, float]:
    """``(sigma_position_m, sigma_attitude_rad)`` from a pair of finite numbers >= 0."""
    sigma = np.asarray(value, dtype=float).reshape(-1)
    if sigma.shape != (2,) or not np.all(np.isfinite(sigma)) or np.any(sigma < 0):
        raise ValueError(
            f"{name} must be (position std m, attitude std rad), finite and >= 0; got {value!r}"
        )
    return float(sigma[0]), float(sigma[1])


def expected_error_m(
    triangulation: Triangulation,
    *,
    focal_px: float,
    angular_noise_px: float,
    pose_sigma_1=(0.0, 0.0),
    pose_sigma_2=(0.0, 0.0),
) -> np.ndarray:
    """(N,) one-sigma error of each triangulated point, m, from its match and its two poses.

    With ``r`` the point's range from camera 1 and ``g`` the parallax of its two rays, an
    angle error ``a`` of ray 2 relative to ray 1 moves the intersection along ray 1 by
    ``r a / sin g``, and a relative displacement ``b`` of camera 2 across ray 2 by
    ``b / sin g``. The match's angle is ``angular_noise_px / focal_px``. The pose error enters
    through its change between the two keyframes, whose standard deviations are
    ``pose_sigma_k = (sigma_p m, sigma_th rad)``: the error of an estimate that drifts (dead
    reckoning, a VO's map, a filter learning an unmodelled bias) is taken to grow by
    independent increments, so the variance of its change from one keyframe to the other is
    the difference of their variances, ``|sigma_th1^2 - sigma_th2^2|`` added to the angle's and
    ``|sigma_p1^2 - sigma_p2^2|`` to the displacement's. An error the two share (a constant
    offset) moves the whole pair: camera 1's own error moves the point with it
    (``sigma_p1``, and ``r sigma_th1`` across the ray). The terms add in variance. With both
    sigmas zero this is the match's range error ``r a / sin g``.
    """
    sp1, st1 = _pose_sigma(pose_sigma_1, "pose_sigma_1")
    sp2, st2 = _pose_sigma(pose_sigma_2, "pose_sigma_2")
    sigma_rad = angular_noise_px / focal_px
    ranges = np.linalg.norm(triangulation.points_W - triangulation.p_WC1, axis=1)
    with np.errstate(invalid="ignore"):
        sin_parallax = np.maximum(np.sin(triangulation.parallax_rad), 1e-12)
        if sp1 == st1 == sp2 == st2 == 0.0:
            return ranges * sigma_rad / sin_parallax
        angle_var = sigma_rad**2 + abs(st1 * st1 - st2 * st2)
        along = (ranges**2 * angle_var + abs(sp1 * sp1 - sp2 * sp2)) / sin_parallax**2
        return np.sqrt(along + sp1**2 + (ranges * st1) ** 2)


def filter_points(
    triangulation: Triangulation,
    params: TriangulationFilter | None = None,
    *,
    focal_px: float = 528.0,
    pose_sigma_1=(0.0, 0.0),
    pose_sigma_2=(0.0, 0.0),
) -> np.ndarray:
    """Boolean mask (N,) of the triangulated points that pass every filter.

    A point is rejected when it is behind (or closer than ``min_depth_m`` to) either camera,
    when its parallax is below ``min_parallax_deg``, when it is farther than ``max_range_m``
    from camera 1, when its height is at or below ``z_floor_min_m``, when its two rays miss
    each other by more than ``max_ray_gap_per_depth`` times its depth, when its expected error
    (:func:`expected_error_m`, with ``focal_px``: the camera's focal length, px; default the
    paper's camera, 752 px over 71 deg; and, with ``params.pose_uncertainty``, the two
    cameras' pose standard deviations ``pose_sigma_1``, ``pose_sigma_2`` = ``(position m,
    attitude rad)``) exceeds ``max_range_error_m``, or when it is NaN.
    """
    if not isinstance(triangulation, Triangulation):
        raise ValueError(f"triangulation must be a Triangulation; got {type(triangulation)}")
    params = params or TriangulationFilter()
    if not params.pose_uncertainty:
        pose_sigma_1 = pose_sigma_2 = (0.0, 0.0)
    points = triangulation.points_W
    with np.errstate(invalid="ignore"):
        keep = np.all(np.isfinite(points), axis=1)
        keep &= triangulation.depth_1_m > params.min_depth_m
        keep &= triangulation.depth_2_m > params.min_depth_m
        keep &= triangulation.parallax_rad >= np.radians(params.min_parallax_deg)
        keep &= np.linalg.norm(points - triangulation.p_WC1, axis=1) <= params.max_range_m
        keep &= points[:, 2] > params.z_floor_min_m
        keep &= triangulation.ray_gap_m <= params.max_ray_gap_per_depth * np.abs(
            triangulation.depth_1_m
        )
        if np.isfinite(params.max_range_error_m):
            error = expected_error_m(
                triangulation,
                focal_px=focal_px,
                angular_noise_px=params.angular_noise_px,
                pose_sigma_1=pose_sigma_1,
                pose_sigma_2=pose_sigma_2,
            )
            keep &= error <= params.max_range_error_m
    return keep


def reprojection_error_px(points_W, X_WC, intrinsics, pixels) -> np.ndarray:
    """Pixel distance (N,) between the projections of ``points_W`` (N, 3) m and ``pixels``."""
    X = as_pose(X_WC, "X_WC")
    p = as_points(points_W, "points_W", dim=3)
    p_C = (p - X[:3, 3]) @ X[:3, :3]
    uv = intrinsics.project(p_C)
    return np.linalg.norm(uv - np.asarray(pixels, dtype=np.float64), axis=1)


__all__ = [
    "Triangulation",
    "TriangulationFilter",
    "expected_error_m",
    "filter_points",
    "reprojection_error_px",
    "triangulate_rays",
]
