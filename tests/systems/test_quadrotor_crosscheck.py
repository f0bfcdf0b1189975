"""The MultibodyPlant vehicle against Drake's own pydrake.examples.QuadrotorPlant."""

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.examples import QuadrotorPlant
from pydrake.math import RollPitchYaw, RotationMatrix
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from hapticnav.systems.quadrotor import AddQuadrotorPlant


def _simulate(diagram, log, x0=None, duration=2.0):
    sim = Simulator(diagram)
    if x0 is not None:
        sim.get_mutable_context().SetContinuousState(x0)
    # Fixed-step RK3 at 1 ms on both (no error control): truncation error ~1e-9 m here.
    ApplySimulatorConfig(
        SimulatorConfig(
            integration_scheme="runge_kutta3", max_step_size=1e-3, use_error_control=False
        ),
        sim,
    )
    sim.AdvanceTo(duration)
    return log.FindLog(sim.get_context()).data()


def test_open_loop_flight_agrees_with_drake_quadrotor_plant(make_scenario):
    scenario = make_scenario("vehicle.initial_position_m=[-2.0, 0.5, 1.5]")
    hover = scenario.vehicle.mass_kg * 9.81 / 4
    # Unequal rotor thrusts: the vehicle climbs, rolls, pitches and yaws.
    u = hover * np.array([1.03, 1.028, 1.027, 1.0285])

    # Ours: a continuous MultibodyPlant with Propellers (no contact during the flight).
    builder = DiagramBuilder()
    quad = AddQuadrotorPlant(builder, scenario, time_step_s=0.0)
    src = builder.AddSystem(ConstantVectorSource(u))
    builder.Connect(src.get_output_port(), quad.rotor_saturation.get_input_port())
    ours_log = LogVectorOutput(quad.plant.get_state_output_port(quad.model_instance), builder, 0.1)
    ours = _simulate(builder.Build(), ours_log)

    # Drake's reference with the same mass, inertia, arm length and kM / kF (kF = 1: u = thrust).
    v = quad.vehicle
    builder = DiagramBuilder()
    plant = builder.AddSystem(
        QuadrotorPlant(v.mass_kg, v.arm_length_m, np.diag(v.inertia_kg_m2), 1.0, v.moment_ratio_m)
    )
    src = builder.AddSystem(ConstantVectorSource(u))
    builder.Connect(src.get_output_port(), plant.get_input_port(0))
    ref_log = LogVectorOutput(plant.get_output_port(0), builder, 0.1)
    x0 = np.zeros(12)
    x0[0:3] = scenario.vehicle.initial_position_m
    ref = _simulate(builder.Build(), ref_log, x0)

    assert ours.shape == (13, ref.shape[1])
    # It did move: climbed and rotated noticeably.
    assert ref[2, -1] - ref[2, 0] > 0.1
    assert np.abs(ref[3:6, -1]).max() > 0.05
    assert np.abs(ours[4:7] - ref[0:3]).max() < 1e-3
    rpy = np.array(
        [
            RollPitchYaw(RotationMatrix(Quaternion(q / np.linalg.norm(q)))).vector()
            for q in ours[:4].T
        ]
    ).T
    assert np.abs(rpy - ref[3:6]).max() < 1e-3
