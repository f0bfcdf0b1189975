"""Scenario sections ``imu:`` and ``odometry:`` (plain dataclasses, no Drake import).

IMU defaults are those of a MEMS IMU of the class the paper's vehicle carries: the Kalibr noise
model of the EuRoC MAV data set's ADIS16448 on an AscTec Firefly (Burri et al., IJRR 2016,
``sensor.yaml`` of every EuRoC sequence): accelerometer noise density 2.0e-3 m/s^2/sqrt(Hz),
accelerometer bias random walk 3.0e-3 m/s^3/sqrt(Hz), gyroscope noise density 1.6968e-4
rad/s/sqrt(Hz), gyroscope bias random walk 1.9393e-5 rad/s^2/sqrt(Hz), at 200 Hz there (500 Hz
here, ``docs/design.md``). The discrete white noise of a sample is ``density * sqrt(rate_hz)``;
the bias advances per sample by ``random_walk / sqrt(rate_hz)`` times a unit normal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from hapticnav.common.errors import (
    check,
    check_bool,
    check_choice,
    check_fields,
    check_int,
    check_interval,
    check_nonnegative,
    check_positive,
    check_range,
    check_vector,
    dotted,
)

#: Allowed values of ``odometry.pose_source``.
POSE_SOURCES = ("ground_truth", "mocap", "noisy_truth", "visual_odometry")
#: Allowed values of ``odometry.visual_odometry.init_rotation``.
INIT_ROTATIONS = ("essential_matrix", "gyro")
#: Allowed values of ``odometry.feedback``.
FEEDBACK_CHOICES = ("ground_truth", "estimate")


@dataclass
class ImuParams:
    """The IMU on the vehicle body: the period means of its specific force and angular rate
    (``hapticnav.systems.imu.ImuSensors``) plus our noise model."""

    # Sample rate in Hz (default 500 Hz).
    rate_hz: float = 500.0
    # Accelerometer white-noise density, m/s^2/sqrt(Hz) (EuRoC ADIS16448: 2.0e-3).
    accel_noise_density: float = 2.0e-3
    # Accelerometer bias random walk, m/s^3/sqrt(Hz) (EuRoC ADIS16448: 3.0e-3).
    accel_bias_random_walk: float = 3.0e-3
    # Gyroscope white-noise density, rad/s/sqrt(Hz) (EuRoC ADIS16448: 1.6968e-4).
    gyro_noise_density: float = 1.6968e-4
    # Gyroscope bias random walk, rad/s^2/sqrt(Hz) (EuRoC ADIS16448: 1.9393e-5).
    gyro_bias_random_walk: float = 1.9393e-5
    # Accelerometer bias at t = 0 in the body frame, m/s^2 (a residual turn-on bias of a
    # calibrated MEMS accelerometer, a few centi-m/s^2).
    accel_initial_bias_m_per_s2: list[float] = field(default_factory=lambda: [0.03, -0.02, 0.05])
    # Gyroscope bias at t = 0 in the body frame, rad/s (~0.1 deg/s).
    gyro_initial_bias_rad_per_s: list[float] = field(
        default_factory=lambda: [0.002, -0.0015, 0.001]
    )

    def validate(self, prefix: str = "imu") -> None:
        """Checks every value; raises ConfigError naming ``prefix.field``."""
        check_range(dotted(prefix, "rate_hz"), self.rate_hz, 1.0, 10000.0)
        names = (
            "accel_noise_density",
            "accel_bias_random_walk",
            "gyro_noise_density",
            "gyro_bias_random_walk",
        )
        check_fields(check_nonnegative, prefix, self, names)
        names = ("accel_initial_bias_m_per_s2", "gyro_initial_bias_rad_per_s")
        check_fields(check_vector, prefix, self, names, 3)


@dataclass
class MocapParams:
    """``pose_source: mocap``: the external motion-capture tracker of the paper's experiments."""

    # Measurement rate in Hz.
    rate_hz: float = 100.0
    # White noise of each position coordinate, m (the external tracker's, 0.5 mm).
    position_noise_m: float = 0.0005
    # White noise of each attitude axis, deg (a marker constellation of ~0.3 m: ~0.1 deg).
    attitude_noise_deg: float = 0.1
    # Time from the capture to the measurement's delivery to the EKF, s.
    latency_s: float = 0.005

    def validate(self, prefix: str = "odometry.mocap") -> None:
        """Checks every value; raises ConfigError naming ``prefix.field``."""
        _check_source(prefix, self)


@dataclass
class NoisyTruthParams:
    """``pose_source: noisy_truth``: ground truth + white noise + a random-walk drift.

    A stand-in for a visual pose whose error statistics are set here: the measurement is
    ``p + d_p + n_p`` and ``R exp(d_th + n_th)``, with white ``n`` (std below) and drifts ``d``
    that random-walk with the given density (std grows as ``density * sqrt(t)``).
    """

    # Measurement rate in Hz (the camera's 30 Hz).
    rate_hz: float = 30.0
    # White noise of each position coordinate, m.
    position_noise_m: float = 0.005
    # White noise of each attitude axis, deg.
    attitude_noise_deg: float = 0.3
    # Position drift random walk, m/sqrt(s) (1 cm after 25 s).
    position_drift_m_per_sqrt_s: float = 0.002
    # Attitude drift random walk, deg/sqrt(s).
    attitude_drift_deg_per_sqrt_s: float = 0.02
    # Time from the image capture to the measurement's delivery, s (one camera period).
    latency_s: float = 0.033

    def validate(self, prefix: str = "odometry.noisy_truth") -> None:
        """Checks every value; raises ConfigError naming ``prefix.field``."""
        _check_source(prefix, self)
        names = ("position_drift_m_per_sqrt_s", "attitude_drift_deg_per_sqrt_s")
        check_fields(check_nonnegative, prefix, self, names)


def _check_source(prefix: str, p) -> None:
    check_range(dotted(prefix, "rate_hz"), p.rate_hz, 0.1, 1000.0)
    check_fields(check_nonnegative, prefix, p, ("position_noise_m", "attitude_noise_deg"))
    check_range(dotted(prefix, "latency_s"), p.latency_s, 0.0, 0.4)


@dataclass
class VisualOdometryParams:
    """``pose_source: visual_odometry``: the PTAM-like monocular VO on the camera images."""

    # Shi-Tomasi corners detected per keyframe (new landmarks are seeded from these).
    max_corners: int = 400
    # Shi-Tomasi quality level (fraction of the best corner's score).
    corner_quality: float = 0.01
    # Minimum distance between corners, px.
    corner_min_distance_px: float = 12.0
    # LK window side, px.
    lk_window_px: int = 21
    # LK pyramid levels.
    lk_levels: int = 4
    # Forward-backward LK check, px.
    fb_max_error_px: float = 1.0
    # Initialisation: the second keyframe is taken once the EKF's IMU-propagated position
    # moved this far from the first one, m (sets the metric scale of the map: a longer
    # baseline dilutes the EKF's error, a shorter one gives it less time to grow).
    init_baseline_m: float = 0.25
    # The initialisation's relative rotation between its two keyframes: "essential_matrix"
    # (the images') or "gyro" (the EKF's attitudes, the direction of the baseline then solved
    # from the images given it). On far points a small rotation and the baseline look alike,
    # and the essential matrix's rotation error biases every depth, hence the map's scale
    # against the later keyframes' (docs/odometry.md, "Visual odometry").
    init_rotation: str = "gyro"
    # Before the map exists, a median image motion of the tracked corners below this, once
    # the best pure rotation is taken out, means the camera has not translated: the first
    # keyframe's position (with that rotation) is reported as the measurement, px at the
    # paper's focal length (527 px; scaled with the focal length at other resolutions): above
    # what a vehicle rocking and sliding a millimetre on the floor leaves, below what a few
    # millimetres of climb give.
    static_threshold_px: float = 0.25
    # ... and only while the EKF's IMU-propagated speed is below this, m/s (a take-off the
    # image cannot yet tell from rocking is not claimed static: the claim would teach the EKF
    # the climb's acceleration as an accelerometer bias).
    static_max_speed_m_per_s: float = 0.015
    # Stds reported with a static frame's pose, m and deg: a frame is static only while both
    # the image and the IMU say the vehicle rests (a vehicle on the floor does not move), and
    # the accelerometer bias the EKF learns from these frames sets the error of the metric
    # scale at initialisation (0.5 mm over the 0.5 s on the floor: about 1 % of the 0.25 m
    # baseline; 2 mm gave 4 %).
    static_position_sigma_m: float = 0.0005
    # Attitude std of a static frame, deg.
    static_attitude_sigma_deg: float = 0.06
    # A new keyframe is taken when the camera is this far from the nearest keyframe, m...
    keyframe_baseline_m: float = 0.25
    # ... or when fewer landmarks than this are tracked.
    keyframe_min_tracked: int = 80
    # PnP RANSAC inlier threshold, px.
    pnp_threshold_px: float = 2.0
    # Tracking is lost below this many PnP inliers (the VO then re-initialises).
    min_inliers: int = 20
    # Map points farther than this from the camera at triangulation are not added, m.
    max_depth_m: float = 8.0
    # Minimum parallax of a new landmark's two rays, deg.
    min_parallax_deg: float = 2.0
    # Least position std reported with a VO pose (the EKF's measurement noise), m: each pose
    # reports its fit's std where larger (few or bunched points; hapticnav.odometry.vo).
    position_sigma_m: float = 0.01
    # Least attitude std reported with a VO pose, deg (about a pose's own error; the errors of
    # successive poses are one map's, correlated, which the EKF's white-noise model does not
    # hold: docs/odometry.md, "Vision only").
    attitude_sigma_deg: float = 0.5
    # Time from the capture to the pose's delivery to the EKF (the processing latency), s.
    latency_s: float = 0.03
    # Visual-inertial scale correction: the map is rescaled by (a power of) the inverse of
    # its scale against the IMU's (the odometry's scale_drift over health.vo_scale_window_s)
    # where that is defined and off by more than scale_correction_threshold
    # (hapticnav.odometry.scale_correction); false: the scale stays the initialisation's.
    scale_correction: bool = True
    # The least |scale - 1| corrected: above the fit's error (on the spiral the fit read 7-8 %
    # below the map's true scale in windows of 3-5 cm excitation).
    scale_correction_threshold: float = 0.05
    # ... within scale_correction_gauge_s of the initialisation (the initialisation's scale
    # error, which the IMU shows in the first windows of motion); later this (the map's
    # recent drift: on the spiral and the vision-only experiment a correction of 3-4 % late
    # in the flight did more harm than good).
    scale_correction_late_threshold: float = 0.08
    # A persistent error may be corrected too, at any time: the excitation-weighted mean of
    # log(scale) over every reading since the map's start (or the last correction) beyond
    # this and three standard errors, once the readings span a window, about the gauge
    # (hapticnav.odometry.scale_correction; docs/odometry.md#scale-correction). .inf (the
    # default): none. 0.03 is above the fit's bias (its readings within 1.7 % of the maps'
    # true scale on the spiral and the procedural rooms).
    scale_correction_persistent_threshold: float = math.inf
    # The least excitation of the scale's fit (the IMU's displacement beyond constant velocity
    # and acceleration, RMS) for a correction, m (the monitor's, health.vo_scale_min_excitation_m:
    # a correction must come before the monitor's stop).
    scale_correction_min_excitation_m: float = 0.03
    # The fraction of the (log) scale error a correction removes, in (0, 1]: below 1 because
    # the fit reads the error larger than it is (the EKF learns part of it as an accelerometer
    # bias and a tilt).
    scale_correction_gain: float = 0.5
    # A correction is spread over this time, s (a pose moves by the correction times its
    # distance from the map's gauge, the first keyframe: a ramp, not a jump, for the EKF).
    scale_correction_ramp_s: float = 1.0
    # A correction scales the map about its gauge (the initialisation's first keyframe: a
    # scale error from the initialisation is all about it) unless that moves the current pose
    # by more than scale_correction_max_shift_m, m, within scale_correction_gauge_s of the
    # initialisation (while the IMU first shows the scale), s, and by more than
    # scale_correction_late_max_shift_m later (a scale error read then is mostly the map's
    # recent drift, which a large move of the pose does not undo); then about the point
    # towards the camera that moves it that much (0: about the camera).
    scale_correction_gauge_s: float = 12.0
    # The largest move of the pose within scale_correction_gauge_s of the initialisation, m.
    scale_correction_max_shift_m: float = 0.15
    # The largest move of the pose later, m.
    scale_correction_late_max_shift_m: float = 0.0
    # The take-off's scale: over this long after the last static frame of the first map (the
    # vehicle at rest at its known start), the map's scale is fitted against the IMU's
    # acceleration with the accelerometer bias frozen at its value at rest
    # (hapticnav.odometry.scale_drift.TakeoffScaleFit; needs the odometry's imu_integral) and
    # corrected in full about the gauge, once, with scale_correction (the same ramp and
    # shift bound), s; 0: no such fit.
    takeoff_scale_s: float = 5.0
    # Visual-inertial local bundle adjustment: the IMU's integrated acceleration between
    # consecutive keyframes of the last few seconds ties their positions and velocities in the
    # keyframe's bundle adjustment (hapticnav.odometry.bundle_adjustment.InertialChain); needs
    # the odometry's imu_integral, else (or false) the bundle adjustment is visual only.
    inertial_bundle_adjustment: bool = False

    def validate(self, prefix: str = "odometry.visual_odometry") -> None:
        """Checks every value; raises ConfigError naming ``prefix.field``."""
        names = ("max_corners", "lk_levels", "keyframe_min_tracked")
        check_fields(check_int, prefix, self, names, 1)
        # The VO's LK runs with MatchParams, whose window is at least 3 px.
        check_int(dotted(prefix, "lk_window_px"), self.lk_window_px, 3)
        check_int(dotted(prefix, "min_inliers"), self.min_inliers, 6)
        check_range(dotted(prefix, "corner_quality"), self.corner_quality, 1e-4, 1.0)
        names = (
            "corner_min_distance_px",
            "fb_max_error_px",
            "init_baseline_m",
            "static_threshold_px",
            "static_max_speed_m_per_s",
            "keyframe_baseline_m",
            "pnp_threshold_px",
            "max_depth_m",
            "min_parallax_deg",
            "position_sigma_m",
            "attitude_sigma_deg",
            "static_position_sigma_m",
            "static_attitude_sigma_deg",
        )
        check_fields(check_positive, prefix, self, names)
        check_range(dotted(prefix, "latency_s"), self.latency_s, 0.0, 0.4)
        check_choice(dotted(prefix, "init_rotation"), self.init_rotation, INIT_ROTATIONS)
        check_bool(dotted(prefix, "scale_correction"), self.scale_correction)
        check_bool(dotted(prefix, "inertial_bundle_adjustment"), self.inertial_bundle_adjustment)
        threshold = self.scale_correction_threshold
        check_interval(dotted(prefix, "scale_correction_threshold"), threshold, above=0, below=1)
        late = self.scale_correction_late_threshold
        check_interval(dotted(prefix, "scale_correction_late_threshold"), late, above=0, below=1)
        persistent = self.scale_correction_persistent_threshold
        field = dotted(prefix, "scale_correction_persistent_threshold")
        check_interval(field, persistent, above=0, inf=True)
        gain = self.scale_correction_gain
        check_interval(dotted(prefix, "scale_correction_gain"), gain, above=0, at_most=1)
        check_range(dotted(prefix, "scale_correction_ramp_s"), self.scale_correction_ramp_s, 0, 10)
        check_range(dotted(prefix, "takeoff_scale_s"), self.takeoff_scale_s, 0, 60)
        check_nonnegative(dotted(prefix, "scale_correction_gauge_s"), self.scale_correction_gauge_s)
        names = ("scale_correction_max_shift_m", "scale_correction_late_max_shift_m")
        check_fields(check_nonnegative, prefix, self, names)
        excitation = self.scale_correction_min_excitation_m
        check_nonnegative(dotted(prefix, "scale_correction_min_excitation_m"), excitation)


@dataclass
class OdometryParams:
    """The ``odometry`` block: the EKF fusing the IMU with a visual pose (paper: PTAM's role)."""

    # Where the pose measurement comes from: "ground_truth" (the EKF is bypassed: the plant's
    # state goes straight to the consumers; the ablation), "mocap" (the experiments' external
    # tracker), "noisy_truth" (truth + noise + drift) or "visual_odometry" (monocular VO on the
    # camera images).
    pose_source: str = "mocap"
    # What the low-level controller, the vision force and the perception read: "estimate"
    # (the EKF's 13-vector) or "ground_truth" (the plant state; the EKF still runs and is
    # logged). Ignored with pose_source ground_truth.
    feedback: str = "estimate"
    # Re-propagate from the measurement's capture time (true) or apply it as if it were taken
    # now (false; for the comparison).
    latency_compensation: bool = True
    # Length of the buffer of past states and IMU samples, s (longer than any latency).
    history_s: float = 0.5
    # Initial standard deviations of the EKF (the start pose is known).
    initial_position_sigma_m: float = 0.005
    # Initial velocity std, m/s.
    initial_velocity_sigma_m_per_s: float = 0.02
    # Initial attitude std, deg.
    initial_attitude_sigma_deg: float = 0.5
    # Initial accelerometer-bias std, m/s^2.
    initial_accel_bias_sigma_m_per_s2: float = 0.1
    # Initial gyroscope-bias std, rad/s.
    initial_gyro_bias_sigma_rad_per_s: float = 0.01
    # Measurements with a squared Mahalanobis distance above this are rejected as outliers
    # (6 dof; 0 disables the gate)...
    outlier_chi2: float = 200.0
    # ... unless this many were rejected in a row (then the filter accepts and re-converges).
    max_consecutive_rejections: int = 10
    # The ``valid`` output drops to 0 when no pose was accepted for this long, s.
    max_correction_age_s: float = 1.0
    # The external tracker.
    mocap: MocapParams = field(default_factory=MocapParams)
    # The noisy stand-in.
    noisy_truth: NoisyTruthParams = field(default_factory=NoisyTruthParams)
    # The monocular visual odometry.
    visual_odometry: VisualOdometryParams = field(default_factory=VisualOdometryParams)

    def validate(self, prefix: str = "odometry") -> None:
        """Checks every value; raises ConfigError naming ``prefix.field``."""
        check_choice(dotted(prefix, "pose_source"), self.pose_source, POSE_SOURCES)
        check_choice(dotted(prefix, "feedback"), self.feedback, FEEDBACK_CHOICES)
        check_bool(dotted(prefix, "latency_compensation"), self.latency_compensation)
        check_range(dotted(prefix, "history_s"), self.history_s, 0.01, 5.0)
        names = (
            "initial_position_sigma_m",
            "initial_velocity_sigma_m_per_s",
            "initial_attitude_sigma_deg",
            "initial_accel_bias_sigma_m_per_s2",
            "initial_gyro_bias_sigma_rad_per_s",
            "max_correction_age_s",
        )
        check_fields(check_positive, prefix, self, names)
        check_nonnegative(dotted(prefix, "outlier_chi2"), self.outlier_chi2)
        rejections = self.max_consecutive_rejections
        check_int(dotted(prefix, "max_consecutive_rejections"), rejections, 1)
        for name in ("mocap", "noisy_truth", "visual_odometry"):
            getattr(self, name).validate(dotted(prefix, name))
        latency = {
            "mocap": self.mocap.latency_s,
            "noisy_truth": self.noisy_truth.latency_s,
            "visual_odometry": self.visual_odometry.latency_s,
        }.get(self.pose_source, 0.0)
        check(
            latency < self.history_s,
            dotted(prefix, "history_s"),
            self.history_s,
            f"longer than the pose source's latency_s ({latency!r})",
        )


def imu_white_noise_std(density: float, rate_hz: float) -> float:
    """Std of one discrete sample of white noise with ``density`` (unit/sqrt(Hz))."""
    return density * math.sqrt(rate_hz)
