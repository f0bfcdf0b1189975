"""Quadrotor flight control maths (no Drake import).

A cascaded controller in the manner of the AscTec autopilot the paper's vehicle carries: a
position loop produces a desired acceleration, which fixes the desired thrust direction (and so
the desired attitude, with the yaw held) and the collective thrust; a geometric attitude loop on
SO(3) (Lee, Leok & McClamroch, CDC 2010) produces body moments; the mixer turns thrust and moments
into the four rotor thrusts of the "+" layout (rotor 0 at +x, 1 at +y, 2 at -x, 3 at -y, as
Drake's ``QuadrotorPlant``), saturated to [0, max_rotor_thrust].

State layout ``x = [q_w, q_x, q_y, q_z, p_WB (3), w_WB_W (3), v_WB_W (3)]`` is the free-body
state of Drake's MultibodyPlant: unit quaternion of R_WB, position of B in W, angular velocity of
B in W expressed in W, translational velocity in W.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

GRAVITY_M_PER_S2 = 9.81


def _xyz(a) -> tuple[float, float, float]:
    if type(a) is np.ndarray:
        return a.tolist()
    x, y, z = a
    return float(x), float(y), float(z)


def _dot(a, b) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a, b) -> tuple[float, float, float]:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _clip(values: list[float], high: float) -> list[float]:
    """``np.clip(values, 0, high)`` on floats, to the bit (a NaN stays, -0.0 stays -0.0): a
    quarter of numpy's time for four numbers."""
    out = []
    for t in values:
        if t == t:
            t = t if t >= 0.0 else 0.0
            t = t if t <= high else high
        out.append(t)
    return out


def _unit(a) -> tuple[float, float, float]:
    n = math.sqrt(_dot(a, a))
    return a[0] / n, a[1] / n, a[2] / n


def mixer_matrix(arm_length_m: float, moment_ratio_m: float) -> np.ndarray:
    """A with [F, M_x, M_y, M_z] = A @ thrusts for the "+" layout (QuadrotorPlant's)."""
    L, c = arm_length_m, moment_ratio_m
    return np.array(
        [
            [1.0, 1.0, 1.0, 1.0],
            [0.0, L, 0.0, -L],
            [-L, 0.0, L, 0.0],
            [c, -c, c, -c],
        ]
    )


@dataclass
class VehicleProperties:
    """Rigid-body properties the controller needs (read from the plant by the builder)."""

    # Mass in kg.
    mass_kg: float
    # Principal moments of inertia about the centre of mass, kg m^2, body axes.
    inertia_kg_m2: tuple[float, float, float]
    # Distance from the centre of mass to each rotor axis, m.
    arm_length_m: float
    # Rotor drag moment per unit thrust, m.
    moment_ratio_m: float
    # Saturation of each rotor's thrust, N.
    max_rotor_thrust_N: float
    # Height of the centre of mass above a level floor the vehicle stands on, m (its collision
    # geometry's lowest point below the body origin).
    rest_height_m: float = 0.1


class CascadedFlightController:
    """Position + attitude controller; :meth:`compute` maps state and reference to thrusts.

    Args:
        vehicle: mass, inertia, arm length, moment ratio, rotor saturation.
        position_wn: position-loop natural frequency, rad/s.
        position_zeta: position-loop damping ratio.
        attitude_wn: attitude-loop natural frequency, rad/s.
        attitude_zeta: attitude-loop damping ratio.
        max_tilt_rad: maximum angle between the desired thrust and the vertical.
        yaw_rad: the held yaw.
    """

    def __init__(
        self,
        *,
        vehicle: VehicleProperties,
        position_wn: float,
        position_zeta: float,
        attitude_wn: float,
        attitude_zeta: float,
        max_tilt_rad: float,
        yaw_rad: float = 0.0,
    ):
        self.vehicle = vehicle
        self.kp = position_wn**2
        self.kd = 2.0 * position_zeta * position_wn
        J = np.asarray(vehicle.inertia_kg_m2, dtype=float)
        self.J = J
        self.kR = J * attitude_wn**2
        self.kw = J * 2.0 * attitude_zeta * attitude_wn
        self.tan_max_tilt = np.tan(max_tilt_rad)
        self.yaw = yaw_rad
        self.A = mixer_matrix(vehicle.arm_length_m, vehicle.moment_ratio_m)
        self.A_inv = np.linalg.inv(self.A)
        self._b1c = np.array([np.cos(yaw_rad), np.sin(yaw_rad), 0.0])
        self._b1c_xyz = tuple(self._b1c.tolist())
        self._J_xyz = tuple(np.broadcast_to(J, 3).tolist())
        self._kR_xyz = tuple(np.broadcast_to(self.kR, 3).tolist())
        self._kw_xyz = tuple(np.broadcast_to(self.kw, 3).tolist())

    def desired_force(self, p, v, p_d, v_d, a_d) -> np.ndarray:
        """The desired thrust vector in W (N), tilt-limited."""
        return np.array(self._desired_force(_xyz(p), _xyz(v), _xyz(p_d), _xyz(v_d), _xyz(a_d)))

    def _desired_force(self, p, v, p_d, v_d, a_d) -> tuple[float, float, float]:
        m, kp, kd = self.vehicle.mass_kg, self.kp, self.kd
        fx, fy, fz = (
            m * (a_d[i] + kp * (p_d[i] - p[i]) + kd * (v_d[i] - v[i]) + g)
            for i, g in enumerate((0.0, 0.0, GRAVITY_M_PER_S2))
        )
        # Keep some upward thrust, and limit the tilt by shrinking the horizontal part.
        fz = max(fz, 0.2 * m * GRAVITY_M_PER_S2)
        horizontal = math.hypot(fx, fy)
        limit = self.tan_max_tilt * fz
        if horizontal > limit:
            k = limit / horizontal
            fx, fy = fx * k, fy * k
        return fx, fy, fz

    def compute(self, state: np.ndarray, p_d, v_d, a_d, a_i=None) -> np.ndarray:
        """Rotor thrusts (4,) in N for the free-body ``state`` (13,) and the reference;
        ``a_i`` (3, m/s^2, optional): the position loop's integral term
        (:class:`PositionIntegral`), added to the feed-forward ``a_d``."""
        # Scalar maths on 3-vectors (at 500 Hz numpy's per-call cost is most of the time).
        qw, qx, qy, qz, px, py, pz, wx, wy, wz, vx, vy, vz = np.asarray(state, float).tolist()
        if a_i is not None:
            (ax, ay, az), (ix, iy, iz) = _xyz(a_d), _xyz(a_i)
            a_d = (ax + ix, ay + iy, az + iz)
        n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        qw, qx, qy, qz = qw / n, qx / n, qy / n, qz / n
        # Columns of R_WB.
        c0 = (1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy + qw * qz), 2 * (qx * qz - qw * qy))
        c1 = (2 * (qx * qy - qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz + qw * qx))
        c2 = (2 * (qx * qz + qw * qy), 2 * (qy * qz - qw * qx), 1 - 2 * (qx * qx + qy * qy))
        f = self._desired_force((px, py, pz), (vx, vy, vz), _xyz(p_d), _xyz(v_d), _xyz(a_d))
        thrust = _dot(f, c2)
        b3 = _unit(f)
        b2 = _unit(_cross(b3, self._b1c_xyz))
        b1 = _cross(b2, b3)
        # e_R = vee(Rd^T R - R^T Rd) / 2 with Rd = [b1 b2 b3].
        e_R = (
            0.5 * (_dot(b3, c1) - _dot(c2, b2)),
            0.5 * (_dot(b1, c2) - _dot(c0, b3)),
            0.5 * (_dot(b2, c0) - _dot(c1, b1)),
        )
        w_W = (wx, wy, wz)
        w_B = (_dot(c0, w_W), _dot(c1, w_W), _dot(c2, w_W))
        J, kR, kw = self._J_xyz, self._kR_xyz, self._kw_xyz
        gyro = _cross(w_B, (J[0] * w_B[0], J[1] * w_B[1], J[2] * w_B[2]))
        moment = [-kR[i] * e_R[i] - kw[i] * w_B[i] + gyro[i] for i in range(3)]
        thrusts = self.A_inv @ (thrust, moment[0], moment[1], moment[2])
        return np.array(_clip(thrusts.tolist(), self.vehicle.max_rotor_thrust_N))

    def hover_thrusts(self) -> np.ndarray:
        """Thrust of each rotor at hover, m g / 4."""
        return np.full(4, self.vehicle.mass_kg * GRAVITY_M_PER_S2 / 4.0)


class PositionIntegral:
    """The integral term of the position loop: ``a_i = (k_p / T_i) int (p_d - p) dt``, m/s^2,
    each component integrated only while its error is within ``+- band`` and clamped to
    ``+- max_accel`` (no wind-up).

    The PD loop leaves a steady position error wherever a steady force it does not model
    acts: ``k_p e = a`` (``k_p = w_n^2``). A tilt error ``d`` of the attitude estimate is such
    a force: the thrust ``m g`` leans ``d`` away from where the controller believes it points,
    ``a = g d`` sideways (0.4 deg: 7 cm/s^2, 1.1 cm of error at ``w_n = 2.5 rad/s``). The
    vehicle then trails the virtual slave, and the coupling ``F_c = K_c (x_r - x_v)`` pulls the
    slave, and through the master the operator's hand, back by ``K_c e`` for as long as the tilt
    error lasts. The integral learns the force and returns ``e`` to zero; with
    ``T_i = 2 s`` and the default ``w_n = 2.5 rad/s``, ``zeta = 0.9`` the error's poles are
    ``-2.5`` and ``-1 +- 0.5j`` rad/s (``s^3 + k_d s^2 + k_p s + k_p / T_i``). A transient's
    error (a step of the reference, a push) is not a steady force: outside the band the term
    holds, so a 1 m step settles as the PD loop's (overshoot about 1 cm with a 0.1 m band,
    against 14 cm integrating the whole error).

    Args:
        position_wn: the position loop's natural frequency, rad/s (``k_p = position_wn^2``).
        integral_time_s: ``T_i``, s; ``math.inf`` for no integral action (``a_i = 0``).
        band: the error within which a component is integrated, m.
        max_accel: the clamp of each component, m/s^2.
        dt: the controller's period, s.
    """

    def __init__(
        self,
        *,
        position_wn: float,
        integral_time_s: float,
        band: float,
        max_accel: float,
        dt: float,
    ):
        self.ki = position_wn**2 / integral_time_s if math.isfinite(integral_time_s) else 0.0
        self.band = float(band)
        self.max_accel = float(max_accel)
        self._gain = self.ki * dt

    @property
    def active(self) -> bool:
        """Whether there is integral action at all."""
        return self.ki > 0.0 and self.max_accel > 0.0 and self.band > 0.0

    def step(self, a_i, p_d, p) -> tuple[float, float, float]:
        """The next ``a_i`` after one period with the position error ``p_d - p`` (m)."""
        (ax, ay, az), (dx, dy, dz), (x, y, z) = _xyz(a_i), _xyz(p_d), _xyz(p)
        g, band, hi = self._gain, self.band, self.max_accel
        out = []
        for a, e in ((ax, dx - x), (ay, dy - y), (az, dz - z)):
            if -band < e < band:
                a += g * e
                a = hi if a > hi else (-hi if a < -hi else a)
            out.append(a)
        return out[0], out[1], out[2]


#: The reference and the estimate are on the floor within this of the resting height, m.
GROUND_MARGIN_M = 0.005


def on_the_ground(z_desired: float, z_estimate: float, rest_height_m: float) -> bool:
    """Whether the reference and the estimated altitude both rest on the floor: at most
    :data:`GROUND_MARGIN_M` above ``rest_height_m`` (a reference below the floor is on it)."""
    top = rest_height_m + GROUND_MARGIN_M
    return z_desired <= top and z_estimate <= top


def ground_idle(hover_thrusts, fraction: float) -> np.ndarray:
    """The rotor thrusts at ground idle, N: every rotor at ``fraction`` of its hover thrust.

    The rotors spin alike, so that they exert no moment: the floor holds the attitude (a
    moment would pivot the vehicle on a contact point it only lightly presses).
    """
    return fraction * np.asarray(hover_thrusts, dtype=float)


def coupling_force(p_r, v_r, p_v, v_v, stiffness: float, damping: float) -> np.ndarray:
    """The viscoelastic coupling F_c = K_c (x_r - x_v) + B_c (v_r - v_v), N, in W."""
    (ax, ay, az), (bx, by, bz) = _xyz(p_r), _xyz(p_v)
    (cx, cy, cz), (dx, dy, dz) = _xyz(v_r), _xyz(v_v)
    k, b = stiffness, damping
    return np.array(
        (
            k * (ax - bx) + b * (cx - dx),
            k * (ay - by) + b * (cy - dy),
            k * (az - bz) + b * (cz - dz),
        )
    )
