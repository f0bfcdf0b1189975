"""The scripted reference: take-off, an elliptic loop at constant speed, landing (no Drake).

Flights with no operator (``reference_source: scripted``): the controller's benchmark loop and
the visual odometry's Fig. 2 spiral. Position is
analytic in time; velocity and acceleration are central differences of it (step 1e-4 s), exact
enough for a feed-forward.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def _min_jerk(s: float) -> float:
    """Minimum-jerk blend 10 s^3 - 15 s^4 + 6 s^5 on [0, 1], clamped."""
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


def _ellipse_perimeter(a: float, b: float) -> float:
    """Ramanujan's approximation of an ellipse's perimeter, m."""
    h = ((a - b) / (a + b)) ** 2
    return math.pi * (a + b) * (1.0 + 3.0 * h / (10.0 + math.sqrt(4.0 - 3.0 * h)))


def _blend(a: np.ndarray, b: np.ndarray, u: float) -> np.ndarray:
    """Minimum-jerk transit from ``a`` (u <= 0) to ``b`` (u >= 1)."""
    return a + _min_jerk(u) * (b - a)


@dataclass(frozen=True)
class TakeOff:
    """The start every scripted path shares: on the ground at ``start_m`` (the vehicle's
    initial position, (3,), m) for ``wait_s``, then straight up to ``altitude_m`` in
    ``takeoff_s`` (minimum jerk) to the air point above the start."""

    start_m: tuple[float, float, float] | list[float]
    wait_s: float
    takeoff_s: float
    altitude_m: float


class _ScriptedPath:
    """What the scripted paths share: the start and the air point above it (:class:`TakeOff`),
    phase end times ``times`` (the first two: on the ground until ``times[0]``, take-off to the
    air point until ``times[1]``) and the finite-difference velocity and acceleration of
    :meth:`position`."""

    times: list[float]

    def __init__(self, takeoff: TakeOff):
        self.start = np.asarray(takeoff.start_m, dtype=float)
        self.air = np.array([self.start[0], self.start[1], takeoff.altitude_m])
        self.wait_s, self.takeoff_s = takeoff.wait_s, takeoff.takeoff_s

    def position(self, t: float) -> np.ndarray:
        """Reference position at time t, m: on the ground, taking off, then the path's own."""
        if t <= self.times[0]:
            return self.start.copy()
        if t <= self.times[1]:
            return _blend(self.start, self.air, (t - self.times[0]) / self.takeoff_s)
        return self._after_takeoff(t)

    def _after_takeoff(self, t: float) -> np.ndarray:
        """The position after the take-off (``t > times[1]``), m."""
        raise NotImplementedError

    @property
    def end_time_s(self) -> float:
        """Time at which the path ends."""
        return self.times[-1]

    def evaluate(self, t: float, h: float = 1e-4) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position m, velocity m/s, acceleration m/s^2) at time t."""
        p0 = self.position(t)
        p_plus = self.position(t + h)
        p_minus = self.position(t - h)
        return p0, (p_plus - p_minus) / (2 * h), (p_plus - 2 * p0 + p_minus) / (h * h)


class ScriptedLoop(_ScriptedPath):
    """Take-off from ``start`` to ``altitude``, transit to the loop, one loop, back, land.

    Args:
        takeoff: the start, the wait and the take-off (its duration is also the landing's).
        center_m: loop centre [x, y].
        semi_axes_m: loop semi-axes [a, b]; the loop starts and ends at centre - [a, 0].
        speed_m_per_s: cruise speed on the loop.
        ramp_fraction: fraction of the loop time used to accelerate (and decelerate).
        transit_s: duration of each transit between the take-off point and the loop.
    """

    def __init__(
        self,
        takeoff: TakeOff,
        *,
        center_m,
        semi_axes_m,
        speed_m_per_s: float,
        ramp_fraction: float,
        transit_s: float,
    ):
        super().__init__(takeoff)
        wait_s, takeoff_s = takeoff.wait_s, takeoff.takeoff_s
        self.center = np.array([center_m[0], center_m[1], takeoff.altitude_m])
        self.a, self.b = float(semi_axes_m[0]), float(semi_axes_m[1])
        self.loop_start = self.center - np.array([self.a, 0.0, 0.0])
        self.r = float(ramp_fraction)
        perimeter = _ellipse_perimeter(self.a, self.b)
        # Cruise speed is reached on the middle part; ramps cost half their time each.
        self.loop_s = perimeter / speed_m_per_s / (1.0 - self.r)
        t = [wait_s]
        t.append(t[-1] + takeoff_s)
        t.append(t[-1] + transit_s)
        t.append(t[-1] + self.loop_s)
        t.append(t[-1] + transit_s)
        t.append(t[-1] + takeoff_s)
        self.times = t  # end of each phase
        self.transit_s = transit_s

    def _loop_phase(self, u: float) -> float:
        """Fraction of the loop angle covered at time fraction u, with smooth-step ramps."""
        r = self.r
        u = min(max(u, 0.0), 1.0)
        if r <= 0.0:
            return u

        def ramp_area(x):  # integral of 3x^2 - 2x^3 from 0 to x, times r
            return r * (x**3 - 0.5 * x**4)

        if u < r:
            area = ramp_area(u / r)
        elif u > 1.0 - r:
            area = (1.0 - r) - ramp_area((1.0 - u) / r)
        else:
            area = 0.5 * r + (u - r)
        return area / (1.0 - r)

    def _after_takeoff(self, t: float) -> np.ndarray:
        T = self.times
        if t <= T[2]:
            return _blend(self.air, self.loop_start, (t - T[1]) / self.transit_s)
        if t <= T[3]:
            theta = math.pi + 2.0 * math.pi * self._loop_phase((t - T[2]) / self.loop_s)
            return self.center + np.array([self.a * math.cos(theta), self.b * math.sin(theta), 0])
        if t <= T[4]:
            return _blend(self.loop_start, self.air, (t - T[3]) / self.transit_s)
        return _blend(self.air, self.start, (t - T[4]) / self.takeoff_s)


class ScriptedSpiral(_ScriptedPath):
    """The closed spiral-like path of the paper's Fig. 2 benchmark (start pose = end pose).

    Take-off from ``start`` straight up to ``altitude`` (the hover point A), one closed spiral
    from A back to A, then (``land``) straight down back to ``start`` in ``takeoff_s`` and
    hold there, or hover at A. The spiral, for ``s`` in [0, 1]::

        r(s) = R sin(pi s)      theta(s) = 2 pi turns s
        p(s) = A + [r cos theta, r sin theta, height sin(pi s)]

    winds out and back in (``turns`` turns) while climbing by ``height`` and descending again;
    ``R`` is solved so that the closed path from the start pose back to it is ``length_m``
    long (paper, Fig. 2: 11.3 m): with ``land`` that is take-off + spiral + landing, else the
    spiral alone (A is then the start and end pose).
    ``s`` follows a minimum-jerk profile in time over ``duration_s`` (zero velocity and
    acceleration at both ends). The yaw is held by the controller: the forward camera keeps
    looking along +x.

    Args:
        takeoff: the start, the wait and the take-off to A (its altitude).
        length_m: length of the closed path, m (see above).
        land: land back on ``start`` after the spiral (the start pose is the end pose).
        turns: number of turns.
        height_m: climb of the spiral at its middle, m.
        duration_s: duration of the spiral, s.
    """

    def __init__(
        self,
        takeoff: TakeOff,
        *,
        length_m: float,
        turns: float,
        height_m: float,
        duration_s: float,
        land: bool,
    ):
        super().__init__(takeoff)
        wait_s, takeoff_s = takeoff.wait_s, takeoff.takeoff_s
        self.A = self.air  # the hover point A
        self.turns, self.height = float(turns), float(height_m)
        self.duration_s = duration_s
        self.land = bool(land)
        self.times = [wait_s, wait_s + takeoff_s, wait_s + takeoff_s + duration_s]
        if self.land:
            self.times.append(self.times[-1] + takeoff_s)
        climb = float(np.linalg.norm(self.A - self.start)) if self.land else 0.0
        spiral_length = length_m - 2.0 * climb
        if spiral_length <= 0.0:
            raise ValueError(
                f"length_m ({length_m} m) must exceed take-off + landing ({2 * climb:.3f} m)"
            )
        # Solve R for the length (the length grows monotonically with R).
        lo, hi = 0.0, max(length_m, 1.0)
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if self._length(mid) < spiral_length:
                lo = mid
            else:
                hi = mid
        self.radius_m = 0.5 * (lo + hi)
        #: Length of the closed path (take-off + spiral + landing, or the spiral), m.
        self.length_m = self._length(self.radius_m) + 2.0 * climb

    def _spiral(self, s, radius):
        s = np.asarray(s, dtype=float)
        r = radius * np.sin(math.pi * s)
        theta = 2.0 * math.pi * self.turns * s
        return np.stack(
            [r * np.cos(theta), r * np.sin(theta), self.height * np.sin(math.pi * s)], axis=-1
        )

    def _length(self, radius: float, n: int = 4001) -> float:
        p = self._spiral(np.linspace(0.0, 1.0, n), radius)
        return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))

    def _after_takeoff(self, t: float) -> np.ndarray:
        T = self.times
        if t <= T[2]:
            s = _min_jerk((t - T[1]) / self.duration_s)
            return self.A + self._spiral(s, self.radius_m)
        if not self.land:
            return self.A.copy()
        if t <= T[3]:
            return _blend(self.A, self.start, (t - T[2]) / self.takeoff_s)
        return self.start.copy()
