"""Synthetic scenes of textured planar rectangles, for tests and benchmarks.

A planar rectangle with a texture is imaged through a homography, so
``cv2.warpPerspective`` renders it exactly (up to bilinear interpolation); several rectangles
are composited with a per-pixel depth buffer computed analytically from the plane equations.
Ground truth is exact: the depth image gives the 3-D point of every pixel.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from hapticnav.common.arrays import as_gray_image, as_pose, as_vector
from hapticnav.common.errors import check_positive
from hapticnav.perception.camera_model import CameraIntrinsics, invert_pose


def random_texture(height_px: int, width_px: int, seed: int = 0, block_px: int = 8) -> np.ndarray:
    """Seeded random texture (uint8, height_px x width_px) with many strong corners.

    Blocks of ``block_px`` x ``block_px`` texture pixels with random grey levels, plus random
    filled circles and a 1-px blur: plenty of Shi-Tomasi corners and LK-trackable gradients.
    """
    if height_px < 1 or width_px < 1 or block_px < 1:
        raise ValueError(
            f"height_px, width_px and block_px must be >= 1; got {height_px}, {width_px}, "
            f"{block_px}"
        )
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 256, size=(-(-height_px // block_px), -(-width_px // block_px)))
    texture = np.kron(small.astype(np.uint8), np.ones((block_px, block_px), np.uint8))
    texture = np.ascontiguousarray(texture[:height_px, :width_px])
    n_circles = max(1, (height_px * width_px) // (40 * block_px * block_px))
    centres = rng.integers(0, [width_px, height_px], size=(n_circles, 2))
    radii = rng.integers(block_px // 2 + 1, 2 * block_px + 2, size=n_circles)
    levels = rng.integers(0, 256, size=n_circles)
    for (x, y), r, g in zip(centres, radii, levels, strict=True):
        cv2.circle(texture, (int(x), int(y)), int(r), int(g), -1, lineType=cv2.LINE_AA)
    return cv2.GaussianBlur(texture, (3, 3), 0.7)


def random_logo(height_px: int, width_px: int, seed: int = 0, n_shapes: int = 60) -> np.ndarray:
    """Seeded random "logo" (uint8): filled polygons, ellipses, lines and letters of many sizes.

    Distinctive at several scales (unlike a regular block texture), as a target image should be.
    """
    if height_px < 16 or width_px < 16 or n_shapes < 1:
        raise ValueError(
            f"height_px and width_px must be >= 16 and n_shapes >= 1; got {height_px}, "
            f"{width_px}, {n_shapes}"
        )
    rng = np.random.default_rng(seed)
    logo = np.full((height_px, width_px), int(rng.integers(0, 256)), np.uint8)
    scale = min(height_px, width_px)
    for _ in range(n_shapes):
        kind = int(rng.integers(0, 4))
        grey = int(rng.integers(0, 256))
        centre = (int(rng.integers(0, width_px)), int(rng.integers(0, height_px)))
        size = int(rng.integers(scale // 30 + 2, scale // 5 + 3))
        if kind == 0:
            points = rng.normal(centre, size, size=(int(rng.integers(3, 7)), 2)).astype(np.int32)
            cv2.fillPoly(logo, [points], grey, lineType=cv2.LINE_AA)
        elif kind == 1:
            axes = (size, int(rng.integers(size // 3 + 1, size + 2)))
            angle = float(rng.uniform(0, 180))
            cv2.ellipse(logo, centre, axes, angle, 0, 360, grey, -1, lineType=cv2.LINE_AA)
        elif kind == 2:
            end = (centre[0] + int(rng.integers(-2 * size, 2 * size)), centre[1] + size)
            cv2.line(logo, centre, end, grey, int(rng.integers(1, 4)), lineType=cv2.LINE_AA)
        else:
            letters = "".join(rng.choice(list("AIROBTSXKHMW3579"), size=int(rng.integers(1, 4))))
            cv2.putText(
                logo,
                letters,
                centre,
                cv2.FONT_HERSHEY_SIMPLEX,
                size / 25.0,
                grey,
                max(1, size // 12),
                lineType=cv2.LINE_AA,
            )
    return logo


@dataclass
class TexturedPlane:
    """A textured planar rectangle in the world.

    Texture pixel ``(u, v)`` (column, row; pixel centres at integers) sits at
    ``origin_W + u * pixel_size_m * axis_u_W + v * pixel_size_m * axis_v_W`` (m).

    Attributes:
        texture: uint8 grayscale texture image (rows x columns).
        origin_W: world position (m) of texture pixel (0, 0).
        axis_u_W: unit vector in W along texture columns (increasing u).
        axis_v_W: unit vector in W along texture rows (increasing v), orthogonal to axis_u_W.
        pixel_size_m: edge of one texture pixel on the plane, m.
    """

    texture: np.ndarray
    origin_W: np.ndarray
    axis_u_W: np.ndarray
    axis_v_W: np.ndarray
    pixel_size_m: float

    def __post_init__(self):
        self.texture = as_gray_image(self.texture, "texture")
        self.origin_W = as_vector(self.origin_W, "origin_W")
        self.axis_u_W = as_vector(self.axis_u_W, "axis_u_W")
        self.axis_v_W = as_vector(self.axis_v_W, "axis_v_W")
        check_positive("pixel_size_m", self.pixel_size_m)
        self.pixel_size_m = float(self.pixel_size_m)
        for name in ("axis_u_W", "axis_v_W"):
            if abs(np.linalg.norm(getattr(self, name)) - 1.0) > 1e-9:
                raise ValueError(f"{name} must be a unit vector; got {getattr(self, name)}")
        if abs(float(self.axis_u_W @ self.axis_v_W)) > 1e-9:
            raise ValueError("axis_u_W and axis_v_W must be orthogonal")

    @property
    def normal_W(self) -> np.ndarray:
        """Unit normal ``axis_u x axis_v`` of the plane in W."""
        return np.cross(self.axis_u_W, self.axis_v_W)

    def point_W(self, uv) -> np.ndarray:
        """World points (N, 3) m of texture coordinates ``uv`` (N, 2) px."""
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2) * self.pixel_size_m
        return self.origin_W + uv[:, :1] * self.axis_u_W + uv[:, 1:] * self.axis_v_W

    def homography(self, intrinsics: CameraIntrinsics, X_WC) -> np.ndarray:
        """3x3 homography from texture pixels to image pixels for a camera at ``X_WC``."""
        X_CW = invert_pose(X_WC)
        R, t = X_CW[:3, :3], X_CW[:3, 3]
        columns = np.column_stack(
            (
                R @ self.axis_u_W * self.pixel_size_m,
                R @ self.axis_v_W * self.pixel_size_m,
                R @ self.origin_W + t,
            )
        )
        return intrinsics.K @ columns


def render_planes(
    planes: list[TexturedPlane],
    intrinsics: CameraIntrinsics,
    X_WC,
    background: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Render textured planes seen from ``X_WC``: (gray uint8 image, depth float64 image in m).

    Depth is the camera-frame z (m) of the nearest plane at each pixel, ``inf`` where no plane
    is seen (those pixels get the ``background`` grey level).
    """
    X_WC = as_pose(X_WC, "X_WC")
    width, height = intrinsics.width, intrinsics.height
    image = np.full((height, width), background, dtype=np.uint8)
    depth = np.full((height, width), np.inf)
    xs, ys = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    ray_x = (xs - intrinsics.cx) / intrinsics.fx
    ray_y = (ys - intrinsics.cy) / intrinsics.fy
    X_CW = invert_pose(X_WC)
    for plane in planes:
        H = plane.homography(intrinsics, X_WC)
        warped = cv2.warpPerspective(
            plane.texture, H, (width, height), flags=cv2.INTER_LINEAR, borderValue=0
        )
        coverage = cv2.warpPerspective(
            np.full(plane.texture.shape, 255, np.uint8),
            H,
            (width, height),
            flags=cv2.INTER_NEAREST,
            borderValue=0,
        )
        n_C = X_CW[:3, :3] @ plane.normal_W
        q_C = X_CW[:3, :3] @ plane.origin_W + X_CW[:3, 3]
        denominator = n_C[0] * ray_x + n_C[1] * ray_y + n_C[2]
        with np.errstate(divide="ignore", invalid="ignore"):
            z = float(n_C @ q_C) / denominator
        visible = (coverage > 0) & (z > 1e-6) & (z < depth)
        image[visible] = warped[visible]
        depth[visible] = z[visible]
    return image, depth


def wall_plane(
    x_m: float = 3.0,
    y_range_m: tuple[float, float] = (-2.0, 2.0),
    z_range_m: tuple[float, float] = (0.0, 2.5),
    pixel_size_m: float = 0.005,
    seed: int = 0,
    block_px: int = 8,
) -> TexturedPlane:
    """A textured wall in the plane ``x = x_m`` facing -x (towards a camera looking along +x).

    Texture columns run along -y (image right for a camera looking along +x, z up) and rows
    along -z (image down), so the texture appears upright.
    """
    width_px = round((y_range_m[1] - y_range_m[0]) / pixel_size_m)
    height_px = round((z_range_m[1] - z_range_m[0]) / pixel_size_m)
    return TexturedPlane(
        texture=random_texture(height_px, width_px, seed=seed, block_px=block_px),
        origin_W=np.array([x_m, y_range_m[1], z_range_m[1]]),
        axis_u_W=np.array([0.0, -1.0, 0.0]),
        axis_v_W=np.array([0.0, 0.0, -1.0]),
        pixel_size_m=pixel_size_m,
    )


def picture_plane(
    x_m: float = 1.6,
    top_left_yz_m: tuple[float, float] = (1.75, 2.0),
    size_px: tuple[int, int] = (500, 700),
    pixel_size_m: float = 0.005,
    seed: int = 2,
    n_shapes: int = 40,
) -> TexturedPlane:
    """A picture of flat-colour shapes (:func:`random_logo`, ``size_px`` = (height, width)) in
    the plane ``x = x_m`` facing -x, its top-left corner at ``(y, z) = top_left_yz_m``: few
    corners, large uniform regions, like the paper's target image."""
    return TexturedPlane(
        texture=random_logo(size_px[0], size_px[1], seed=seed, n_shapes=n_shapes),
        origin_W=np.array([x_m, top_left_yz_m[0], top_left_yz_m[1]]),
        axis_u_W=np.array([0.0, -1.0, 0.0]),
        axis_v_W=np.array([0.0, 0.0, -1.0]),
        pixel_size_m=pixel_size_m,
    )
