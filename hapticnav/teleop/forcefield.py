"""The virtual force field of eq. (1) (no Drake import).

Paper, Virtual Force Field. With ``r_ro = p_r - p_o`` (vehicle minus obstacle cube centre) each
OBSTACLE cube within ``d_t`` repels along ``r_hat_ro``::

    f_o = k_r r_hat_ro / (1 + a1 exp(a2 |r_ro| - a3))        if |r_ro| < d_t, else 0

and the TARGET cube (``r_rT = p_r - p_T``, ``-r_hat_rT`` points from the vehicle to the target)
attracts with two sigmoid branches split at ``t_z`` and nothing inside the safety distance::

    f_T = -k_a r_hat_rT / (1 + b1 exp(b2 |r_rT| - b3))       if t_s < |r_rT| < t_z
    f_T = -k_a r_hat_rT / (1 + c1 exp(c2 |r_rT| - c3))       if |r_rT| >= t_z
    f_T = 0                                                   if |r_rT| <= t_s

    F_V = (1/n) sum_{i=1..n} f_o,i + f_T                                              (1)

The reading of ``docs/design.md`` section 3: ``n`` counts the OBSTACLE cubes that act (within
``d_t``), so the repulsion
is a mean over the cubes near the vehicle (its size does not grow with a wall's extent); with
``n = 0`` the repulsive term is zero. The paper uses ``k_r`` in both; we keep a separate ``k_a``
(default equal). Several TARGET cubes: their mean centre is the target. A cube whose centre
coincides with the vehicle (``|r| = 0``) has no direction and adds zero force (it still counts
in ``n``).

Defaults (the paper gives the shape, not the numbers), for a 0.75 kg vehicle whose virtual slave
is pushed by the master damper ``b_v (v* - v_v)``, up to ``b_v v_max = 3 N``:

- repulsion ``k_r = 15 N``, ``a = (1, 10 /m, 7)``, ``d_t = 1.2 m``: one cube gives half its force
  at ``|r| = (a3 - ln a1) / a2 = 0.7 m``, 95 % at 0.4 m, 5 % at 1.0 m, 0.7 % at d_t (no visible
  step at the cut). The mean over n divides a wall's push: facing a flat wall (one layer of
  10 cm cubes) the field is 2.8 N at 0.3-0.4 m from its surface, 2.4 N at 0.5 m, 1.2 N at
  0.7 m, 0.2 N at 1 m; a 0.2 m-radius cylinder gives 4.9, 3.1, 1.4, 0.3 N at 0.3, 0.5, 0.7,
  1.0 m. So a slave commanded at v_max stops about 0.4-0.5 m from a wall surface (the vehicle's
  0.25 m half-width plus a margin) and a slower command stops it farther away;
- attraction ``k_a = 2.5 N`` (NOT equal to k_r, a deliberate departure from "equal gains",
  ``docs/design.md`` section 8): the target is one cube (one point) and is not averaged, so k_a
  = 15 N would drive the slave at ``k_a / b_v = 5 m/s``; 2.5 N gives 0.83 m/s, enough to cover
  the ~4 m of the hands-off period (9.5 s) with the detour around the cylinder. With the paper's
  safety distance ``t_s = 0.5 m`` and ``t_z = 3.5 m``: ``b = (1, -10 /m, -8)`` rises from 8 % at
  0.55 m through half at 0.8 m to 88 % at 1.0 m and is flat (the paper's "almost constant" pull)
  out to t_z, so the slave slows down before t_s and creeps to 0.5 m instead of coasting in (its
  damper stops it in ``m_v v / b_v``, 1 cm at 0.04 m/s; the low-level controller's acceleration
  feed-forward keeps the coupling force from pushing it on); ``c = (1, 8 /m, 32)`` is 98 % at
  t_z (continuous with the b-branch), half at 4.0 m and 2 % at 4.5 m: the target's attractive
  area is a ball of about 4 m around it, so a vehicle hovering farther away is not pulled.

Eq. (1) sees only the mapped (textured, triangulated) obstacles and its repulsion is bounded, so
it cannot stop an operator who pushes at an obstacle with the master's full ``b_v v_max``, nor
keep the vehicle off the walls. The safety layer does both: :mod:`hapticnav.teleop.safety`, a
passive velocity limit of the virtual slave towards the nearest OBSTACLE cubes and the room's
walls, floor and ceiling (the geofence), metered by the same supervisor (``docs/design.md``,
section 3).
"""

from dataclasses import dataclass, field

import numpy as np

from hapticnav.common.errors import ConfigError, check_finite, check_positive, check_vector
from hapticnav.teleop import dotted

#: Largest exponent passed to exp (avoids overflow warnings; exp(700) ~ 1e304).
_EXP_MAX = 700.0


@dataclass
class VisionForceParams:
    """The virtual force field of eq. (1) (block ``vision_force``)."""

    # Update rate, Hz (default 100 Hz).
    rate_hz: float = 100.0
    # Repulsive gain k_r, N (the largest force of one cube).
    repulsive_gain_N: float = 15.0
    # Attractive gain k_a, N (the paper's k_r of f_T; kept separate and smaller: the target
    # is one cube, not averaged like the obstacles; see the module docstring).
    attractive_gain_N: float = 2.5
    # Threshold distance d_t under which an OBSTACLE cube repels, m.
    threshold_distance_m: float = 1.2
    # Repulsion sigmoid shape [a1, a2 (1/m), a3]: k_r / (1 + a1 exp(a2 |r| - a3)).
    repulsive_shape: list[float] = field(default_factory=lambda: [1.0, 10.0, 7.0])
    # Safety distance t_s from the target inside which there is no attraction, m (paper: 50 cm).
    safety_distance_m: float = 0.5
    # Distance t_z splitting the two attractive branches, m.
    attraction_split_distance_m: float = 3.5
    # Near attractive branch shape [b1, b2 (1/m), b3] (t_s < |r| < t_z).
    near_attractive_shape: list[float] = field(default_factory=lambda: [1.0, -10.0, -8.0])
    # Far attractive branch shape [c1, c2 (1/m), c3] (|r| >= t_z).
    far_attractive_shape: list[float] = field(default_factory=lambda: [1.0, 8.0, 32.0])

    def validate(self, prefix: str = "vision_force") -> None:
        """Raises ConfigError naming ``prefix.<field>`` for the first bad field."""
        check_positive(dotted(prefix, "rate_hz"), self.rate_hz)
        check_finite(dotted(prefix, "repulsive_gain_N"), self.repulsive_gain_N)
        check_finite(dotted(prefix, "attractive_gain_N"), self.attractive_gain_N)
        check_positive(dotted(prefix, "threshold_distance_m"), self.threshold_distance_m)
        check_positive(dotted(prefix, "safety_distance_m"), self.safety_distance_m)
        check_positive(
            dotted(prefix, "attraction_split_distance_m"), self.attraction_split_distance_m
        )
        if not self.attraction_split_distance_m > self.safety_distance_m:
            raise ConfigError(
                f"{dotted(prefix, 'attraction_split_distance_m')}: got "
                f"{self.attraction_split_distance_m!r}; allowed: > safety_distance_m = "
                f"{self.safety_distance_m!r}"
            )
        for name in ("repulsive_shape", "near_attractive_shape", "far_attractive_shape"):
            value = getattr(self, name)
            check_vector(dotted(prefix, name), value, 3)
            if not value[0] > 0:
                raise ConfigError(
                    f"{dotted(prefix, name)}[0]: got {value[0]!r}; allowed: a number > 0"
                )


def sigmoid(distance, gain: float, shape) -> np.ndarray:
    """``gain / (1 + s1 exp(s2 distance - s3))``, elementwise (overflow-safe)."""
    s1, s2, s3 = shape
    exponent = np.minimum(s2 * np.asarray(distance, float) - s3, _EXP_MAX)
    return gain / (1.0 + s1 * np.exp(exponent))


class ForceField:
    """Eq. (1), vectorised over the obstacle cubes.

    Args:
        params: :class:`VisionForceParams`.
    """

    def __init__(self, params: VisionForceParams):
        self.params = params
        self.k_r = float(params.repulsive_gain_N)
        self.k_a = float(params.attractive_gain_N)
        self.d_t = float(params.threshold_distance_m)
        self.t_s = float(params.safety_distance_m)
        self.t_z = float(params.attraction_split_distance_m)
        self.a = tuple(float(v) for v in params.repulsive_shape)
        self.b = tuple(float(v) for v in params.near_attractive_shape)
        self.c = tuple(float(v) for v in params.far_attractive_shape)

    def repulsive(self, p_r, obstacles) -> tuple[np.ndarray, int]:
        """``((1/n) sum f_o,i, n)`` for cube centres ``obstacles`` (N, 3) m."""
        obstacles = np.asarray(obstacles, float).reshape(-1, 3)
        if len(obstacles) == 0:
            return np.zeros(3), 0
        r = np.asarray(p_r, float) - obstacles
        d2 = np.einsum("ij,ij->i", r, r)
        near = d2 < self.d_t * self.d_t
        n = int(np.count_nonzero(near))
        if n == 0:
            return np.zeros(3), 0
        r = r[near]
        d = np.sqrt(d2[near])
        magnitude = sigmoid(d, self.k_r, self.a)
        with np.errstate(divide="ignore", invalid="ignore"):
            weight = np.where(d > 0.0, magnitude / d, 0.0)
        return weight @ r / n, n

    def attractive(self, p_r, target) -> np.ndarray:
        """``f_T`` for the target position ``target`` (3) m, or zero when None."""
        if target is None:
            return np.zeros(3)
        r = np.asarray(p_r, float) - np.asarray(target, float)
        d = float(np.sqrt(r @ r))
        if d <= self.t_s:
            return np.zeros(3)
        shape = self.b if d < self.t_z else self.c
        magnitude = float(sigmoid(d, self.k_a, shape))
        return -magnitude / d * r

    def __call__(self, p_r, obstacles, target=None):
        """Returns ``(F_V, F_repulsive, F_attractive, n)`` of eq. (1)."""
        F_rep, n = self.repulsive(p_r, obstacles)
        F_att = self.attractive(p_r, target)
        return F_rep + F_att, F_rep, F_att, n
