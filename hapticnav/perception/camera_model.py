"""Pinhole camera model and pose helpers (paper, "Camera Model").

The paper projects a world point ``p`` to pixels with ``lambda [X_f, Y_f, 1]^T =
Omega [I 0] T_b^c p~``. Here the calibration matrix ``Omega`` is :attr:`CameraIntrinsics.K`
and the extrinsic chain ``T_b^c = T_v^c (T_v^b)^-1`` is the inverse of the camera pose
``X_WC`` (a 4x4 homogeneous matrix: the pose of camera frame C in world frame W, so
``p_W = X_WC @ [p_C, 1]``). The camera frame follows the Drake/OpenCV convention: x right,
y down, z forward along the optical axis. Pixel centres sit at integer coordinates (OpenCV's
and Drake's convention), so the principal point of an ideal camera is
``((width - 1) / 2, (height - 1) / 2)`` px.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hapticnav.common.arrays import as_points, as_pose
from hapticnav.common.errors import (
    ConfigError,
    check_bool,
    check_choice,
    check_fields,
    check_finite,
    check_int,
    check_interval,
    check_positive,
    dotted,
)

#: Paper camera (section "System Overview"/"Experiments"): 752 x 480 px, 71 x 49 deg FOV.
PAPER_WIDTH_PX = 752
PAPER_HEIGHT_PX = 480
PAPER_FOV_X_DEG = 71.0
PAPER_FOV_Y_DEG = 49.0


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics (no distortion) of a camera; all fields in pixels.

    Attributes:
        width: image width in px (number of columns).
        height: image height in px (number of rows).
        fx: focal length along x (columns), px (the paper's ``f alpha_x``).
        fy: focal length along y (rows), px (the paper's ``f alpha_y``).
        cx: principal point column, px (the paper's ``X_0``).
        cy: principal point row, px (the paper's ``Y_0``).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self):
        check_int("width", self.width, 1)
        check_int("height", self.height, 1)
        check_positive("fx", self.fx)
        check_positive("fy", self.fy)
        check_finite("cx", self.cx)
        check_finite("cy", self.cy)

    @classmethod
    def from_fov(
        cls,
        width_px: int = PAPER_WIDTH_PX,
        height_px: int = PAPER_HEIGHT_PX,
        fov_x_deg: float = PAPER_FOV_X_DEG,
        fov_y_deg: float = PAPER_FOV_Y_DEG,
    ) -> CameraIntrinsics:
        """Ideal intrinsics from image size (px) and full fields of view (deg).

        ``fx = (width / 2) / tan(fov_x / 2)``, ``fy = (height / 2) / tan(fov_y / 2)``, principal
        point at the image centre ``((width - 1) / 2, (height - 1) / 2)`` px (Drake's
        ``CameraInfo`` convention). Defaults are the paper's camera: 752 x 480 px, 71 x 49 deg.
        """
        check_int("width_px", width_px, 1)
        check_int("height_px", height_px, 1)
        check_interval("fov_x_deg", fov_x_deg, above=0, below=180, note="degrees")
        check_interval("fov_y_deg", fov_y_deg, above=0, below=180, note="degrees")
        fx = 0.5 * width_px / math.tan(math.radians(fov_x_deg) / 2.0)
        fy = 0.5 * height_px / math.tan(math.radians(fov_y_deg) / 2.0)
        return cls(
            width=int(width_px),
            height=int(height_px),
            fx=fx,
            fy=fy,
            cx=0.5 * width_px - 0.5,
            cy=0.5 * height_px - 0.5,
        )

    @classmethod
    def from_matrix(cls, K, width_px: int, height_px: int) -> CameraIntrinsics:
        """Intrinsics from a 3x3 calibration matrix ``K`` (px) and the image size (px)."""
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)):
            raise ValueError(f"K must be a finite 3x3 matrix; got shape {K.shape}")
        if abs(K[0, 1]) > 1e-9 or np.any(np.abs(K[2] - [0.0, 0.0, 1.0]) > 1e-9) or K[1, 0] != 0:
            raise ValueError(f"K must be [[fx,0,cx],[0,fy,cy],[0,0,1]] (no skew); got {K.tolist()}")
        return cls(
            width=int(width_px),
            height=int(height_px),
            fx=float(K[0, 0]),
            fy=float(K[1, 1]),
            cx=float(K[0, 2]),
            cy=float(K[1, 2]),
        )

    @property
    def K(self) -> np.ndarray:
        """The 3x3 calibration matrix (the paper's ``Omega``), px."""
        return np.array(
            [[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]], dtype=np.float64
        )

    @property
    def focal_mean_px(self) -> float:
        """Mean focal length ``(fx + fy) / 2``, px: converts pixel thresholds to normalised ones."""
        return 0.5 * (self.fx + self.fy)

    def normalize(self, pixels) -> np.ndarray:
        """Normalised image coordinates (N, 2) of pixel coordinates ``pixels`` (N, 2) px.

        ``x_n = (u - cx) / fx``, ``y_n = (v - cy) / fy``: the point ``[x_n, y_n, 1]`` lies on the
        pixel's optical ray in the camera frame, at unit depth.
        """
        uv = as_points(pixels, "pixels", dim=2)
        return np.column_stack(((uv[:, 0] - self.cx) / self.fx, (uv[:, 1] - self.cy) / self.fy))

    def denormalize(self, xn) -> np.ndarray:
        """Pixel coordinates (N, 2) px of normalised image coordinates ``xn`` (N, 2)."""
        xy = as_points(xn, "xn", dim=2)
        return np.column_stack((xy[:, 0] * self.fx + self.cx, xy[:, 1] * self.fy + self.cy))

    def project(self, p_C) -> np.ndarray:
        """Pixel coordinates (N, 2) px of camera-frame points ``p_C`` (N, 3) m.

        Points at or behind the image plane (``z <= 0``) project to NaN.
        """
        p = as_points(p_C, "p_C", dim=3)
        z = p[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = np.column_stack((self.fx * p[:, 0] / z + self.cx, self.fy * p[:, 1] / z + self.cy))
        uv[z <= 0.0] = np.nan
        return uv

    def in_image(self, pixels, margin_px: float = 0.0) -> np.ndarray:
        """Boolean mask (N,) of pixels (N, 2) px inside the image by at least ``margin_px``."""
        uv = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        with np.errstate(invalid="ignore"):
            return (
                (uv[:, 0] >= -0.5 + margin_px)
                & (uv[:, 0] <= self.width - 0.5 - margin_px)
                & (uv[:, 1] >= -0.5 + margin_px)
                & (uv[:, 1] <= self.height - 0.5 - margin_px)
            )

    def scaled(self, factor: float) -> CameraIntrinsics:
        """Intrinsics of the same camera with the image resized by ``factor`` (e.g. 0.5)."""
        check_positive("factor", factor)
        factor = float(factor)
        width = max(1, round(self.width * factor))
        height = max(1, round(self.height * factor))
        return CameraIntrinsics(
            width=width,
            height=height,
            fx=self.fx * factor,
            fy=self.fy * factor,
            cx=(self.cx + 0.5) * factor - 0.5,
            cy=(self.cy + 0.5) * factor - 0.5,
        )


def invert_pose(X_AB) -> np.ndarray:
    """Inverse ``X_BA`` of the 4x4 rigid transform ``X_AB`` (exact, via ``R^T``)."""
    X = as_pose(X_AB, "X_AB")
    X_inv = np.eye(4)
    X_inv[:3, :3] = X[:3, :3].T
    X_inv[:3, 3] = -X[:3, :3].T @ X[:3, 3]
    return X_inv


def relative_pose(X_WC1, X_WC2) -> np.ndarray:
    """Pose ``X_C1C2`` of camera 2 in camera 1 from the two world poses (4x4)."""
    return invert_pose(X_WC1) @ as_pose(X_WC2, "X_WC2")


def pose_from_rotation_translation(R_AB, p_AB) -> np.ndarray:
    """4x4 homogeneous transform from a 3x3 rotation and a 3-vector translation (m)."""
    X = np.eye(4)
    X[:3, :3] = np.asarray(R_AB, dtype=np.float64)
    X[:3, 3] = np.asarray(p_AB, dtype=np.float64).reshape(3)
    return as_pose(X, "X_AB")


def look_at(p_WC, p_W_target, up_W=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Camera pose ``X_WC`` at ``p_WC`` (m) looking at ``p_W_target`` (m), image-up along ``up_W``.

    Camera axes: z towards the target, x right, y down (so ``-y`` is as close to ``up_W`` as
    possible). Raises ValueError if the viewing direction is parallel to ``up_W``.
    """
    p_WC = np.asarray(p_WC, dtype=np.float64).reshape(3)
    z = np.asarray(p_W_target, dtype=np.float64).reshape(3) - p_WC
    norm = np.linalg.norm(z)
    if not np.isfinite(norm) or norm <= 0.0:
        raise ValueError(f"p_W_target must differ from p_WC; got distance {norm!r} m")
    z = z / norm
    up = np.asarray(up_W, dtype=np.float64).reshape(3)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise ValueError(f"up_W {up.tolist()} must not be parallel to the viewing direction")
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    return pose_from_rotation_translation(np.column_stack((x, y, z)), p_WC)


def pixel_rays_W(intrinsics: CameraIntrinsics, X_WC, pixels) -> tuple[np.ndarray, np.ndarray]:
    """World rays of pixels: origin ``p_WC`` (3,) m and unit directions (N, 3) in W."""
    X = as_pose(X_WC, "X_WC")
    xn = intrinsics.normalize(pixels)
    d_C = np.column_stack((xn, np.ones(len(xn))))
    d_W = d_C @ X[:3, :3].T
    d_W /= np.linalg.norm(d_W, axis=1, keepdims=True)
    return X[:3, 3].copy(), d_W


#: Highest camera rate, Hz (paper, "Camera Model": the camera delivers up to 87 fps).
MAX_CAMERA_RATE_HZ = 87.0


#: Render engines of the camera (``CameraParams.renderer``).
RENDERERS = ("vtk", "gl")


#: Time left, within one camera period, between an image's appearance and the next capture
#: (the perception processes the image this long after it appears), s.
RENDER_DELAY_MARGIN_S = 1e-3


@dataclass
class CameraParams:
    """The forward camera of the vehicle (scenario ``camera``; plain data, no Drake).

    Paper, "Camera Model" / "Experiments": a monocular 752 x 480 px camera with a 71 x 49 deg
    field of view, up to 87 fps. :meth:`intrinsics` gives the ideal pinhole model the Drake
    camera is built from (``hapticnav.systems.camera.AddCamera``).
    """

    # Frame rate in Hz (images rendered and processed per second); 0 < rate <= 87 (paper).
    rate_hz: float = 30.0
    # Image width in px (paper: 752).
    width_px: int = PAPER_WIDTH_PX
    # Image height in px (paper: 480).
    height_px: int = PAPER_HEIGHT_PX
    # Full horizontal field of view in degrees (paper: 71).
    fov_x_deg: float = PAPER_FOV_X_DEG
    # Full vertical field of view in degrees (paper: 49).
    fov_y_deg: float = PAPER_FOV_Y_DEG
    # Also render a depth image (float32, m). Off by default: depth adds ~5 ms per frame and
    # the perception uses the colour image only.
    depth: bool = False
    # Near clipping plane of the camera, m (nothing closer is rendered).
    clip_near_m: float = 0.05
    # Far clipping plane, m (the 9 m room's diagonal is ~12 m).
    clip_far_m: float = 30.0
    # Nearest valid depth of the depth image, m (closer: 0, as Drake encodes it).
    depth_min_m: float = 0.1
    # Farthest valid depth of the depth image, m (farther: inf).
    depth_max_m: float = 10.0
    # Image latency, s: the image captured at t_k is output from t_k + render_delay_s on (the
    # perception processes it 1 ms later). 0: rendered and output at t_k, in the simulation's
    # thread. > 0 with renderer gl: rendered in a worker process meanwhile, so the render
    # overlaps the control loop; with vtk: rendered at t_k in the simulation's thread (VTK
    # cannot render on another thread here), output later. The images are the same either
    # way. 0 <= value < 1 / rate_hz - 1 ms.
    render_delay_s: float = 0.0
    # Perception latency, s. 0: each frame is processed 1 ms after its image is there
    # (t_k + render_delay_s + 1 ms), in the simulation's thread, and the map and target estimate
    # include it at once. > 0: the perception starts then in a worker process while the
    # simulation goes on, and its results are published this much later (the simulation
    # waits there for a frame not done yet): the same results, later by this much, and the
    # perception overlaps the control loop. render_delay_s + 1 ms + value < 1 / rate_hz.
    # (Both 0 here, for systems wired by hand; a scenario's camera has 18 ms and 12 ms,
    # hapticnav.config.scenario.SCENARIO_CAMERA.)
    perception_delay_s: float = 0.0
    # Render engine: "gl" (the lean OpenGL engine of hapticnav.render: boxes and cylinders,
    # diffuse colours and textures, directional lights; cheaper per frame,
    # benchmarks/bench_render.py) or "vtk" (Drake's RenderEngineVtk, the reference, which
    # draws every Drake shape).
    renderer: str = "gl"
    # Smooth the colour image's polygon edges with a fast approximate anti-aliasing pass, as
    # Drake's VTK engine does to every colour image (so the gl engine's images are VTK's).
    # false (gl only: VTK always applies it): staircase edges, and about a third less render
    # time (benchmarks/bench_render.py); the perception works on both (tests/render).
    antialiasing: bool = True

    def intrinsics(self) -> CameraIntrinsics:
        """The ideal pinhole intrinsics (:meth:`CameraIntrinsics.from_fov`) of this camera."""
        return CameraIntrinsics.from_fov(
            self.width_px, self.height_px, self.fov_x_deg, self.fov_y_deg
        )

    def validate(self, prefix: str = "camera") -> None:
        """Check every value; raises ConfigError naming ``prefix.field``, value and range."""
        check_interval(
            dotted(prefix, "rate_hz"),
            self.rate_hz,
            above=0,
            at_most=MAX_CAMERA_RATE_HZ,
            note="paper: 87 fps",
        )
        check_fields(check_int, prefix, self, ("width_px", "height_px"), 8, 8192)
        for name in ("fov_x_deg", "fov_y_deg"):
            check_interval(
                dotted(prefix, name), getattr(self, name), above=0, below=180, note="degrees"
            )
        check_bool(dotted(prefix, "depth"), self.depth)
        near = ("clip_near_m", self.clip_near_m)
        check_positive(dotted(prefix, "clip_near_m"), self.clip_near_m)
        check_interval(dotted(prefix, "clip_far_m"), self.clip_far_m, above=near)
        check_interval(dotted(prefix, "depth_min_m"), self.depth_min_m, at_least=near)
        max_delay = 1.0 / self.rate_hz - RENDER_DELAY_MARGIN_S
        check_interval(
            dotted(prefix, "render_delay_s"),
            self.render_delay_s,
            at_least=0,
            below=max_delay,
            note=f"s: one camera period at rate_hz {self.rate_hz} "
            f"less {1e3 * RENDER_DELAY_MARGIN_S:.0f} ms for the processing",
        )
        check_interval(
            dotted(prefix, "perception_delay_s"),
            self.perception_delay_s,
            at_least=0,
            below=max_delay - self.render_delay_s,
            note=f"s: one camera period at rate_hz {self.rate_hz} less render_delay_s "
            f"{self.render_delay_s!r} and {1e3 * RENDER_DELAY_MARGIN_S:.0f} ms",
        )
        check_choice(dotted(prefix, "renderer"), self.renderer, RENDERERS)
        check_bool(dotted(prefix, "antialiasing"), self.antialiasing)
        if not self.antialiasing and self.renderer == "vtk":
            raise ConfigError(
                f"{dotted(prefix, 'antialiasing')}: got False with {dotted(prefix, 'renderer')} "
                "'vtk'; allowed: true with vtk (Drake's VTK engine anti-aliases every colour "
                "image), or renderer gl"
            )
        check_interval(
            dotted(prefix, "depth_max_m"),
            self.depth_max_m,
            above=("depth_min_m", self.depth_min_m),
            at_most=("clip_far_m", self.clip_far_m),
        )
