"""Your own low-level controller in place of ours: a small-angle PD controller as a LeafSystem.

``build_diagram(scenario, controller_factory=...)`` adds the system the factory returns in place
of our ``low_level_controller`` (a geometric SO(3) controller) and wires it the same way. The
replacement needs the same ports:

- inputs ``vehicle_state`` (13: ``[q_WB (w, x, y, z), p_WB, w_WB, v_WB]``), ``x_desired`` and
  ``v_desired`` (3 each: the virtual slave's position and velocity, W; the scripted reference
  also connects ``a_desired``);
- outputs ``rotor_thrusts`` (4, N; rotors in the "+" layout: 0 at +x, 1 at +y, 2 at -x, 3 at
  -y, drag moments +, -, +, -) and ``F_c`` (3, N: the coupling force back to the virtual slave,
  ``K_c (x_r - x_v) + B_c (v_r - v_v)``).

The controller below is the textbook near-hover one: a PD position loop gives the desired
acceleration, small-angle inversion the desired roll and pitch, a PD attitude loop the body
torques, and the "+" mixer the four thrusts. Outputs are discrete state at 500 Hz (held
between updates, never recomputed at plant steps). Run::

    python examples/swap_controller.py [--duration S] [--out DIR]

It flies the default scenario's take-off and the start of the inspection with this controller
and reports how well the vehicle tracks the virtual slave.
"""

import argparse
import json
import math
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, LeafSystem

from hapticnav.config.scenario import load_scenario
from hapticnav.control.flight import coupling_force
from hapticnav.diagram.builder import build_diagram
from hapticnav.simulation.run import collect_logs, compute_metrics

GRAVITY = 9.81


def roll_pitch_yaw(q_wxyz):
    """Roll, pitch, yaw (Drake's RollPitchYaw convention) of a unit quaternion."""
    w, x, y, z = q_wxyz
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


class NearHoverController(LeafSystem):
    """A small-angle PD position + attitude controller with the low_level_controller's ports.

    Args:
        vehicle: ``hapticnav.control.flight.VehicleProperties`` (mass, inertia, arm, ratio).
        yaw_rad: the held yaw.
        coupling: ``(K_c, B_c)`` of the coupling force F_c, N/m and N s/m.
        rate_hz: update rate.
    """

    def __init__(self, *, vehicle, yaw_rad=0.0, coupling=(5.0, 2.0), rate_hz=500.0):
        super().__init__()
        self._vehicle = vehicle
        self._yaw = yaw_rad
        self._K_c, self._B_c = coupling
        wn, zeta = 2.5, 0.9  # position loop
        self._kp, self._kd = wn * wn, 2 * zeta * wn
        wn_a = 18.0  # attitude loop
        self._ka, self._kw = wn_a * wn_a, 2 * 0.9 * wn_a
        self._max_tilt = math.radians(25.0)
        self._state = self.DeclareVectorInputPort("vehicle_state", 13)
        self._x_d = self.DeclareVectorInputPort("x_desired", 3)
        self._v_d = self.DeclareVectorInputPort("v_desired", 3)
        self._a_d = self.DeclareVectorInputPort("a_desired", 3)  # optional
        hover = np.full(4, vehicle.mass_kg * GRAVITY / 4)
        self._thrusts = self.DeclareDiscreteState(BasicVector(hover))
        self._F_c = self.DeclareDiscreteState(3)
        self.DeclareStateOutputPort("rotor_thrusts", self._thrusts)
        self.DeclareStateOutputPort("F_c", self._F_c)
        self.DeclarePeriodicDiscreteUpdateEvent(1.0 / rate_hz, 0.0, self._update)

    def _update(self, context, discrete_state):
        s = self._state.Eval(context)
        p, w, v = s[4:7], s[7:10], s[10:13]
        x_d, v_d = self._x_d.Eval(context), self._v_d.Eval(context)
        a_ff = self._a_d.Eval(context) if self._a_d.HasValue(context) else np.zeros(3)
        a = self._kp * (x_d - p) + self._kd * (v_d - v) + a_ff
        roll, pitch, yaw = roll_pitch_yaw(s[0:4])
        # Small-angle inversion: tilting by pitch gives +x acceleration g pitch, roll -y.
        c, sn = math.cos(yaw), math.sin(yaw)
        pitch_d = np.clip((a[0] * c + a[1] * sn) / GRAVITY, -self._max_tilt, self._max_tilt)
        roll_d = np.clip((a[0] * sn - a[1] * c) / GRAVITY, -self._max_tilt, self._max_tilt)
        m = self._vehicle.mass_kg
        thrust = m * (GRAVITY + a[2]) / max(math.cos(roll) * math.cos(pitch), 0.5)
        Ixx, Iyy, Izz = self._vehicle.inertia_kg_m2
        tau_x = Ixx * (self._ka * (roll_d - roll) - self._kw * w[0])
        tau_y = Iyy * (self._ka * (pitch_d - pitch) - self._kw * w[1])
        yaw_error = (self._yaw - yaw + math.pi) % (2 * math.pi) - math.pi
        tau_z = Izz * (0.25 * self._ka * yaw_error - 0.5 * self._kw * w[2])
        # "+" mixer: tau_x = L (T1 - T3), tau_y = L (T2 - T0), tau_z = k (T0 - T1 + T2 - T3).
        L, k = self._vehicle.arm_length_m, self._vehicle.moment_ratio_m
        T = np.array(
            [
                thrust / 4 - tau_y / (2 * L) + tau_z / (4 * k),
                thrust / 4 + tau_x / (2 * L) - tau_z / (4 * k),
                thrust / 4 + tau_y / (2 * L) + tau_z / (4 * k),
                thrust / 4 - tau_x / (2 * L) - tau_z / (4 * k),
            ]
        )
        discrete_state.set_value(self._thrusts, np.clip(T, 0.0, self._vehicle.max_rotor_thrust_N))
        discrete_state.set_value(self._F_c, coupling_force(p, v, x_d, v_d, self._K_c, self._B_c))


def near_hover_factory(scenario, vehicle):
    """The ``controller_factory`` for ``build_diagram``."""
    c = scenario.low_level_controller
    return NearHoverController(
        vehicle=vehicle,
        yaw_rad=math.radians(scenario.vehicle.initial_yaw_deg),
        coupling=(c.coupling_stiffness_N_per_m, c.coupling_damping_N_s_per_m),
        rate_hz=c.rate_hz,
    )


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=8.0, help="simulated time, s")
    parser.add_argument("--out", type=Path, default=Path("runs/swap_controller"))
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE")
    args = parser.parse_args(argv)

    scenario = load_scenario(overrides=[f"duration_s={args.duration}", *args.set])
    built = build_diagram(scenario, controller_factory=near_hover_factory)
    controller = built.diagram.GetSubsystemByName("low_level_controller")
    print("low_level_controller is", type(controller).__name__)
    simulator = Simulator(built.diagram)
    simulator.AdvanceTo(scenario.duration_s)
    logs = collect_logs(built, simulator.get_context())
    metrics = compute_metrics(logs, duration_s=scenario.duration_s, wall_time_s=0.0)
    result = {
        "controller": type(controller).__name__,
        "tracking_rms_m": metrics["tracking_rms_m"],
        "tracking_max_m": metrics["tracking_max_m"],
        "min_clearance_m": metrics["min_clearance_m"],
        "final_altitude_m": float(logs["plant.vehicle_state"][-1, 6]),
        "final_virtual_slave_altitude_m": float(logs["virtual_slave.x_v"][-1, 2]),
        "max_abs_yaw_deg": max(
            abs(math.degrees(roll_pitch_yaw(q)[2])) for q in logs["plant.vehicle_state"][:, :4]
        ),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "result.json").write_text(json.dumps(result, indent=2) + "\n")
    for key, value in result.items():
        print(f"{key}: {value}")
    return result


if __name__ == "__main__":
    main()
