"""The health monitors' logic (no Drake import).

Each check is fed, at the monitor's rate, what its block reads, and returns ``None`` while the
run is healthy, else the cause in one line (what, the value, the tolerance, since when). A
condition must hold for longer than its tolerance before it is a failure, so a short designed
fault (``docs/faults.md``) is survived and a lasting one is named.

Checks keep a little memory (since when a condition holds); they are small objects held in the
monitor block's abstract state.
"""

from __future__ import annotations

import math

import numpy as np

from hapticnav.health.params import HealthParams

#: What a monitor's verdict makes of the run: the camera, VO and EKF monitors fail it, the
#: divergence monitor says it diverged.
FAILED = "failed"
DIVERGED = "diverged"

#: Every STRIDE-th pixel (each axis) is what the camera check looks at: cheap, and a black,
#: empty or frozen image is so on every pixel.
STRIDE = 8

#: A sampled image whose every channel spans at most this many levels is *plain*: a camera in
#: front of an untextured surface renders it the same from every nearby pose, so that it stays
#: the same while the vehicle moves is no sign of a frozen camera (a rendered plain wall is one
#: colour; the margin covers rounding).
PLAIN_LEVELS = 2

#: Numeric code of the visual odometry's "lost" status (hapticnav.odometry.vo.STATUS_CODES).
VO_LOST = 5


class _Since:
    """When a condition started to hold (None while it does not)."""

    def __init__(self):
        self.t0: float | None = None

    def hold(self, t: float, condition: bool) -> float:
        """Records ``condition`` at ``t``; returns for how long it has held (0 when not)."""
        if not condition:
            self.t0 = None
            return 0.0
        if self.t0 is None:
            self.t0 = t
        return t - self.t0


def _plain(sample: np.ndarray) -> bool:
    """True when every channel of ``sample`` (H x W x C) spans at most :data:`PLAIN_LEVELS`."""
    channels = sample.reshape(-1, sample.shape[-1])
    return int((channels.max(axis=0).astype(np.int16) - channels.min(axis=0)).max()) <= PLAIN_LEVELS


def _fmt_vec(v) -> str:
    return "[" + ", ".join(f"{x:.3g}" for x in v) + "]"


class CameraCheck:
    """An empty, black, frozen or late image (``health.camera_*``).

    *Frozen* is the same image (every pixel: a sample of every :data:`STRIDE`-th is compared
    each time, the whole image once that repeats) while the camera moved (the vehicle's position
    by more than :attr:`MOVED_M` or its attitude by more than :attr:`MOVED_RAD` since that image
    was first seen): a still vehicle in a still room renders the same image, which is no
    failure. Nor does a *plain* image count (every channel within :data:`PLAIN_LEVELS`: an
    untextured wall filling the view looks the same from every nearby pose); a camera frozen on
    a plain image is therefore not named until the image it repeats has some structure.
    *Late* applies only to a camera that reports its images' capture times (the background
    render): an image older than ``frame_age_s`` (the oldest a camera on time shows: one period
    plus its delay) by more than ``camera_late_s``.

    Args:
        params: the thresholds.
        frame_age_s: one camera period plus the render delay, s.
    """

    MOVED_M = 0.02
    MOVED_RAD = math.radians(1.0)

    def __init__(self, params: HealthParams, frame_age_s: float = 0.0):
        self.p = params
        self._frame_age_s = float(frame_age_s)
        self._empty = _Since()
        self._black = _Since()
        self._frozen = _Since()
        self._previous: np.ndarray | None = None
        self._full: np.ndarray | None = None  # the whole image at the sample's first repeat
        self._pose_at_change: np.ndarray | None = None
        self._moved = False

    def update(self, t: float, rgba: np.ndarray, pose: np.ndarray, image_time_s=None):
        """``rgba``: the image (H x W x 4 uint8, or an empty array); ``pose``: the vehicle's
        ``[qw, qx, qy, qz, x, y, z]`` (ground truth) at ``t``; ``image_time_s``: the capture
        time of ``rgba`` if the camera reports one."""
        p = self.p
        if t < p.camera_startup_s:
            return None
        empty = rgba.size == 0
        held = self._empty.hold(t, empty)
        if empty:
            if held > p.camera_empty_s:
                return (
                    f"camera: no image (empty) for {held:.2f} s since t = {self._empty.t0:.2f} s "
                    f"(tolerance {p.camera_empty_s} s): the render failed"
                )
            return None
        sample = rgba[::STRIDE, ::STRIDE, :3]
        # Black: 99 % of the sampled values at or under the level (a failed render leaves a
        # few stray bright pixels on a black frame; a lit scene has far more than 1 %).
        flat = sample.reshape(-1)
        level = int(np.partition(flat, int(0.99 * (flat.size - 1)))[int(0.99 * (flat.size - 1))])
        black = level <= p.camera_black_level
        held = self._black.hold(t, black)
        if held > p.camera_black_s:
            return (
                f"camera: black image (99th percentile of the pixel levels {level} <= "
                f"{p.camera_black_level:g}) for {held:.2f} s since t = {self._black.t0:.2f} s "
                f"(tolerance {p.camera_black_s} s)"
            )
        same = self._previous is not None and np.array_equal(sample, self._previous)
        if same:
            # The sample repeats; a frozen camera repeats the whole image. A moving camera can
            # keep the sample: sideways past a view of horizontal edges (a far wall's and the
            # floor's seams) only pixels between the sampled ones change. The first repeat
            # keeps the whole image, and each next one is compared with it.
            if self._full is None:
                self._full = rgba[..., :3].copy()
            elif not np.array_equal(rgba[..., :3], self._full):
                same = False
        if not same:
            self._full = None
            self._previous = sample.copy()
            self._pose_at_change = np.array(pose[:7], dtype=float)
            self._moved = False
        elif not self._moved:
            self._moved = _moved(self._pose_at_change, pose, self.MOVED_M, self.MOVED_RAD)
        # A black image is the black check's (a blackout is not also a freeze); a plain one
        # looks the same from anywhere nearby.
        held = self._frozen.hold(t, same and self._moved and not black and not _plain(sample))
        if held > p.camera_frozen_s:
            return (
                f"camera: the same image for {held:.2f} s since t = {self._frozen.t0:.2f} s while "
                f"the vehicle moved (tolerance {p.camera_frozen_s} s): frozen"
            )
        if image_time_s is not None and math.isfinite(image_time_s):
            age = t - float(image_time_s)
            if age > self._frame_age_s + p.camera_late_s:
                return (
                    f"camera: the newest image was captured at {image_time_s:.3f} s, {age:.2f} s "
                    f"before now (a camera on time: at most {self._frame_age_s:.3f} s; "
                    f"tolerance {p.camera_late_s} s): the render is late"
                )
        return None


def _moved(pose0: np.ndarray, pose: np.ndarray, dist_m: float, angle_rad: float) -> bool:
    if np.linalg.norm(np.asarray(pose[4:7]) - pose0[4:7]) > dist_m:
        return True
    dot = abs(float(np.dot(pose0[:4], np.asarray(pose[:4]))))
    return 2.0 * math.acos(min(dot, 1.0)) > angle_rad


class VisualOdometryCheck:
    """Not initialised after ``health.vo_init_timeout_s``; lost for longer than
    ``health.vo_lost_s`` (the cause says how often the VO re-initialised meanwhile); its scale
    drifted (the ratio of its translation to the IMU's, ``odometry.scale_drift``) by more than
    ``health.vo_scale_drift`` on every observation for longer than ``health.vo_scale_drift_s``
    (an unobserved stretch longer than half of that, a hover, starts the count anew).

    Args:
        params: the thresholds.
    """

    def __init__(self, params: HealthParams):
        self.p = params
        self._lost = _Since()
        self._drift = _Since()
        self._observed_t = None  # the last observed scale's time, s

    def update(self, t: float, status_code: float, n_initialisations: float, scale=None):
        """``scale``: ``(scale, excitation m)`` of the VO against the IMU (a scale < 0: not
        observed now), or None without the estimate."""
        p = self.p
        if not (math.isfinite(status_code) and math.isfinite(n_initialisations)):
            return f"visual odometry: non-finite diagnostics (status {status_code})"
        if n_initialisations < 1 and t > p.vo_init_timeout_s:
            return (
                f"visual odometry: not initialised after {t:.2f} s (tolerance "
                f"{p.vo_init_timeout_s} s; status code {int(status_code)})"
            )
        held = self._lost.hold(t, int(status_code) == VO_LOST)
        if held > p.vo_lost_s:
            n = int(n_initialisations)
            again = f"re-initialised {n - 1} times" if n > 1 else "never re-initialised"
            return (
                f"visual odometry: lost for {held:.2f} s since t = {self._lost.t0:.2f} s "
                f"(tolerance {p.vo_lost_s} s; {again})"
            )
        if scale is not None:
            return self._scale(t, float(scale[0]), float(scale[1]))
        return None

    def _scale(self, t: float, scale: float, excitation_m: float):
        p = self.p
        if not (math.isfinite(scale) and scale > 0):
            return None  # not observed: the count neither starts nor ends
        # An unobserved stretch longer than half the tolerance (a hover) starts the count anew:
        # the drift must be seen for the tolerance, not a few poses either side of a hover.
        last, self._observed_t = self._observed_t, t
        if last is not None and t - last > 0.5 * p.vo_scale_drift_s:
            self._drift.hold(t, False)
        held = self._drift.hold(t, abs(scale - 1.0) > p.vo_scale_drift)
        if held > p.vo_scale_drift_s:
            return (
                f"visual odometry: scale drift: its translation is {scale:.3f} x the IMU's over "
                f"the last {p.vo_scale_window_s:g} s (allowed 1 +- {p.vo_scale_drift:g}; motion "
                f"{100 * excitation_m:.1f} cm) for {held:.2f} s since t = {self._drift.t0:.2f} s "
                f"(tolerance {p.vo_scale_drift_s} s)"
            )
        return None


class EkfCheck:
    """The filter's covariance or innovation blew up: a non-finite or too large position
    standard deviation, or every pose rejected for longer than ``health.ekf_rejection_s``.

    Args:
        params: the thresholds.
    """

    def __init__(self, params: HealthParams):
        self.p = params
        self._accepted = -1.0
        self._rejected_at_accept = 0.0
        self._t_accept = 0.0

    def update(self, t: float, sigma: np.ndarray, n_accepted: float, n_rejected: float, chi2):
        p = self.p
        if not np.all(np.isfinite(sigma)):
            return f"EKF: non-finite covariance (standard deviations {_fmt_vec(sigma)})"
        sigma_p = float(np.linalg.norm(sigma[0:3]))
        if sigma_p > p.ekf_max_position_sigma_m:
            return (
                f"EKF: position standard deviation {sigma_p:.3f} m > "
                f"{p.ekf_max_position_sigma_m} m (covariance blow-up)"
            )
        if n_accepted != self._accepted:
            self._accepted = n_accepted
            self._rejected_at_accept = n_rejected
            self._t_accept = t
        rejected = n_rejected - self._rejected_at_accept
        since = t - self._t_accept
        if rejected > 0 and since > p.ekf_rejection_s:
            return (
                f"EKF: {int(rejected)} poses rejected and none accepted for {since:.2f} s "
                f"(tolerance {p.ekf_rejection_s} s; last chi2 {chi2:.3g}): innovation blow-up"
            )
        return None


class DivergenceCheck:
    """Any non-finite value; the vehicle or its reference outside the room (plus
    ``health.room_margin_m``); ``|vehicle - reference|`` above ``health.max_tracking_error_m``.

    Args:
        params: the thresholds.
        room_size_m: the room's inner size ``[x, y, z]`` (centred in x and y, floor at z = 0).
        reference_name: what the reference is, for the message ("virtual slave", ...).
    """

    def __init__(self, params: HealthParams, room_size_m, reference_name: str = "reference"):
        self.p = params
        half = 0.5 * np.asarray(room_size_m, dtype=float)
        m = params.room_margin_m
        self.low = np.array([-half[0] - m, -half[1] - m, -m])
        self.high = np.array([half[0] + m, half[1] + m, room_size_m[2] + m])
        self.reference_name = reference_name

    def update(self, t: float, vehicle_state: np.ndarray, reference, others: dict):
        """``vehicle_state``: the plant's 13-vector; ``reference``: the position the vehicle
        is asked to be at (3) or None; ``others``: ``{name: vector}`` that must be finite."""
        if not np.all(np.isfinite(vehicle_state)):
            return f"vehicle state not finite (NaN or inf) at t = {t:.3f} s"
        for name, value in others.items():
            if not np.all(np.isfinite(value)):
                return f"{name} not finite (NaN or inf) at t = {t:.3f} s"
        p_WB = vehicle_state[4:7]
        cause = self._outside("vehicle", p_WB)
        if cause:
            return cause
        if reference is None:
            return None
        if not np.all(np.isfinite(reference)):
            return f"{self.reference_name} not finite (NaN or inf) at t = {t:.3f} s"
        cause = self._outside(self.reference_name, reference)
        if cause:
            return cause
        err = float(np.linalg.norm(p_WB - reference))
        if err > self.p.max_tracking_error_m:
            return (
                f"tracking error {err:.3f} m > {self.p.max_tracking_error_m} m "
                f"(vehicle {_fmt_vec(p_WB)} m, {self.reference_name} {_fmt_vec(reference)} m)"
            )
        return None

    def _outside(self, what: str, p) -> str | None:
        if np.all(p >= self.low) and np.all(p <= self.high):
            return None
        return (
            f"{what} at {_fmt_vec(p)} m, outside the room (allowed "
            f"{_fmt_vec(self.low)} to {_fmt_vec(self.high)} m, margin {self.p.room_margin_m} m)"
        )
