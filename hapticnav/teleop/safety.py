"""The safety layer of the virtual slave: a passive velocity limit towards obstacles and walls
(no Drake import).

Eq. (1) alone cannot stop an operator who pushes straight at an obstacle: the virtual slave's
steady speed towards it is ``v* - F_V / b_v``, and the mean of saturated sigmoids keeps ``F_V``
below the master's ``b_v v*``. Walls, the floor, the ceiling and any large plain surface are
not in the camera's map at all. The safety layer adds, for a few half-spaces ``i`` near the
slave (the room's known extent, the *geofence*, and the nearest mapped OBSTACLE cubes), a
control-barrier style velocity limit on the virtual slave::

    n_i . v_v  <=  c_i = gamma max(d_i - d_safe, 0)

``n_i`` is the unit direction from the slave towards the surface, ``d_i`` the estimated
clearance of the vehicle's collision box from it (the distance from the slave to the surface
minus the box's support along ``n_i``). Far away the limit is above any speed the master can
command and nothing happens; approaching, the allowed speed towards the surface falls linearly
to zero at ``d_safe``; motion along the surface (``n_i . v = 0``) is never limited, nor is any
motion away from it. Inside ``d_safe`` the limit is zero: the filter stops the approach but never
pushes out (pushing out would inject energy; eq. (1)'s repulsion does that through the tank).

Planes. A wall is its own plane. A mapped obstacle is replaced by the plane through its cube
nearest to the slave, normal to the slave-cube direction (refreshed at the ``safety_filter``'s
rate): for a convex obstacle the plane separates the slave from the obstacle, so the limit is
conservative between refreshes. A second obstacle plane is taken from the nearest cube whose
direction differs from the first by more than 60 degrees (two obstacles, or a box's corner).

Dissipative by construction. Per step of the virtual slave (:mod:`hapticnav.teleop.virtual_slave`)
the unconstrained new velocity ``v_u`` is projected on the allowed set (least squares, a few
half-spaces, active set)::

    v+ = v_u + c2 F_s,   F_s = -sum_i mu_i n_i,  mu_i >= 0,  n_i . v+ = c'_i where mu_i > 0

with ``c'_i = max(c_i, -n_i . v)``. The filter's force ``F_s`` acts only along the ``n_i`` and
only against motion towards a surface: its power over the step is
``F_s . v_mid = -sum_i mu_i (n_i . v + c'_i) / 2 <= 0`` (``c'_i >= -n_i . v``), so it only takes
kinetic energy out of the slave, like a damper, and the tank argument is unchanged. The
supervisor runs the same projection from the same inputs, so its ledger stays exact and it
credits the removed energy as dissipation (``safety_dissipation``).
"""

import math
from dataclasses import dataclass, field

import numpy as np

from hapticnav.common.errors import ConfigError, check_positive, check_vector
from hapticnav.teleop import dotted

#: Half-spaces the filter handles at once: 6 geofence planes (+-x, +-y walls, floor, ceiling)
#: and up to 2 obstacle planes. Rows of the ``safety_constraints`` port: ``[n_x, n_y, n_z, c]``.
MAX_PLANES = 8
#: The fast path's margin per unit of ``sum_j |n_j u_j|``: 10 unit roundoffs (see
#: ``VelocityFilter._within``).
_DOT_MARGIN = 10.0 * 2.0**-53
#: Cosine of the smallest angle between the two obstacle planes' normals (60 degrees).
_SECOND_PLANE_COS = 0.5


@dataclass
class SafetyParams:
    """The passive velocity limit (block ``safety_filter``)."""

    # True: the filter acts on the virtual slave (default); false: the paper's pure eq. (1)
    # (the ablation).
    enabled: bool = True
    # Geofence: the room's known extent (its four walls, floor and ceiling) limits the slave's
    # velocity like a mapped obstacle. Standing on the floor (before take-off) the floor's
    # barrier is negative: the limit is then 0 towards it, and moving up stays free.
    geofence: bool = True
    # Barrier gain gamma, 1/s: the allowed speed towards a surface is gamma (d - d_safe).
    # 2 /s: 1 m/s (the master's full deflection) is allowed up to 0.5 m beyond d_safe.
    gamma_per_s: float = 2.0
    # Clearance d_safe of the vehicle's box from any surface below which it may not approach,
    # m. The success criterion of a run is 0.10 m; the margin covers the vehicle's tracking of
    # the slave and its tilt while braking.
    safe_distance_m: float = 0.15
    # Half extents of the vehicle's collision box [x, y, z] in the body frame, m (the Pelican
    # model's 0.50 x 0.50 x 0.20 m box); the box is taken at the held yaw.
    vehicle_half_extents_m: list[float] = field(default_factory=lambda: [0.25, 0.25, 0.1])
    # Planes farther than this clearance are left out (their limit would be above any
    # commanded speed), m.
    activation_distance_m: float = 2.0
    # Rate at which the obstacle planes are recomputed from the map, Hz (the limits are
    # evaluated at the virtual slave's rate from the held planes).
    rate_hz: float = 100.0

    def validate(self, prefix: str = "safety") -> None:
        """Raises ConfigError naming ``prefix.<field>`` for the first bad field."""
        for name in ("enabled", "geofence"):
            value = getattr(self, name)
            if not isinstance(value, bool):
                raise ConfigError(f"{dotted(prefix, name)}: got {value!r}; allowed: true or false")
        check_positive(dotted(prefix, "gamma_per_s"), self.gamma_per_s)
        check_positive(dotted(prefix, "safe_distance_m"), self.safe_distance_m)
        check_vector(dotted(prefix, "vehicle_half_extents_m"), self.vehicle_half_extents_m, 3)
        for j, value in enumerate(self.vehicle_half_extents_m):
            check_positive(dotted(prefix, f"vehicle_half_extents_m[{j}]"), value)
        check_positive(dotted(prefix, "activation_distance_m"), self.activation_distance_m)
        if not self.activation_distance_m > self.safe_distance_m:
            raise ConfigError(
                f"{dotted(prefix, 'activation_distance_m')}: got {self.activation_distance_m!r}; "
                f"allowed: > safe_distance_m = {self.safe_distance_m!r}"
            )
        check_positive(dotted(prefix, "rate_hz"), self.rate_hz)


class SafetyPlanes:
    """The half-spaces of the filter at a given slave position (the ``safety_filter`` maths).

    A plane is ``(n, b)``: the barrier ``h(x) = b - n . x`` is the estimated clearance of the
    vehicle's box beyond ``d_safe`` when the slave is at ``x``; :meth:`limits` turns the planes
    into the rows ``[n, c]`` with ``c = gamma max(h(x), 0)``.

    Args:
        params: :class:`SafetyParams`.
        room_size_m: the room's inner size [x, y, z] (centred in x, y; floor at z = 0), m;
            None: no geofence.
        cube_size_m: the map's cube edge, m (a cube's centre lies up to half an edge behind the
            surface it stands for).
        yaw_rad: the vehicle's held yaw (its box's orientation), rad.
    """

    def __init__(
        self,
        params: SafetyParams,
        *,
        room_size_m=None,
        cube_size_m: float = 0.1,
        yaw_rad: float = 0.0,
    ):
        check_positive("perception.occupancy.cube_size_m", cube_size_m)
        self.params = params
        self.gamma = float(params.gamma_per_s)
        self.d_safe = float(params.safe_distance_m)
        self.activation = float(params.activation_distance_m)
        self.half_cube = 0.5 * float(cube_size_m)
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        # Rows: the box's axes in W; support(n) = sum_j half_j |axis_j . n|.
        self._axes = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        self._half = np.asarray(params.vehicle_half_extents_m, float)
        self.walls = np.zeros((0, 4))
        if params.geofence and room_size_m is not None:
            check_vector("room.size_m", list(room_size_m), 3)
            sx, sy, sz = (float(v) for v in room_size_m)
            walls = []
            for n, face in (
                ((1.0, 0.0, 0.0), 0.5 * sx),
                ((-1.0, 0.0, 0.0), 0.5 * sx),
                ((0.0, 1.0, 0.0), 0.5 * sy),
                ((0.0, -1.0, 0.0), 0.5 * sy),
                ((0.0, 0.0, -1.0), 0.0),
                ((0.0, 0.0, 1.0), sz),
            ):
                n = np.asarray(n)
                walls.append([*n, face - self.support(n) - self.d_safe])
            self.walls = np.asarray(walls, float)
        reach = (
            self.activation
            + self.d_safe
            + float(np.linalg.norm(self._half))
            + math.sqrt(3.0) * self.half_cube
        )
        self._reach2 = reach * reach
        self.planes = np.zeros((MAX_PLANES, 4))  # rows [n, b]; n = 0: unused
        self.rows = np.zeros((MAX_PLANES, 4))  # rows [n, c] for the current position

    def support(self, n) -> float:
        """The vehicle box's extent along the unit direction ``n``, m."""
        return float(self._half @ np.abs(self._axes @ np.asarray(n, float)))

    def _supports(self, n: np.ndarray) -> np.ndarray:
        return np.abs(n @ self._axes.T) @ self._half

    def update(self, x, obstacles) -> np.ndarray:
        """Recomputes the planes for the slave at ``x`` (3) m and the OBSTACLE cube centres
        ``obstacles`` (N, 3) m; returns the planes (``MAX_PLANES`` rows ``[n, b]``)."""
        x = np.asarray(x, float)
        planes = self.planes
        planes[:] = 0.0
        k = 0
        for n_x, n_y, n_z, b in self.walls:
            if b - (n_x * x[0] + n_y * x[1] + n_z * x[2]) < self.activation:
                planes[k] = (n_x, n_y, n_z, b)
                k += 1
        obstacles = np.asarray(obstacles, float).reshape(-1, 3)
        if len(obstacles):
            r = obstacles - x
            d2 = np.einsum("ij,ij->i", r, r)
            # Only cubes that can be within the activation distance (box and cube supports
            # are below their half diagonals).
            near = d2 < self._reach2
            r, d2 = r[near], d2[near]
            dist = np.sqrt(d2)
            ok = dist > 1e-9
            if np.any(ok):
                r, dist = r[ok], dist[ok]
                n = r / dist[:, None]
                # Clearance of the box from the cube's near face (a cube's support along n is
                # half an edge times |n|_1).
                clearance = dist - self.half_cube * np.abs(n).sum(axis=1) - self._supports(n)
                first = int(np.argmin(clearance))
                for i in (first, self._second(n, clearance, first)):
                    if i is None or clearance[i] - self.d_safe >= self.activation:
                        continue
                    # h(x') = clearance - d_safe - n . (x' - x).
                    planes[k, :3] = n[i]
                    planes[k, 3] = clearance[i] - self.d_safe + n[i] @ x
                    k += 1
        return planes

    @staticmethod
    def _second(n, clearance, first):
        other = n @ n[first] < _SECOND_PLANE_COS
        if not np.any(other):
            return None
        candidates = np.flatnonzero(other)
        return int(candidates[np.argmin(clearance[candidates])])

    def barriers(self, x) -> np.ndarray:
        """``h_i(x) = b_i - n_i . x`` for the used planes (inf for unused rows), m."""
        planes = self.planes
        used = np.any(planes[:, :3] != 0.0, axis=1)
        h = np.full(MAX_PLANES, np.inf)
        h[used] = planes[used, 3] - planes[used, :3] @ np.asarray(x, float)
        return h

    def limits(self, x, out=None) -> np.ndarray:
        """The rows ``[n_i, c_i]`` at slave position ``x``: ``c_i = gamma max(h_i(x), 0)``
        (unused rows are zero and never limit)."""
        return limits_from_planes(self.planes, x, self.gamma, self.rows if out is None else out)


def limits_from_planes(planes: np.ndarray, x, gamma: float, out: np.ndarray) -> np.ndarray:
    """:meth:`SafetyPlanes.limits` of the plane rows ``planes`` (``MAX_PLANES`` x 4), into
    ``out``."""
    normals = planes[:, :3]
    out[:, :3] = normals
    h = planes[:, 3] - normals @ np.asarray(x, float)
    np.maximum(h, 0.0, out=h)
    np.multiply(h, gamma, out=out[:, 3])
    return out


class VelocityFilter:
    """The projection of the module docstring, for one step of the virtual slave.

    :meth:`set_limits` takes the ``[n, c]`` rows of this step; :meth:`project` then maps an
    unconstrained new velocity to the nearest allowed one and returns the filter's force.

    Args:
        c2: the slave step's force-to-velocity gain ``h / (m + h b / 2)``, s/kg.
    """

    def __init__(self, c2: float):
        self.c2 = float(c2)
        self.force = np.zeros(3)
        self.active = 0  # constraints active in the last projection
        self._use(np.zeros((0, 4)))

    def _use(self, rows: np.ndarray) -> None:
        self._rows = rows  # (m, 4), this filter's own copy
        self._n = self._c = self._c_tol = None  # the arrays of the projection, made when needed
        # For the fast path: the rows with a normal, as floats with their bound c + 1e-12, and
        # whether every row without one is within its bound (0 <= c + 1e-12).
        self._used = []
        self._zeros_within = True
        for a, b, c, d in rows.tolist():
            if a or b or c:
                self._used.append((a, b, c, d + 1e-12))
            elif not 0.0 <= d + 1e-12:
                self._zeros_within = False

    @property
    def has_limits(self) -> bool:
        """Whether the filter has any rows (an empty array switches it off)."""
        return self._rows.shape[0] > 0

    @property
    def n(self) -> np.ndarray:
        """The rows' normals (m, 3)."""
        if self._n is None:
            self._n = np.ascontiguousarray(self._rows[:, :3])
        return self._n

    @property
    def c(self) -> np.ndarray:
        """The rows' limits (m,), m/s."""
        if self._c is None:
            self._c = np.ascontiguousarray(self._rows[:, 3])
        return self._c

    def set_limits(self, rows) -> None:
        """Uses the rows ``[n_x, n_y, n_z, c]`` (a row with a zero normal never limits:
        ``0 <= max(c, 0)``). Keeps a copy."""
        self._use(np.array(rows, float).reshape(-1, 4))
        self.force[:] = 0.0
        self.active = 0

    def _within(self, v_u: np.ndarray) -> bool:
        """``(N @ v_u <= c + 1e-12).all()``, decided on floats where the margin is clear.

        A row's dot product on floats and numpy's (any order, with or without fused
        multiply-adds) differ by at most ``6 u sum_j |n_j u_j|`` (u the unit roundoff); the
        margin ``e`` below is over ``10 u`` of that sum, so a row whose float product is farther
        than ``e`` from its bound is on the same side for numpy; a closer one is left to numpy.
        """
        ux, uy, uz = v_u.tolist()
        if not (self._zeros_within and math.isfinite(ux + uy + uz)):
            return bool((self.n @ v_u <= self._tolerant_c()).all())
        for a, b, c, bound in self._used:
            pa, pb, pc = a * ux, b * uy, c * uz
            d = pa + pb + pc
            e = _DOT_MARGIN * (abs(pa) + abs(pb) + abs(pc)) + 1e-300
            if d + e <= bound:
                continue
            if d - e > bound:
                return False
            return bool((self.n @ v_u <= self._tolerant_c()).all())
        return True

    def _tolerant_c(self) -> np.ndarray:
        if self._c_tol is None:
            self._c_tol = self.c + 1e-12
        return self._c_tol

    def project(self, v, v_u: np.ndarray) -> np.ndarray:
        """Projects ``v_u`` (3) in place on ``n_i . v+ <= max(c_i, -n_i . v)``; sets and
        returns ``self.force`` (``F_s``, N), zero when nothing limits."""
        self.force[:] = 0.0
        self.active = 0
        if self._rows.shape[0] == 0:
            return self.force
        # Fast path: within every c_i (bound_i >= c_i), nothing to do.
        if self._within(v_u):
            return self.force
        N = self.n
        bound = np.maximum(self.c, -(N @ v))
        # Active set on the dual: minimise |v+ - v_u|^2 s.t. N v+ <= bound.
        active: list[int] = []
        target = v_u.copy()
        for _ in range(2 * len(bound) + 2):
            excess = N @ target - bound
            worst = int(np.argmax(excess))
            if excess[worst] <= 1e-12:
                break
            if worst not in active:
                active.append(worst)
            while active:
                A = N[active]
                rhs = A @ v_u - bound[active]
                if len(active) == 1:  # one plane (the usual case): closed form
                    mu = rhs / (A[0] @ A[0])  # an active row's normal is not zero
                else:
                    mu = np.linalg.lstsq(A @ A.T, rhs, rcond=None)[0]
                if np.all(mu >= -1e-12):
                    target = v_u - A.T @ np.maximum(mu, 0.0)
                    break
                active.pop(int(np.argmin(mu)))
            else:
                target = v_u.copy()
        delta = target - v_u
        v_u[:] = target
        self.force[:] = delta / self.c2
        self.active = len(active)
        return self.force
