"""The scenario's ``health:`` thresholds and ``faults:`` list (no Drake import).

A health monitor ends the run when what it watches stays bad for longer than its tolerance; the
tolerances below are what a run of any room must meet, not tuned to ours: a camera that sends
no image, a black image or the same image for a second, a visual odometry that never starts or
stays lost, a filter whose position uncertainty exceeds half a metre, a vehicle or a reference
outside the room. ``docs/faults.md`` says what each fault does and which monitor it meets.
"""

from dataclasses import dataclass

from hapticnav.common.errors import (
    ConfigError,
    check,
    check_bool,
    check_choice,
    check_fields,
    check_interval,
    check_nonnegative,
    check_positive,
    check_range,
    check_vector,
    dotted,
)


@dataclass
class HealthParams:
    """Thresholds of the health monitors (blocks ``health_*``)."""

    # Run the monitors at all (false: no monitor block; a bad run then completes silently).
    enabled: bool = True
    # Rate of every monitor, Hz (a modest rate: the checks cost nothing at the control rates).
    rate_hz: float = 20.0
    # Camera: no judgement before this time, s (the first image may not be rendered yet).
    camera_startup_s: float = 0.5
    # Camera: an empty (zero-sized) image for longer than this ends the run, s.
    camera_empty_s: float = 0.5
    # Camera: a black image (99 % of the sampled pixel levels at or under camera_black_level)
    # for longer than this ends the run, s.
    camera_black_s: float = 1.0
    # Camera: a pixel level (0-255) at or under which a pixel counts as black.
    camera_black_level: float = 10.0
    # Camera: the same image (every sampled pixel equal) for longer than this ends the run, s.
    camera_frozen_s: float = 1.0
    # Camera (background render in its worker process only): an image older than one camera
    # period plus the render delay by more than this ends the run, s (a stalled render).
    camera_late_s: float = 0.5
    # Visual odometry: not initialised this long after the start ends the run, s.
    vo_init_timeout_s: float = 15.0
    # Visual odometry: lost for longer than this ends the run, s.
    vo_lost_s: float = 2.0
    # Visual odometry: a scale drift of its translation against the IMU's (the ratio over
    # vo_scale_window_s, hapticnav.odometry.scale_drift) beyond this fraction of 1 ends the run.
    # 0.125 is the eq. (1) field's reach over the safety layer's margin (d_safe / d_t = 0.15 m
    # / 1.2 m): with a larger scale error a surface at the field's reach is misplaced by more
    # than the safety distance the layer keeps.
    vo_scale_drift: float = 0.125
    # Visual odometry: the scale drifted on every observation for longer than this, s (an
    # observation needs motion: the poses of a hover or a glide at constant speed do not show
    # the scale and neither start nor end the count).
    vo_scale_drift_s: float = 1.0
    # Visual odometry: the window of the scale's fit, s (changes of acceleration must show
    # within it: 4 s covers a teleoperated start and stop at the paper's walking speeds).
    vo_scale_window_s: float = 4.0
    # Visual odometry: the least RMS motion beyond constant velocity and acceleration in the
    # window for a scale, m. 3 cm: three times what the IMU's white noise alone integrates to
    # over the window (accel_noise_density * sqrt(T^3 / 3) = 2.0e-3 * sqrt(4^3 / 3) = 0.9 cm
    # for the ADIS16448 over 4 s) and three times the VO's 1 cm position sigma; below that the
    # ratio measures the sensors' noise, not the scale.
    vo_scale_min_excitation_m: float = 0.03
    # EKF: a position standard deviation above this ends the run, m.
    ekf_max_position_sigma_m: float = 0.5
    # EKF: every pose rejected (none accepted) for longer than this ends the run, s.
    ekf_rejection_s: float = 2.0
    # Divergence: the vehicle or the reference farther than this outside the room, m.
    room_margin_m: float = 0.5
    # Divergence: |vehicle position - reference| above this ends the run, m.
    max_tracking_error_m: float = 2.0
    # Worker processes (the background camera's render, the background perception): the
    # longest wait for one to be ready or to answer; a worker silent this long is stuck and
    # fails the run, naming it, s of wall time (generous: a start takes ~2 s, an answer ms).
    worker_deadline_s: float = 60.0

    def validate(self, prefix: str = "health") -> None:
        """Raises ConfigError naming ``prefix.<field>`` for the first bad field."""
        check_bool(dotted(prefix, "enabled"), self.enabled)
        check_positive(dotted(prefix, "rate_hz"), self.rate_hz)
        names = (
            "camera_startup_s",
            "camera_empty_s",
            "camera_black_s",
            "camera_frozen_s",
            "camera_late_s",
            "vo_init_timeout_s",
            "vo_lost_s",
            "ekf_rejection_s",
            "room_margin_m",
        )
        check_fields(check_nonnegative, prefix, self, names)
        check_range(dotted(prefix, "camera_black_level"), self.camera_black_level, 0.0, 254.0)
        names = (
            "ekf_max_position_sigma_m",
            "max_tracking_error_m",
            "worker_deadline_s",
            "vo_scale_drift",
            "vo_scale_window_s",
            "vo_scale_min_excitation_m",
        )
        check_fields(check_positive, prefix, self, names)
        check_nonnegative(dotted(prefix, "vo_scale_drift_s"), self.vo_scale_drift_s)


#: The fault kinds and the extra fields each takes (every kind has t_start_s and t_end_s).
FAULT_KINDS = {
    "camera_blackout": (),
    "camera_freeze": (),
    "pose_dropout": (),
    "imu_bias_step": ("accel_bias_m_per_s2", "gyro_bias_rad_per_s"),
    "channel_blackout": (),
    "delay_spike": ("extra_delay_s",),
    "operator_release": (),
}
#: The fault kinds that act on the camera's images.
CAMERA_FAULTS = ("camera_blackout", "camera_freeze")


@dataclass
class Fault:
    """One injected fault over ``[t_start_s, t_end_s)`` (see ``docs/faults.md``).

    ``kind`` is required; a kind's own fields (:data:`FAULT_KINDS`) are given only on a fault of
    that kind (unset: ``None``; a field of another kind is refused, never ignored).
    """

    # One of FAULT_KINDS: camera_blackout, camera_freeze, pose_dropout, imu_bias_step,
    # channel_blackout, delay_spike, operator_release (required: no default kind).
    kind: str = ""
    # Start of the fault, s of simulated time.
    t_start_s: float = 0.0
    # End of the fault (exclusive), s; after it the block behaves normally again.
    t_end_s: float = 1.0
    # delay_spike only (required): latency added to each direction of the channel during the
    # fault, s (at most the channel's buffer, see Scenario validation).
    extra_delay_s: float | None = None
    # imu_bias_step only: accelerometer bias added during the fault, m/s^2 (body frame; unset:
    # zero).
    accel_bias_m_per_s2: list[float] | None = None
    # imu_bias_step only: gyroscope bias added during the fault, rad/s (body frame; unset:
    # zero).
    gyro_bias_rad_per_s: list[float] | None = None

    def validate(self, prefix: str) -> None:
        """Raises ConfigError naming ``prefix.<field>`` for the first bad field."""
        kinds = list(FAULT_KINDS)
        if self.kind == "":
            raise ConfigError(
                f"{dotted(prefix, 'kind')}: missing; allowed: one of {kinds} (a fault must "
                "say what it does)"
            )
        check_choice(dotted(prefix, "kind"), self.kind, kinds)
        check_nonnegative(dotted(prefix, "t_start_s"), self.t_start_s)
        check_interval(dotted(prefix, "t_end_s"), self.t_end_s, above=("t_start_s", self.t_start_s))
        own = FAULT_KINDS[self.kind]
        for name in KIND_FIELDS:
            value = getattr(self, name)
            if value is not None and name not in own:
                fields = ", ".join(["kind", "t_start_s", "t_end_s", *own])
                raise ConfigError(
                    f"{dotted(prefix, name)}: got {value!r}; allowed: not on a {self.kind} "
                    f"(its fields: {fields})"
                )
        if self.kind == "delay_spike":
            field_name = dotted(prefix, "extra_delay_s")
            if self.extra_delay_s is None:
                raise ConfigError(f"{field_name}: missing; allowed: a number > 0 for a delay_spike")
            check_positive(field_name, self.extra_delay_s)
        if self.kind == "imu_bias_step":
            for name in ("accel_bias_m_per_s2", "gyro_bias_rad_per_s"):
                if getattr(self, name) is not None:
                    check_vector(dotted(prefix, name), getattr(self, name), 3)
            if not any(v != 0 for v in self.biases()):
                raise ConfigError(
                    f"{dotted(prefix, 'accel_bias_m_per_s2')}: got {self.accel_bias_m_per_s2!r} "
                    f"(gyro {self.gyro_bias_rad_per_s!r}); allowed: a non-zero bias for an "
                    "imu_bias_step"
                )

    def biases(self) -> list[float]:
        """The accelerometer then the gyroscope bias (6; an unset one is zero)."""
        zero = [0.0, 0.0, 0.0]
        accel, gyro = self.accel_bias_m_per_s2, self.gyro_bias_rad_per_s
        return [*(zero if accel is None else accel), *(zero if gyro is None else gyro)]

    def as_dict(self) -> dict:
        """What ``metrics.json`` lists under ``faults``: the kind, its times and its fields
        (an unset bias as its zero)."""
        out = {"kind": self.kind, "t_start_s": self.t_start_s, "t_end_s": self.t_end_s}
        biases = self.biases()
        for name in FAULT_KINDS[self.kind]:
            out[name] = getattr(self, name)
        if self.kind == "imu_bias_step":
            out["accel_bias_m_per_s2"], out["gyro_bias_rad_per_s"] = biases[:3], biases[3:]
        return out

    def record(self, reached_s: float) -> dict:
        """:meth:`as_dict` of a run that reached ``reached_s``, with whether the fault acted
        in it: ``acted`` (it started before the run ended) and ``acted_s`` (how long it acted,
        s: its window cut at the run's end; 0 for a fault that never acted)."""
        out = self.as_dict()
        out["acted_s"] = max(min(self.t_end_s, reached_s) - self.t_start_s, 0.0)
        out["acted"] = self.t_start_s < reached_s
        return out


#: The fields of a fault that belong to one kind or another (FAULT_KINDS).
KIND_FIELDS = ("extra_delay_s", "accel_bias_m_per_s2", "gyro_bias_rad_per_s")


def validate_faults(faults: list[Fault], prefix: str = "faults") -> None:
    """Each fault valid; two faults of one kind do not overlap."""
    for i, f in enumerate(faults):
        f.validate(f"{prefix}[{i}]")
    for i, f in enumerate(faults):
        for j in range(i):
            g = faults[j]
            overlap = f.kind == g.kind and f.t_start_s < g.t_end_s and g.t_start_s < f.t_end_s
            check(
                not overlap,
                f"{prefix}[{i}].t_start_s",
                f.t_start_s,
                f"a {f.kind} that does not overlap {prefix}[{j}] ({g.t_start_s}-{g.t_end_s} s)",
            )


def windows(faults: list[Fault], kind: str) -> list[tuple[float, float]]:
    """The ``(t_start_s, t_end_s)`` of the faults of ``kind``, sorted."""
    return sorted((f.t_start_s, f.t_end_s) for f in faults if f.kind == kind)


def active(spans: list[tuple[float, float]], t: float) -> bool:
    """Whether ``t`` is inside one of the ``[start, end)`` spans."""
    return any(a <= t < b for a, b in spans)
