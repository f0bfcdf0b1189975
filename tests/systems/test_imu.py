"""The IMU: the sensors' period means on the flying vehicle, and the noise model's statistics."""

import math

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from hapticnav.analysis.logs import columns
from hapticnav.common.labels import QUATERNION, STATE_LABELS, VELOCITY
from hapticnav.common.rotation import quat_to_rotation, rotation_log
from hapticnav.common.run_schema import IMU_LABELS
from hapticnav.config.scenario import load_scenario
from hapticnav.odometry.params import ImuParams
from hapticnav.simulation.run import simulate_logs
from hapticnav.systems.imu import ImuNoise


def test_noise_model_has_the_documented_white_noise_and_bias_random_walk():
    params = ImuParams()
    builder = DiagramBuilder()
    f_true, w_true = np.array([0.1, -0.2, 9.81]), np.array([0.01, 0.02, -0.03])
    imu = builder.AddSystem(ImuNoise(params=params, seed=3))
    for port, value in (("specific_force_ideal", f_true), ("angular_rate_ideal", w_true)):
        src = builder.AddSystem(ConstantVectorSource(value))
        builder.Connect(src.get_output_port(), imu.GetInputPort(port))
    period = 1.0 / params.rate_hz
    meas = LogVectorOutput(imu.GetOutputPort("imu_measurement"), builder, publish_period=period)
    bias = LogVectorOutput(imu.GetOutputPort("bias"), builder, publish_period=period)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.Initialize()
    simulator.AdvanceTo(20.0)
    ctx = simulator.get_context()
    y = meas.FindLog(ctx).data().T[1:]
    b = bias.FindLog(ctx).data().T[1:]
    white = y - np.r_[f_true, w_true] - b
    expected_white = np.r_[
        np.full(3, params.accel_noise_density), np.full(3, params.gyro_noise_density)
    ] * math.sqrt(params.rate_hz)
    assert np.allclose(white.std(axis=0), expected_white, rtol=0.05)
    assert np.all(np.abs(white.mean(axis=0)) < 4 * expected_white / math.sqrt(len(white)))
    steps = np.diff(b, axis=0)
    expected_step = np.r_[
        np.full(3, params.accel_bias_random_walk), np.full(3, params.gyro_bias_random_walk)
    ] / math.sqrt(params.rate_hz)
    assert np.allclose(steps.std(axis=0), expected_step, rtol=0.05)
    assert np.allclose(
        b[0],
        np.r_[params.accel_initial_bias_m_per_s2, params.gyro_initial_bias_rad_per_s],
        atol=5 * expected_step.max(),
    )
    # Same seed, same noise: reproducible runs.
    simulator2 = Simulator(diagram)
    simulator2.Initialize()
    simulator2.AdvanceTo(0.1)
    y2 = meas.FindLog(simulator2.get_context()).data().T[1:]
    assert np.allclose(y2, y[: len(y2)])


def test_sensors_measure_the_flying_vehicles_mean_specific_force_and_rate_over_each_period():
    scenario = load_scenario(
        overrides=[
            "reference_source=scripted",
            "duration_s=4.0",
            "scripted_reference.wait_s=0.5",
            "scripted_reference.takeoff_s=2.5",
            "logging.rate_hz=500",
            "odometry.feedback=ground_truth",
        ]
    )
    _, logs = simulate_logs(scenario)
    x = logs["plant.vehicle_state"]
    t = logs["plant.vehicle_state.time"]
    assert np.allclose(np.diff(t), 1.0 / scenario.imu.rate_hz)  # logged at the IMU's instants
    ideal = logs["imu.imu_measurement"] - logs["imu.bias"]  # plus white noise only
    # The mean specific force over each period [t_(k-1), t_k], from the plant's velocities at
    # its ends, in B (the two ends' rotations averaged).
    dt = np.diff(t)[:, None]
    q_WB = columns(x, STATE_LABELS, *QUATERNION)
    R = np.array([quat_to_rotation(q) for q in q_WB])
    f_W = np.diff(columns(x, STATE_LABELS, *VELOCITY), axis=0) / dt + [0.0, 0.0, 9.81]
    f_B = np.einsum("nji,nj->ni", 0.5 * (R[:-1] + R[1:]), f_W)
    flying = (t[1:] > 0.8) & (t[1:] < 3.8)
    f_ideal = columns(ideal, IMU_LABELS, "fx", "fy", "fz")[1:]
    white = scenario.imu.accel_noise_density * math.sqrt(scenario.imu.rate_hz)
    err = f_ideal[flying] - f_B[flying]
    assert np.sqrt(np.mean(err**2)) < 1.2 * white  # the white noise alone, m/s^2
    assert abs(np.mean(f_ideal[flying, 2]) - 9.81) < 0.3  # climbing: near 1 g
    # The mean angular rate: each period's rotation increment R_(k-1)^T R_k over the period.
    w_B = np.array([rotation_log(a.T @ b) for a, b in zip(R[:-1], R[1:], strict=True)]) / dt
    w_ideal = columns(ideal, IMU_LABELS, "wx", "wy", "wz")[1:]
    white = scenario.imu.gyro_noise_density * math.sqrt(scenario.imu.rate_hz)
    assert np.sqrt(np.mean((w_ideal - w_B) ** 2)) < 1.2 * white
