"""Real images from real cameras with known geometry, from installed packages (no download).

The perception is tested and benchmarked on them, not only on our renders:

* :func:`motorcycle` — Middlebury 2014 "Motorcycle" rectified stereo pair with ground-truth
  disparity, shipped inside the scikit-image wheel (``skimage/data/motorcycle_*``; a test
  dependency). Quarter resolution 741 x 500 px, f = 994.978 px, baseline 193.001 mm, the right
  camera's principal point 31.086 px to the right of the left one's (``doffs``, in
  ``K_right``).
* :func:`aloe` — Middlebury 2006 "Aloe" rectified stereo pair with ground-truth disparity
  (integer, full size 1282 x 1110 px), shipped by Debian's ``opencv-doc`` package
  (``examples/data/aloe{L,R,GT}``). Its focal length (3740 px) and baseline (160 mm) are
  known, but not the principal points' offset, so its metric depths are not: it is evaluated
  on the matches' disparities with an unbounded depth interval.
* :func:`graffiti` — two real photographs of a graffiti wall from viewpoints ~30 deg apart and
  their ground-truth homography (Oxford affine-covariant set, Debian's ``opencv-doc``).
* :func:`photographs` — real photographs shipped with scikit-image (targets and negatives for
  the target detector).

Each loader raises :class:`DataUnavailable` (with the package to install) when its package is
missing, so a test can skip with that reason.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import cv2
import numpy as np

#: Where Debian's ``opencv-doc`` package puts OpenCV's sample data.
OPENCV_DOC_DATA = "/usr/share/doc/opencv-doc/examples/data"


class DataUnavailable(RuntimeError):
    """The package that ships a data set is not installed (the message says which)."""


@dataclass
class StereoPair:
    """A rectified stereo pair with ground-truth disparity, as a two-camera problem.

    Attributes:
        name: data set name.
        left: uint8 grey left image (H, W).
        right: uint8 grey right image (H, W).
        disparity_px: (H, W) float64 ground-truth disparity of the left image's pixels, px
            (``u_right = u_left - d`` in each image's own pixels; NaN where unknown).
        K: 3x3 intrinsics of the left image, px.
        baseline_m: distance between the two camera centres, m (the right camera is at
            ``+baseline`` along the left camera's x).
        K_right: 3x3 intrinsics of the right image, px (None = ``K``).
        depth_known: False when the metric depth is not known (only the disparity is): it
            is then matched with an unbounded depth interval and checked on its matches.
    """

    name: str
    left: np.ndarray
    right: np.ndarray
    disparity_px: np.ndarray
    K: np.ndarray
    baseline_m: float
    K_right: np.ndarray | None = None
    depth_known: bool = True

    @property
    def X_WC_left(self) -> np.ndarray:
        """Pose of the left camera (the world frame)."""
        return np.eye(4)

    @property
    def X_WC_right(self) -> np.ndarray:
        """Pose of the right camera: ``baseline_m`` along the left camera's x."""
        X = np.eye(4)
        X[0, 3] = self.baseline_m
        return X

    def disparity_errors_px(self, uv_left, uv_right) -> np.ndarray:
        """|measured - true| disparity (N,) of matches, px (NaN where the truth is unknown).

        The truth is read at the left pixel's nearest integer position; the vertical offset
        of a match is not counted (it is bounded by the epipolar gate).
        """
        uv_left = np.asarray(uv_left, dtype=np.float64).reshape(-1, 2)
        uv_right = np.asarray(uv_right, dtype=np.float64).reshape(-1, 2)
        h, w = self.disparity_px.shape
        cols = np.clip(np.rint(uv_left[:, 0]).astype(np.int64), 0, w - 1)
        rows = np.clip(np.rint(uv_left[:, 1]).astype(np.int64), 0, h - 1)
        truth = self.disparity_px[rows, cols]
        return np.abs((uv_left[:, 0] - uv_right[:, 0]) - truth)


def _gray(rgb: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)


def _skimage_data():
    try:
        import skimage.data  # noqa: PLC0415 (optional test dependency)
    except ImportError as error:
        raise DataUnavailable(
            "scikit-image is not installed (it ships the data: pip install -e '.[test]')"
        ) from error
    return skimage.data


def motorcycle() -> StereoPair:
    """Middlebury 2014 Motorcycle (quarter size) from scikit-image's wheel.

    The two cameras share f = 994.978 px and the principal point's row (254.877 px), but the
    right camera's principal point is 31.086 px (``doffs``) to the right of the left one's:
    ``K_right`` differs from ``K``, and the scene's depth is ``f b / (d + doffs)`` (0.7-5 m).
    Given only ``K`` for both images, a matcher sees depths ``f b / d``, too large (a point at
    5 m appears beyond 25 m).
    """
    data = _skimage_data()
    try:
        left, right, disparity = data.stereo_motorcycle()
    except Exception as error:  # a fetch attempt means the file is not in the wheel
        raise DataUnavailable(
            f"scikit-image's stereo_motorcycle is not available: {error}"
        ) from error
    f, cx, cy, doffs, baseline = 994.978, 311.193, 254.877, 31.086, 0.193001
    disparity = np.asarray(disparity, dtype=np.float64)
    disparity[~np.isfinite(disparity)] = np.nan
    K = np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])
    K_right = K.copy()
    K_right[0, 2] += doffs
    return StereoPair("motorcycle", _gray(left), _gray(right), disparity, K, baseline, K_right)


def _opencv_doc(name: str) -> str:
    path = os.path.join(OPENCV_DOC_DATA, name)
    if not os.path.exists(path):
        raise DataUnavailable(
            f"{path} is missing (Debian package opencv-doc: apt-get install opencv-doc)"
        )
    return path


def aloe() -> StereoPair:
    """Middlebury 2006 Aloe (full size, integer ground truth) from Debian's opencv-doc.

    f = 3740 px and the baseline 160 mm are the data set's; the principal points' offset is
    unknown, hence ``depth_known`` False (match it with an unbounded depth interval).
    """
    left = cv2.imread(_opencv_doc("aloeL.jpg"), cv2.IMREAD_GRAYSCALE)
    right = cv2.imread(_opencv_doc("aloeR.jpg"), cv2.IMREAD_GRAYSCALE)
    truth = cv2.imread(_opencv_doc("aloeGT.png"), cv2.IMREAD_GRAYSCALE).astype(np.float64)
    truth[truth == 0] = np.nan  # 0 = unknown
    h, w = left.shape
    f = 3740.0
    K = np.array([[f, 0.0, (w - 1) / 2], [0.0, f, (h - 1) / 2], [0.0, 0.0, 1.0]])
    return StereoPair("aloe", left, right, truth, K, 0.16, depth_known=False)


@dataclass
class HomographyPair:
    """Two real photographs of a plane and the ground-truth homography (image 1 -> 2 px)."""

    name: str
    image_1: np.ndarray
    image_2: np.ndarray
    H_21: np.ndarray


def graffiti() -> HomographyPair:
    """Oxford "graffiti" images 1 and 3 (a ~30 deg change of viewpoint) and H1to3."""
    image_1 = cv2.imread(_opencv_doc("graf1.png"), cv2.IMREAD_GRAYSCALE)
    image_3 = cv2.imread(_opencv_doc("graf3.png"), cv2.IMREAD_GRAYSCALE)
    storage = cv2.FileStorage(_opencv_doc("H1to3p.xml"), cv2.FILE_STORAGE_READ)
    H = storage.getNode("H13").mat()
    storage.release()
    return HomographyPair("graffiti 1->3", image_1, image_3, np.asarray(H, dtype=np.float64))


#: scikit-image photographs used as targets and as negatives (all real photographs).
PHOTOGRAPHS = ("astronaut", "coffee", "chelsea", "rocket", "camera", "brick", "grass", "gravel")


def photographs() -> dict[str, np.ndarray]:
    """Real photographs shipped with scikit-image, as uint8 grey images, by name."""
    data = _skimage_data()
    images = {}
    for name in PHOTOGRAPHS:
        image = getattr(data, name)()
        images[name] = _gray(image) if image.ndim == 3 else np.ascontiguousarray(image)
    return images


def perspective_quad(
    size_wh, centre_uv, width_px: float, tilt_deg: float, f_px: float = 528.0
) -> np.ndarray:
    """Image corners (4, 2) px of a ``size_wh`` picture turned by ``tilt_deg`` about its
    vertical axis, seen by a pinhole of focal ``f_px`` with its centre at ``centre_uv`` and
    ``width_px`` wide when square-on (a real perspective, not an affine shear)."""
    w, h = float(size_wh[0]), float(size_wh[1])
    distance = f_px * 1.0 / width_px  # a picture 1 m wide, width_px wide at this distance
    half_w, half_h = 0.5, 0.5 * h / w
    tilt = np.radians(tilt_deg)
    corners = np.array([[-half_w, -half_h], [half_w, -half_h], [half_w, half_h], [-half_w, half_h]])
    x = corners[:, 0] * np.cos(tilt)
    z = distance + corners[:, 0] * np.sin(tilt)
    y = corners[:, 1]
    return np.column_stack((centre_uv[0] + f_px * x / z, centre_uv[1] + f_px * y / z))


def place_picture(scene: np.ndarray, picture: np.ndarray, quad_uv: np.ndarray):
    """Paste ``picture`` into a copy of ``scene`` at ``quad_uv`` (4, 2) px by its homography.

    Returns ``(image, H)`` with ``H`` the 3x3 homography from picture pixels to image pixels.
    """
    h, w = picture.shape
    source = np.float32([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]])
    H = cv2.getPerspectiveTransform(source, np.float32(quad_uv))
    size = (scene.shape[1], scene.shape[0])
    warped = cv2.warpPerspective(picture, H, size, flags=cv2.INTER_AREA)
    mask = cv2.warpPerspective(np.full_like(picture, 255), H, size, flags=cv2.INTER_NEAREST)
    image = scene.copy()
    image[mask > 0] = warped[mask > 0]
    return image, H


def occlude(image: np.ndarray, quad_uv: np.ndarray, fraction: float, occluder: np.ndarray):
    """Cover the left ``fraction`` of the quad's horizontal extent with a patch of
    ``occluder`` (another real photograph), full height: a partly hidden target."""
    if fraction <= 0.0:
        return image
    u0, v0 = np.floor(quad_uv.min(axis=0)).astype(int)
    u1, v1 = np.ceil(quad_uv.max(axis=0)).astype(int)
    u0, v0 = max(u0, 0), max(v0, 0)
    u1, v1 = min(u1, image.shape[1]), min(v1, image.shape[0])
    cut = u0 + int(round(fraction * (u1 - u0)))
    if cut <= u0 or v1 <= v0:
        return image
    patch = cv2.resize(occluder, (cut - u0, v1 - v0), interpolation=cv2.INTER_AREA)
    out = image.copy()
    out[v0:v1, u0:cut] = patch
    return out


__all__ = [
    "DataUnavailable",
    "HomographyPair",
    "StereoPair",
    "aloe",
    "graffiti",
    "motorcycle",
    "occlude",
    "perspective_quad",
    "photographs",
    "place_picture",
]
