"""Visual-inertial scale correction of a monocular VO's map (plain Python, no Drake).

The VO takes its metric scale from the EKF when it initialises; the IMU measures it again in
flight: :class:`hapticnav.odometry.scale_drift.ScaleDriftEstimator` fits the ratio ``s`` of the
VO's translation to the IMU's over a sliding window. A map whose ``s`` is off by more than
the estimate's noise is rescaled by ``1 / s`` (:meth:`hapticnav.odometry.vo.MonocularVO.rescale`),
so its following poses are metric: the scale refinement of visual-inertial monocular SLAM
(Nützi et al., J. Intell. Robot. Syst. 2011; VINS-Mono, ORB-SLAM3), here on the map alone.

:class:`ScaleCorrector` decides, frame by frame, the factor by which the VO's map is scaled:

- a correction starts when the window's scale has been defined with at least
  ``min_excitation_m`` of excitation and beyond ``1 +- threshold`` (within ``early_s`` of
  the initialisation, ``late_threshold`` later: a map's scale error is its
  initialisation's, which the IMU shows in the first windows of motion; later readings are
  mostly the map's recent drift, and noisier) on the same side on every
  frame for :data:`CONFIRM_S` (a lone reading, the filter's first windows, is not a scale
  error); it scales the map by ``s ** -gain`` in all, ``s`` the median of those readings, in
  equal log steps over ``ramp_s`` (a pose jumps by the step times its distance from the
  point the map is scaled about: a ramp turns a jump into a short velocity error the EKF
  follows);
- then no correction for ``holdoff_s`` after the ramp's end: the estimator's window (its
  length) must hold only poses of the corrected map before its scale says anything new (the
  older ones are at the old scale and would call for the same correction again);
- a *persistent* error starts one too: every defined reading since the map's start or the last
  correction's hold-off enters a mean of ``log s`` weighted by its excitation squared (a
  reading's information); once the readings span at least :data:`PERSISTENT_MIN_WINDOWS`
  estimator windows (successive readings share most of their window, so a window's worth of
  frames counts as one independent reading), a mean beyond ``persistent_threshold`` and
  :data:`PERSISTENT_SIGMAS` standard errors (the readings' scatter over the square root of
  the windows they span) is corrected like the others, by ``exp(mean) ** -gain``. A map 3-4 %
  short since its initialisation reads so window after window, below both thresholds;
  the drift of a map that is metric on the whole scatters about 1;
- :meth:`ScaleCorrector.restart` (a new initialisation: a new map whose scale comes from the
  EKF) drops a correction under way and waits ``holdoff_s`` again.

Every correction is recorded (:attr:`ScaleCorrector.corrections`: start time, measured scale,
factor), counted and multiplied into :attr:`ScaleCorrector.accumulated` (the product of the
factors applied so far).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hapticnav.common.errors import check_interval, check_nonnegative, check_positive

#: A scale error must be read on every frame for this long before it is corrected, s.
CONFIRM_S = 0.5
#: A persistent error: the readings must span this many estimator windows, and their mean
#: must be this many standard errors from 1 (see the module docstring).
PERSISTENT_MIN_WINDOWS = 1.0
PERSISTENT_SIGMAS = 3.0


@dataclass(frozen=True)
class ScaleCorrection:
    """One correction: when it started, the scale that called for it, its total factor."""

    time_s: float
    scale: float
    factor: float
    #: ``"confirmed"`` (one side of the threshold for CONFIRM_S), ``"persistent"`` or
    #: ``"takeoff"`` (:meth:`ScaleCorrector.takeoff`).
    rule: str = "confirmed"


class ScaleCorrector:
    """The map's scale factor, frame by frame (see the module docstring).

    Args:
        threshold: the least ``|s - 1|`` corrected within ``early_s`` of the initialisation
            (above the estimate's noise).
        late_threshold: the least ``|s - 1|`` corrected later.
        early_s: how long after an initialisation ``threshold`` holds, s.
        min_excitation_m: the least excitation of a reading that may start a correction, m.
        gain: the fraction of the log scale error corrected, in (0, 1].
        ramp_s: the time over which a correction is spread, s (0: at once).
        holdoff_s: the wait after a correction's end (the estimator's window), s.
        rate_hz: the rate of :meth:`step`'s calls (the camera's), Hz.
        persistent_threshold: the least ``|log s|`` of the readings' mean a persistent
            correction needs (``inf``: none).
        window_s: the estimator's window, s (how many frames make an independent reading).
    """

    def __init__(
        self,
        *,
        threshold: float = 0.05,
        late_threshold: float = 0.08,
        early_s: float = 12.0,
        min_excitation_m: float = 0.03,
        gain: float = 0.5,
        ramp_s: float = 1.0,
        holdoff_s: float = 4.0,
        rate_hz: float = 30.0,
        persistent_threshold: float = math.inf,
        window_s: float = 4.0,
    ):
        check_interval("threshold", threshold, above=0.0, below=1.0)
        check_interval("gain", gain, above=0.0, at_most=1.0)
        check_interval("late_threshold", late_threshold, above=0.0, below=1.0)
        check_nonnegative("early_s", early_s)
        check_nonnegative("min_excitation_m", min_excitation_m)
        check_nonnegative("ramp_s", ramp_s)
        check_nonnegative("holdoff_s", holdoff_s)
        check_positive("rate_hz", rate_hz)
        check_interval("persistent_threshold", persistent_threshold, above=0.0, inf=True)
        check_positive("window_s", window_s)
        self.persistent_threshold = float(persistent_threshold)
        self._window_frames = float(window_s) * float(rate_hz)
        self._sums = [0.0, 0.0, 0.0, 0]  # sum w, sum w log s, sum w log^2 s, frames
        self.threshold = float(threshold)
        self.gain = float(gain)
        self.late_threshold = float(late_threshold)
        self.early_s = float(early_s)
        self._initialised_s = 0.0
        self.min_excitation_m = float(min_excitation_m)
        self._readings: list[float] = []  # the readings beyond the threshold, in a row
        self._since_s = math.nan
        self.holdoff_s = float(holdoff_s)
        self._ramp_steps = max(1, round(float(ramp_s) * float(rate_hz)))
        self.corrections: list[ScaleCorrection] = []
        self.accumulated = 1.0
        self._step_log = 0.0
        self._steps_left = 0
        self._ready_s = -math.inf

    @property
    def n_corrections(self) -> int:
        return len(self.corrections)

    @property
    def correcting(self) -> bool:
        """Whether a correction's ramp is under way."""
        return self._steps_left > 0

    def restart(self, t_s: float) -> None:
        """A new map (a new initialisation): no correction under way, none before
        ``t_s + holdoff_s``."""
        self._steps_left = 0
        self._ready_s = float(t_s) + self.holdoff_s
        self._initialised_s = float(t_s)
        self._readings.clear()
        self._sums = [0.0, 0.0, 0.0, 0]

    def early(self, t_s: float) -> bool:
        """Whether ``t_s`` is within ``early_s`` of the newest map's start."""
        return t_s - self._initialised_s <= self.early_s

    def _defined(self, scale: float, excitation_m: float) -> bool:
        """Whether a reading says anything: a positive scale with enough excitation."""
        return math.isfinite(scale) and scale > 0 and excitation_m >= self.min_excitation_m

    def _confirmed(self, t_s: float, scale: float, excitation_m: float) -> float | None:
        """The median of the readings once one side of the threshold held for CONFIRM_S."""
        threshold = self.threshold if self.early(t_s) else self.late_threshold
        if (
            not self._defined(scale, excitation_m)
            or t_s < self._ready_s
            or abs(scale - 1.0) <= threshold
        ):
            self._readings.clear()
            return None
        if self._readings and (self._readings[-1] > 1.0) != (scale > 1.0):
            self._readings.clear()
        if not self._readings:
            self._since_s = float(t_s)
        self._readings.append(float(scale))
        if t_s - self._since_s < CONFIRM_S:
            return None
        median = float(np.median(self._readings))
        self._readings.clear()
        return median

    def _persistent(self, t_s: float, scale: float, excitation_m: float) -> float | None:
        """The readings' weighted mean scale once it is a persistent error (see the module
        docstring), else None; readings count from ``holdoff_s`` after the map's start or the
        last correction."""
        if not math.isfinite(self.persistent_threshold):
            return None
        if not self._defined(scale, excitation_m) or t_s < self._ready_s:
            return None
        sums = self._sums
        w, log_s = excitation_m * excitation_m, math.log(scale)
        sums[0] += w
        sums[1] += w * log_s
        sums[2] += w * log_s * log_s
        sums[3] += 1
        windows = sums[3] / self._window_frames
        if windows < PERSISTENT_MIN_WINDOWS:
            return None
        mean = sums[1] / sums[0]
        spread = math.sqrt(max(sums[2] / sums[0] - mean * mean, 0.0))
        if abs(mean) < self.persistent_threshold:
            return None
        if abs(mean) < PERSISTENT_SIGMAS * spread / math.sqrt(windows):
            return None
        return math.exp(mean)

    def takeoff(self, t_s: float, scale: float) -> bool:
        """Starts a correction by ``1 / scale`` in full (``rule: "takeoff"``), the map's scale
        measured from its start at rest (:class:`hapticnav.odometry.scale_drift.TakeoffScaleFit`:
        the bias frozen at rest, so no gain below 1); it runs through :meth:`step`'s ramp.
        The initialisation's error is then measured: the map is no longer :meth:`early`, and
        the windowed readings need ``late_threshold`` (near their excitation floor they read
        several per cent off, which the early threshold would correct about the gauge).
        False (nothing started) while a correction's ramp is under way or for a scale that
        is not a number > 0."""
        if self._steps_left or not (math.isfinite(scale) and scale > 0):
            return False
        self._initialised_s = -math.inf
        self._readings.clear()
        self._start(t_s, scale, -math.log(scale), "takeoff")
        return True

    def _start(self, t_s: float, scale: float, total_log: float, rule: str) -> None:
        self._sums = [0.0, 0.0, 0.0, 0]
        self.corrections.append(
            ScaleCorrection(float(t_s), float(scale), math.exp(total_log), rule)
        )
        self._steps_left = self._ramp_steps
        self._step_log = total_log / self._ramp_steps

    def step(self, t_s: float, scale: float, excitation_m: float = 0.0) -> float:
        """The factor to scale the map by at this frame (1: none), given the estimator's
        ``(scale, excitation m)`` (a scale <= 0 or NaN: not defined now)."""
        if self._steps_left == 0:
            reading = scale
            scale, rule = self._confirmed(t_s, reading, excitation_m), "confirmed"
            persistent = self._persistent(t_s, reading, excitation_m)
            if scale is None and persistent is not None:
                scale, rule = persistent, "persistent"
            if scale is None:
                return 1.0
            self._start(t_s, scale, -self.gain * math.log(scale), rule)
        self._steps_left -= 1
        if self._steps_left == 0:
            self._ready_s = float(t_s) + self.holdoff_s
        factor = math.exp(self._step_log)
        self.accumulated *= factor
        return factor


def rescale_point(gauge_W, camera_W, factor: float, max_shift_m: float) -> np.ndarray:
    """The point a map is scaled about by ``factor``: its gauge ``gauge_W`` (where a scale
    error from the initialisation leaves the map right), unless that moves the camera at
    ``camera_W`` by more than ``max_shift_m`` (far from the gauge a scale error read now is
    mostly the map's recent drift, which a large move of the current pose does not undo);
    then the point on the way from the camera to the gauge that moves it by
    ``max_shift_m`` (the camera itself for 0). 3-vector, m."""
    gauge = np.asarray(gauge_W, dtype=float).reshape(3)
    camera = np.asarray(camera_W, dtype=float).reshape(3)
    shift = abs(float(factor) - 1.0) * float(np.linalg.norm(camera - gauge))
    if shift <= max_shift_m:
        return gauge
    return camera + (gauge - camera) * (max_shift_m / shift)
