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

from hapticnav.common.rotation import quat_to_rotation

GRAVITY_M_PER_S2 = 9.81
E3 = np.array([0.0, 0.0, 1.0])


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for 3-vectors (np.cross is ~20 us a call; this is ~1 us)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def _norm3(a: np.ndarray) -> float:
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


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

    def desired_force(self, p, v, p_d, v_d, a_d) -> np.ndarray:
        """The desired thrust vector in W (N), tilt-limited."""
        m = self.vehicle.mass_kg
        a = a_d + self.kp * (p_d - p) + self.kd * (v_d - v)
        f = m * (a + GRAVITY_M_PER_S2 * E3)
        # Keep some upward thrust, and limit the tilt by shrinking the horizontal part.
        f[2] = max(f[2], 0.2 * m * GRAVITY_M_PER_S2)
        horizontal = math.hypot(f[0], f[1])
        limit = self.tan_max_tilt * f[2]
        if horizontal > limit:
            f[0:2] *= limit / horizontal
        return f

    def compute(self, state: np.ndarray, p_d, v_d, a_d) -> np.ndarray:
        """Rotor thrusts (4,) in N for the free-body ``state`` (13,) and the reference."""
        q = state[0:4]
        p = state[4:7]
        w_W = state[7:10]
        v = state[10:13]
        R = quat_to_rotation(q)
        f = self.desired_force(p, v, p_d, v_d, a_d)
        thrust = float(f @ R[:, 2])

        b3d = f / _norm3(f)
        b2d = cross(b3d, self._b1c)
        b2d /= _norm3(b2d)
        b1d = cross(b2d, b3d)
        Rd = np.column_stack((b1d, b2d, b3d))
        E = Rd.T @ R - R.T @ Rd
        e_R = 0.5 * np.array([E[2, 1], E[0, 2], E[1, 0]])
        w_B = R.T @ w_W
        moment = -self.kR * e_R - self.kw * w_B + cross(w_B, self.J * w_B)

        thrusts = self.A_inv @ np.array([thrust, moment[0], moment[1], moment[2]])
        return np.clip(thrusts, 0.0, self.vehicle.max_rotor_thrust_N)

    def hover_thrusts(self) -> np.ndarray:
        """Thrust of each rotor at hover, m g / 4."""
        return np.full(4, self.vehicle.mass_kg * GRAVITY_M_PER_S2 / 4.0)


def coupling_force(p_r, v_r, p_v, v_v, stiffness: float, damping: float) -> np.ndarray:
    """The viscoelastic coupling F_c = K_c (x_r - x_v) + B_c (v_r - v_v), N, in W."""
    return stiffness * (np.asarray(p_r) - p_v) + damping * (np.asarray(v_r) - v_v)
