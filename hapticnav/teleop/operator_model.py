"""The human operator: a passive impedance driven by a scripted schedule (no Drake import).

The paper assumes "the human operator ... to be passive" (Passivity). We model the hand as a
spring-damper towards a moving hand target::

    f_h = sat_{f_h,max}( K_h (p_des(t) - p_m) - B_h dp_m/dt )      [N, master frame = W]

while the hand is on the handle, and ``f_h = 0`` while it is off. The schedule is a list of
time-stamped :class:`OperatorSegment` s; the hand target ``p_des`` moves linearly from
``p_des_start_m`` to ``p_des_end_m`` over a segment. Each segment also says whether the force
feedback is displayed (``haptic_on``, the paper's Figs. 10-12 "haptic control state").
Outside every segment the hand is off and the feedback follows ``default_haptic_on``.
"""

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from hapticnav.common.errors import (
    ConfigError,
    check_finite,
    check_nonnegative,
    check_positive,
    check_vector,
)
from hapticnav.teleop import dotted, saturated, xyz

#: The piloted leg's goal (the paper's third period: piloted until the vehicle is inside the
#: target's attractive area): the operator goes on while the target's pull is under this, N (a
#: fifth of the attraction's 2.5 N gain: on its far branch about 4.2 m from the target) ...
PILOTED_UNTIL_PULL_N = 0.5
#: ... for at most this long past the leg's planned end, s.
PILOTED_MAX_EXTENSION_S = 3.0


@dataclass
class OperatorSegment:
    """One time slice of the operator's schedule: [t_start_s, t_end_s)."""

    # Start of the segment, s (inclusive).
    t_start_s: float = 0.0
    # End of the segment, s (exclusive); must be > t_start_s.
    t_end_s: float = 1.0
    # True: the hand holds the handle (impedance acts, dead-man/clutch engaged);
    # false: hands off (f_h = 0, clutch released, the master commands v* = 0).
    hand_on: bool = True
    # True: the force feedback f_f is displayed on the device during this segment (paper,
    # Figs. 10-12, "haptic control state" ON = 1).
    haptic_on: bool = True
    # Hand target at t_start_s in the master frame, m.
    p_des_start_m: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    # Hand target at t_end_s, m (linear interpolation in between).
    p_des_end_m: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    # A goal instead of a clock at the end (the paper's third period: the vehicle is piloted
    # until it is "inside the attractive area" of the target). With a pull > 0, N, the hand
    # keeps holding the segment's end target past t_end_s for as long as the target's
    # attraction on the vehicle (the vision force's attractive part) is weaker than it, for
    # at most max_extension_s; the operator decides every OperatorParams.reaction_time_s,
    # from one reaction time before t_end_s. 0: the segment ends at t_end_s.
    until_pull_N: float = 0.0
    # The longest extension past t_end_s, s (with until_pull_N > 0: > 0).
    max_extension_s: float = 0.0

    def validate(self, prefix: str) -> None:
        """Raises ConfigError naming ``prefix.<field>`` for the first bad field."""
        check_finite(dotted(prefix, "t_start_s"), self.t_start_s)
        check_finite(dotted(prefix, "t_end_s"), self.t_end_s)
        if not self.t_end_s > self.t_start_s:
            raise ConfigError(
                f"{dotted(prefix, 't_end_s')}: got {self.t_end_s!r}; allowed: a number > "
                f"t_start_s = {self.t_start_s!r}"
            )
        for name in ("hand_on", "haptic_on"):
            value = getattr(self, name)
            if not isinstance(value, bool):
                raise ConfigError(f"{dotted(prefix, name)}: got {value!r}; allowed: true or false")
        check_vector(dotted(prefix, "p_des_start_m"), self.p_des_start_m, 3)
        check_vector(dotted(prefix, "p_des_end_m"), self.p_des_end_m, 3)
        check_nonnegative(dotted(prefix, "until_pull_N"), self.until_pull_N)
        check_nonnegative(dotted(prefix, "max_extension_s"), self.max_extension_s)
        if self.until_pull_N > 0 and not self.hand_on:
            raise ConfigError(
                f"{dotted(prefix, 'until_pull_N')}: got {self.until_pull_N!r}; allowed: 0 on a "
                "hands-off segment (only a hand on the handle can go on piloting)"
            )
        if self.until_pull_N > 0 and not self.max_extension_s > 0:
            raise ConfigError(
                f"{dotted(prefix, 'max_extension_s')}: got {self.max_extension_s!r}; allowed: a "
                f"number > 0 with until_pull_N = {self.until_pull_N!r} (the longest extension)"
            )

    @property
    def extends(self) -> bool:
        """Whether the segment may go on past ``t_end_s`` (``until_pull_N`` > 0)."""
        return self.until_pull_N > 0


@dataclass
class OperatorParams:
    """The scripted passive human: its schedule (block ``operator``) and its hand impedance
    (in the block ``master``)."""

    # Rate of the hand impedance, Hz: the ``master`` block's substep, equal to
    # haptic_device.rate_hz (paper, Experiments: the device's local loop runs "at about
    # 2.5 kHz"). The schedule itself is read at the master's events (master.event_rate_hz).
    rate_hz: float = 2500.0
    # Hand stiffness K_h, N/m (a relaxed human hand/arm holding a stylus: a few hundred N/m;
    # the paper gives no number).
    stiffness_N_per_m: float = 200.0
    # Hand damping B_h, N s/m (assumed; with the default device it gives a well-damped hand).
    damping_N_s_per_m: float = 8.0
    # Largest force the hand applies, N (norm saturation of f_h).
    max_force_N: float = 20.0
    # Feedback displayed outside every segment (the hand is always off there).
    default_haptic_on: bool = True
    # How often the operator decides whether a goal-directed segment (until_pull_N) goes on,
    # s: a person's reaction time (0.1-0.2 s).
    reaction_time_s: float = 0.1
    # The schedule, sorted by time and not overlapping. Empty: hands off for the whole run.
    # The paper's four periods depend on the room layout and are written in the scenario.
    segments: list[OperatorSegment] = field(default_factory=list)

    def validate(self, prefix: str = "operator") -> None:
        """Raises ConfigError naming ``prefix.<field>`` for the first bad field."""
        check_positive(dotted(prefix, "rate_hz"), self.rate_hz)
        check_nonnegative(dotted(prefix, "stiffness_N_per_m"), self.stiffness_N_per_m)
        check_nonnegative(dotted(prefix, "damping_N_s_per_m"), self.damping_N_s_per_m)
        check_positive(dotted(prefix, "max_force_N"), self.max_force_N)
        check_positive(dotted(prefix, "reaction_time_s"), self.reaction_time_s)
        if not isinstance(self.default_haptic_on, bool):
            raise ConfigError(
                f"{dotted(prefix, 'default_haptic_on')}: got {self.default_haptic_on!r}; "
                "allowed: true or false"
            )
        previous_end = -math.inf
        for i, segment in enumerate(self.segments):
            where = dotted(prefix, f"segments[{i}]")
            if not isinstance(segment, OperatorSegment):
                raise ConfigError(f"{where}: got {segment!r}; allowed: an OperatorSegment")
            segment.validate(where)
            if segment.t_start_s < previous_end:
                raise ConfigError(
                    f"{where}.t_start_s: got {segment.t_start_s!r}; allowed: >= the previous "
                    f"segment's t_end_s = {previous_end!r} (sorted, not overlapping)"
                )
            previous_end = segment.t_end_s + (segment.max_extension_s if segment.extends else 0.0)


def segments_from_waypoints(
    waypoints: Sequence[Sequence], *, haptic_on: bool = True
) -> list[OperatorSegment]:
    """Builds a schedule from a compact list of hand waypoints.

    Each waypoint is ``(t_s, p_m_xyz | None)`` or ``(t_s, p_m_xyz | None, haptic_on)``: the hand
    target reaches ``p`` at ``t_s``; ``None`` means hands off from that waypoint to the next one.
    Consecutive waypoints with positions give a hands-on segment interpolating between them; a
    segment starting at a hands-off waypoint is hands off. The last waypoint closes the schedule.

    Example (hold 4 cm forward from 1 s to 5 s, then let go until 8 s)::

        segments_from_waypoints([(0, [0, 0, 0]), (1, [0.04, 0, 0]), (5, [0.04, 0, 0]),
                                 (5, None), (8, None)])
    """
    segments: list[OperatorSegment] = []
    for i in range(len(waypoints) - 1):
        a, b = waypoints[i], waypoints[i + 1]
        t0, p0 = float(a[0]), a[1]
        t1, p1 = float(b[0]), b[1]
        segment_haptic = bool(a[2]) if len(a) > 2 else haptic_on
        if t1 <= t0:
            continue  # a zero-length step: a jump between two waypoints at the same time
        if p0 is None:
            segments.append(
                OperatorSegment(t_start_s=t0, t_end_s=t1, hand_on=False, haptic_on=segment_haptic)
            )
            continue
        end = p0 if p1 is None else p1
        segments.append(
            OperatorSegment(
                t_start_s=t0,
                t_end_s=t1,
                hand_on=True,
                haptic_on=segment_haptic,
                p_des_start_m=[float(v) for v in p0],
                p_des_end_m=[float(v) for v in end],
            )
        )
    return segments


class OperatorModel:
    """Evaluates the schedule (the ``operator`` block's maths) and the hand impedance (the
    ``master``'s hand).

    Args:
        params: validated :class:`OperatorParams`.
    """

    def __init__(self, params: OperatorParams):
        self.params = params
        segments = params.segments
        self._starts = [s.t_start_s for s in segments]
        self._ends = [s.t_end_s for s in segments]
        self._hand = [s.hand_on for s in segments]
        self._haptic = [s.haptic_on for s in segments]
        self._p0 = [[float(v) for v in s.p_des_start_m] for s in segments]
        self._p1 = [[float(v) for v in s.p_des_end_m] for s in segments]
        self._K = float(params.stiffness_N_per_m)
        self._B = float(params.damping_N_s_per_m)
        self._fmax = float(params.max_force_N)
        self._p_des = np.zeros(3)
        self._pull = [float(s.until_pull_N) for s in segments]
        self._extension = [float(s.max_extension_s) if s.extends else 0.0 for s in segments]
        self.goal_directed = [i for i, s in enumerate(segments) if s.extends]

    def extension_window(self, t: float) -> int:
        """The goal-directed segment whose extension ``[t_end_s, t_end_s + max_extension_s)``
        holds ``t``, or -1."""
        for i in self.goal_directed:
            if self._ends[i] <= t < self._ends[i] + self._extension[i]:
                return i
        return -1

    def deciding(self, t: float) -> list[int]:
        """The goal-directed segments the operator decides about at ``t``: from one reaction
        time before ``t_end_s`` to the end of the extension (a pull felt then ends the segment
        at ``t_end_s``)."""
        reaction = self.params.reaction_time_s
        return [
            i
            for i in self.goal_directed
            if self._ends[i] - reaction - 1e-9 <= t < self._ends[i] + self._extension[i]
        ]

    def pulled(self, i: int, pull_xyz) -> bool:
        """Whether a pull ``pull_xyz`` (N, 3) reaches segment ``i``'s ``until_pull_N``."""
        px, py, pz = xyz(pull_xyz)
        return math.sqrt(px * px + py * py + pz * pz) >= self._pull[i]

    def schedule(self, t: float, released=None) -> tuple[np.ndarray | None, bool]:
        """Returns ``(p_des, haptic_on)`` at time ``t`` s; ``p_des`` is None when hands off.

        ``released``: per segment, whether the operator felt its pull (a goal-directed segment
        not released holds its end target through its extension window); None: every
        segment ends at its ``t_end_s``. The returned array is reused by the next call (copy
        it to keep it).
        """
        if released is not None and self.goal_directed:
            k = self.extension_window(t)
            if k >= 0 and not released[k]:
                self._p_des[:] = self._p1[k]
                return self._p_des, self._haptic[k]
        i = bisect.bisect_right(self._starts, t) - 1
        if i < 0 or t >= self._ends[i]:
            return None, self.params.default_haptic_on
        if not self._hand[i]:
            return None, self._haptic[i]
        u = (t - self._starts[i]) / (self._ends[i] - self._starts[i])
        (ax, ay, az), (bx, by, bz) = self._p0[i], self._p1[i]
        self._p_des[:] = ((bx - ax) * u + ax, (by - ay) * u + ay, (bz - az) * u + az)
        return self._p_des, self._haptic[i]

    def force(self, p_des: np.ndarray | None, p_m, v_m, out: np.ndarray) -> np.ndarray:
        """Writes ``f_h`` (3) into ``out``: the saturated impedance, or zero when hands off."""
        out[:] = self.force_xyz(p_des, p_m, v_m)
        return out

    def force_xyz(self, p_des, p_m, v_m) -> tuple[float, float, float]:
        """:meth:`force` as a 3-tuple (``p_des`` None: hands off)."""
        if p_des is None:
            return 0.0, 0.0, 0.0
        dx, dy, dz = xyz(p_des)
        px, py, pz = xyz(p_m)
        vx, vy, vz = xyz(v_m)
        K, B = self._K, self._B
        fx, fy, fz = (dx - px) * K - B * vx, (dy - py) * K - B * vy, (dz - pz) * K - B * vz
        return saturated(fx, fy, fz, self._fmax)
