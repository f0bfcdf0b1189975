"""Keyframes, the finite-length keyframe buffer and the paper's pair selection.

Paper, "Obstacle Localization": the image flow, synchronised with the odometry, is stored in a
finite-length buffer of *keyframes* (image, pose, Shi-Tomasi corners). "The last image stored
in the buffer is considered as the first key-frame of the pair; the second one is chosen ... by
considering the latest one grabbed at a distance greater than a suitable threshold from the
first one. If no matches are found, a finite number of next images are considered until a
right pair is found. If this process fails, the map is not updated during this step."
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import cv2
import numpy as np

from hapticnav.common.arrays import as_gray_image, as_points, as_pose
from hapticnav.common.errors import (
    check_finite,
    check_int,
    check_interval,
    check_nonnegative,
    check_positive,
)


def detect_corners(
    gray: np.ndarray,
    max_corners: int = 300,
    quality: float = 0.01,
    min_distance_px: float = 7.0,
    block_size_px: int = 3,
    downscale: int = 1,
    mask: np.ndarray | None = None,
    grid: tuple[int, int] | None = None,
    floor_quality: float = 0.001,
) -> np.ndarray:
    """Shi-Tomasi corners (paper ref. [23]) of a grayscale image, (N, 2) float32 pixels.

    Args:
        gray: uint8 grayscale image (H, W).
        max_corners: at most this many corners (strongest first); 300 keeps LK within budget.
        quality: minimum accepted corner response relative to the strongest one (0..1).
        min_distance_px: minimum distance between returned corners, px (full resolution).
        block_size_px: size of the averaging block of the structure tensor, px.
        downscale: detect on the image shrunk by this integer factor (1 = full resolution;
            2 is ~4x cheaper) and scale the corners back to full-resolution pixels. Any image
            point can be tracked by LK, so the exact sub-pixel corner location is not needed.
        mask: optional uint8 mask (H, W), corners only where non-zero.
        grid: optional ``(columns, rows)``: the corners spread over the image by a grid of
            cells (:func:`_grid_corners`): those above ``quality`` times their *cell's*
            strongest response (and ``floor_quality`` times the image's), taken round robin
            over the cells up to ``max_corners``, so a photograph's smooth regions keep
            corners that a threshold relative to its sharpest detail refuses.
            None: OpenCV's ``goodFeaturesToTrack`` over the whole image.
        floor_quality: the grid's least response relative to the image's strongest (0..1).

    Returns:
        (N, 2) float32 ``(u, v)`` pixel coordinates; ``(0, 2)`` on a textureless image.
    """
    gray = as_gray_image(gray, "gray")
    check_int("max_corners", max_corners, 1)
    max_corners = int(max_corners)
    if not (0.0 < float(quality) < 1.0):
        raise ValueError(f"quality must be in (0, 1); got {quality!r}")
    check_positive("min_distance_px", min_distance_px)
    min_distance_px = float(min_distance_px)
    check_int("downscale", downscale, 1)
    downscale = int(downscale)
    if mask is not None:
        mask = as_gray_image(mask, "mask")
        if mask.shape != gray.shape:
            raise ValueError(f"mask must have the image shape {gray.shape}; got {mask.shape}")
    image = gray
    if downscale > 1:
        size = (max(1, gray.shape[1] // downscale), max(1, gray.shape[0] // downscale))
        image = cv2.resize(gray, size, interpolation=cv2.INTER_AREA)
        if mask is not None:
            mask = cv2.resize(mask, size, interpolation=cv2.INTER_NEAREST)
    if min(image.shape) < block_size_px + 2:
        return np.zeros((0, 2), np.float32)
    if grid is not None:
        corners = _grid_corners(
            image,
            grid,
            max_corners,
            float(quality),
            float(floor_quality),
            max(1.0, min_distance_px / downscale),
            int(block_size_px),
            mask,
        )
        if downscale > 1:
            corners = (corners + 0.5) * downscale - 0.5
        return corners
    corners = cv2.goodFeaturesToTrack(
        image,
        maxCorners=max_corners,
        qualityLevel=float(quality),
        minDistance=max(1.0, min_distance_px / downscale),
        mask=mask,
        blockSize=int(block_size_px),
    )
    if corners is None:
        return np.zeros((0, 2), np.float32)
    corners = corners.reshape(-1, 2).astype(np.float32)
    if downscale > 1:
        corners = (corners + 0.5) * downscale - 0.5
    return corners


def _grid_corners(image, grid, max_corners, quality, floor_quality, min_distance, block, mask):
    """Shi-Tomasi corners spread by a ``(columns, rows)`` grid (see :func:`detect_corners`).

    The minimum-eigenvalue response once over the image; its local maxima within
    ``min_distance`` (a square window) above ``quality`` times their cell's strongest and
    ``floor_quality`` times the image's strongest; then ``max_corners`` of them taken round
    robin over the cells (each cell's strongest, then each cell's second, ...), so a cell
    with few corners leaves its share to the others. Vectorised (no loop over cells or
    pixels)."""
    columns, rows = int(grid[0]), int(grid[1])
    response = cv2.cornerMinEigenVal(image, block, ksize=3)
    peak = float(response.max())
    if not peak > 0:
        return np.zeros((0, 2), np.float32)
    radius = int(min_distance)
    kernel = np.ones((2 * radius + 1, 2 * radius + 1), np.uint8)
    local_max = (response >= cv2.dilate(response, kernel)) & (response > floor_quality * peak)
    if mask is not None:
        local_max &= mask > 0
    v, u = np.nonzero(local_max)
    if len(v) == 0:
        return np.zeros((0, 2), np.float32)
    strength = response[v, u]
    h, w = image.shape
    cell = (v * rows // h) * columns + (u * columns // w)
    cell_peak = np.zeros(columns * rows, np.float32)
    np.maximum.at(cell_peak, cell, strength)
    strong = strength >= quality * cell_peak[cell]
    v, u, strength, cell = v[strong], u[strong], strength[strong], cell[strong]
    order = np.lexsort((-strength, cell))  # by cell, strongest first within a cell
    cell_sorted = cell[order]
    first = np.searchsorted(cell_sorted, cell_sorted)  # index of each cell's first corner
    rank = np.empty(len(order), np.int64)
    rank[order] = np.arange(len(order)) - first  # 0 = the strongest of its cell
    # Round robin over the cells: every cell's strongest, then every cell's second, ...
    chosen = np.lexsort((-strength, rank))[:max_corners]
    return np.stack((u[chosen], v[chosen]), axis=1).astype(np.float32)


@dataclass
class Keyframe:
    """One keyframe: an image synchronised with the camera pose and its corners.

    Attributes:
        time_s: image time, s.
        gray: uint8 grayscale image (H, W).
        X_WC: 4x4 pose of the camera frame C (x right, y down, z forward) in the world W,
            from the odometry at the image time.
        corners: (N, 2) float32 Shi-Tomasi corners in pixels; ``None`` means "not detected
            yet" (filled by :func:`detect_corners` with default arguments on first use).
        sigma_position_m, sigma_attitude_rad: standard deviations of ``X_WC``'s position (m)
            and attitude (rad) as the odometry gives them (0: exact); the triangulation's
            filter weighs the pair by them (``TriangulationFilter.pose_uncertainty``).
    """

    time_s: float
    gray: np.ndarray
    X_WC: np.ndarray
    corners: np.ndarray | None = None
    #: Free-form slot for data callers attach to a keyframe (e.g. a frame index).
    extra: dict = field(default_factory=dict)
    sigma_position_m: float = 0.0
    sigma_attitude_rad: float = 0.0
    # ``gray`` as float32, and the array it was converted from (see gray_float32).
    _gray_float32: np.ndarray | None = field(default=None, init=False, repr=False, compare=False)
    _gray_converted: np.ndarray | None = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self):
        check_finite("time_s", self.time_s)
        self.time_s = float(self.time_s)
        self.gray = as_gray_image(self.gray, "gray")
        self.X_WC = as_pose(self.X_WC, "X_WC")
        if self.corners is not None:
            self.corners = as_points(self.corners, "corners", dim=2).astype(np.float32)
        check_nonnegative("sigma_position_m", self.sigma_position_m)
        check_nonnegative("sigma_attitude_rad", self.sigma_attitude_rad)
        self.sigma_position_m = float(self.sigma_position_m)
        self.sigma_attitude_rad = float(self.sigma_attitude_rad)

    @property
    def pose_sigma(self) -> tuple[float, float]:
        """``(sigma_position_m, sigma_attitude_rad)``."""
        return self.sigma_position_m, self.sigma_attitude_rad

    @property
    def p_WC(self) -> np.ndarray:
        """Camera position in W (3,), m."""
        return self.X_WC[:3, 3]

    def gray_float32(self) -> np.ndarray:
        """``gray`` as float32 (H, W), converted on first use and kept until ``gray`` is given
        another array (the patch sampler's input: a keyframe's patches are sampled in several
        frames' checks). Like the corners, it assumes ``gray`` is not changed in place."""
        if self._gray_converted is not self.gray:
            spare = self._gray_float32
            if spare is None or spare.shape != self.gray.shape:
                spare = np.empty(self.gray.shape, np.float32)
            np.copyto(spare, self.gray)
            self._gray_float32 = spare
            self._gray_converted = self.gray
        return self._gray_float32

    def _hand_over_float32(self, other: Keyframe) -> None:
        """Give ``other`` this keyframe's float32 array to convert its image into (this one
        converts again on its next use): a fresh array of an image's size costs the kernel
        about a millisecond to zero (a huge page), a used one nothing."""
        if self._gray_float32 is not None and other._gray_float32 is None:
            other._gray_float32, other._gray_converted = self._gray_float32, None
        self._gray_float32 = self._gray_converted = None

    def ensure_corners(self) -> np.ndarray:
        """The keyframe's corners, detecting them with default arguments if missing."""
        if self.corners is None:
            self.corners = detect_corners(self.gray)
        return self.corners


class KeyframeBuffer:
    """Finite-length keyframe buffer with the paper's pair selection.

    Args:
        capacity: maximum number of keyframes kept (the oldest is dropped first). At 30 Hz,
            60 keyframes span 2 s: at 0.1 m/s the vehicle moves 0.2 m, enough for a pair.
        baseline_min_m: minimum camera displacement of a pair, m (paper, Obstacle
            Localization: "distances in a range from 15-20 cm" give a well-conditioned
            triangulation with a good matching rate; default 0.15 m).
        baseline_max_m: maximum camera displacement of a pair, m (our addition: beyond it LK
            matching and odometry drift degrade; ``inf`` disables it).
        max_candidates: the number of pairs tried per step: the first plus the "finite number
            of next images" of the paper (default 3).
    """

    def __init__(
        self,
        capacity: int = 60,
        baseline_min_m: float = 0.15,
        max_candidates: int = 3,
        baseline_max_m: float = 0.6,
    ):
        check_int("capacity", capacity, 1)
        check_positive("baseline_min_m", baseline_min_m)
        check_interval("baseline_max_m", baseline_max_m, above=0, inf=True)
        self.capacity = int(capacity)
        self.baseline_min_m = float(baseline_min_m)
        self.baseline_max_m = float(baseline_max_m)
        if self.baseline_max_m <= self.baseline_min_m:
            raise ValueError(
                f"baseline_max_m must exceed baseline_min_m = {self.baseline_min_m} m; "
                f"got {baseline_max_m!r}"
            )
        check_int("max_candidates", max_candidates, 1)
        self.max_candidates = int(max_candidates)
        self._frames: deque[Keyframe] = deque(maxlen=self.capacity)

    def add(self, keyframe: Keyframe) -> None:
        """Append ``keyframe`` as the newest one (dropping the oldest when full).

        Raises ValueError if its time is earlier than the newest keyframe's.
        """
        if not isinstance(keyframe, Keyframe):
            raise ValueError(f"keyframe must be a Keyframe; got {type(keyframe)}")
        if self._frames and keyframe.time_s < self._frames[-1].time_s:
            raise ValueError(
                f"keyframe.time_s must not decrease; got {keyframe.time_s} s after "
                f"{self._frames[-1].time_s} s"
            )
        if len(self._frames) == self.capacity and self._frames[0] is not keyframe:
            # The oldest keyframe leaves: the new one converts its image into its array.
            self._frames[0]._hand_over_float32(keyframe)
        self._frames.append(keyframe)

    def clear(self) -> None:
        """Remove every keyframe."""
        self._frames.clear()

    def __len__(self) -> int:
        """Number of keyframes stored."""
        return len(self._frames)

    def __iter__(self):
        """Iterate from the oldest to the newest keyframe."""
        return iter(self._frames)

    @property
    def newest(self) -> Keyframe | None:
        """The most recently added keyframe, or None when empty."""
        return self._frames[-1] if self._frames else None

    def candidate_pairs(
        self, baseline_min_m: float | None = None
    ) -> list[tuple[Keyframe, Keyframe]]:
        """Keyframe pairs to try, in order (paper's selection); empty if none qualifies.

        The first keyframe of every pair is the newest one. The second is, for the first pair,
        the latest keyframe whose camera position is farther than ``baseline_min_m`` from the
        newest one; the following pairs use the next older keyframes that also satisfy the
        baseline range; at most ``max_candidates`` pairs. ``baseline_min_m`` (m, below
        ``baseline_max_m``) replaces the buffer's own least baseline for this call.
        """
        least = self.baseline_min_m if baseline_min_m is None else float(baseline_min_m)
        if len(self._frames) < 2:
            return []
        frames = list(self._frames)
        newest = frames[-1]
        older = frames[-2::-1]  # newest-first
        positions = np.array([frame.X_WC[:3, 3] for frame in older])
        distances = np.linalg.norm(positions - newest.X_WC[:3, 3], axis=1)
        eligible = np.flatnonzero((distances > least) & (distances <= self.baseline_max_m))
        return [(newest, older[i]) for i in eligible[: self.max_candidates]]
