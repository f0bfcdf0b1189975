"""The odometry EKF in the diagram: mocap flight ATE, latency, bypass, bad pose input."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from hapticnav.analysis.logs import LabelledLogs, columns
from hapticnav.analysis.odometry import odometry_metrics, read_tum, write_tum_trajectories
from hapticnav.common.labels import STATE_LABELS, XYZ
from hapticnav.common.run_schema import (
    BIAS_LABELS,
    ESTIMATE_LOG,
    ODOMETRY_DIAGNOSTICS_LABELS,
    POSE_MEASUREMENT_LABELS,
    TRUTH_LOG,
)
from hapticnav.config.scenario import load_scenario
from hapticnav.odometry.params import ImuParams, OdometryParams
from hapticnav.simulation.run import simulate_logs
from hapticnav.systems.odometry import Odometry

SHORT_FLIGHT = [
    "reference_source=scripted",
    "duration_s=9.0",
    "scripted_reference.wait_s=0.5",
    "scripted_reference.takeoff_s=2.5",
    "scripted_reference.transit_s=2.5",
]


def simulate(overrides):
    return simulate_logs(load_scenario(overrides=overrides))


@pytest.fixture(scope="module")
def mocap_flight():
    return simulate(SHORT_FLIGHT + ["odometry.pose_source=mocap", "odometry.feedback=estimate"])


def test_mocap_ekf_in_the_loop_keeps_the_ate_under_5_mm(mocap_flight, tmp_path):
    built, logs = mocap_flight
    m = odometry_metrics(logs)
    assert m["odometry_ate_m"] < 0.005, m
    assert m["odometry_final_error_m"] < 0.005, m
    # ~100 Hz poses accepted, none refused.
    assert m["odometry_poses_accepted"] > 800
    assert m["odometry_imu_refused"] == 0
    # The vehicle flew (climbed to 1 m) on the estimate.
    assert columns(logs[TRUTH_LOG], STATE_LABELS, "z").max() > 0.9
    # The estimated gyro bias approaches the true one (~0.1 deg/s).
    gyro_bias = ("bgx", "bgy", "bgz")
    b_g = columns(logs["odometry.diagnostics"][-1], ODOMETRY_DIAGNOSTICS_LABELS, *gyro_bias)
    assert np.linalg.norm(b_g - columns(logs["imu.bias"][-1], BIAS_LABELS, *gyro_bias)) < 1e-3
    assert LabelledLogs.of(logs, built.signals).columns("odometry.valid", "valid")[-1] == 1.0
    # TUM files: timestamp tx ty tz qx qy qz qw, truth and estimate.
    paths = write_tum_trajectories(tmp_path, logs)
    assert [p.name for p in paths] == ["trajectory_truth.tum", "trajectory_estimate.tum"]
    t, rows = read_tum(tmp_path / "trajectory_estimate.tum")
    assert rows.shape[1] == 7 and np.allclose(np.linalg.norm(rows[:, 3:7], axis=1), 1, atol=1e-5)
    est = logs[ESTIMATE_LOG]
    assert np.allclose(rows[:, 0:3], columns(est, STATE_LABELS, *XYZ), atol=2e-6)
    assert np.allclose(rows[:, 6], columns(est, STATE_LABELS, "qw"), atol=2e-6)  # qw last


def test_mocap_measurements_are_delivered_late_with_their_capture_time(mocap_flight):
    built, logs = mocap_flight
    z = logs["mocap.pose_measurement"]
    t = logs["mocap.pose_measurement.time"]
    fresh = columns(z, POSE_MEASUREMENT_LABELS, "valid") > 0.5
    t_capture = columns(z[fresh], POSE_MEASUREMENT_LABELS, "t_capture")
    age = t[fresh] - t_capture
    latency = built.scenario.odometry.mocap.latency_s
    # The log (100 Hz) sees each pose 0 .. 10 ms after release; release = capture + latency.
    assert age.min() >= latency - 1e-9
    # The capture-time pose is the truth at the capture instant (+ 0.5 mm noise).
    truth_t = logs[TRUTH_LOG + ".time"]
    p_truth = columns(logs[TRUTH_LOG], STATE_LABELS, *XYZ)
    idx = np.searchsorted(truth_t, t_capture - 1e-9)
    ok = np.abs(truth_t[np.minimum(idx, len(truth_t) - 1)] - t_capture) < 1e-9
    p_measured = columns(z[fresh][ok], POSE_MEASUREMENT_LABELS, *XYZ)
    err = np.linalg.norm(p_measured - p_truth[idx[ok]], axis=1)
    assert np.sqrt(np.mean(err**2)) < 3 * 0.0005 * math.sqrt(3)


def test_ground_truth_source_bypasses_the_ekf():
    built, logs = simulate(
        SHORT_FLIGHT[:2] + ["duration_s=0.5", "odometry.pose_source=ground_truth"]
    )
    names = [
        built.diagram.GetSystems()[i].get_name() for i in range(len(built.diagram.GetSystems()))
    ]
    assert "odometry" not in names and "imu" not in names
    m = odometry_metrics(logs)
    assert m["odometry_ate_m"] == 0.0


def test_bad_pose_input_is_refused_and_never_propagated():
    system = Odometry(params=OdometryParams(), imu=ImuParams(), initial_position_m=[0, 0, 1])
    context = system.CreateDefaultContext()
    system.GetInputPort("imu_measurement").FixValue(context, np.r_[0, 0, 9.81, 0, 0, 0])
    pose = np.zeros(12)
    for k, bad in enumerate(
        (
            np.r_[0.0, 1, 0, 0, 0, np.nan, 0, 1, 0.01, 0.01, 1, 1],  # NaN position
            np.r_[0.0, 2, 0, 0, 0, 0, 0, 1, 0.01, 0.01, 1, 2],  # not a rotation
            np.r_[0.0, 1, 0, 0, 0, 0, 0, 1, -1.0, 0.01, 1, 3],  # negative std
        )
    ):
        pose[:] = bad
        system.GetInputPort("pose_measurement").FixValue(context, pose)
        context.SetTime(0.002 * (k + 1))
        state = context.get_mutable_state()
        system.CalcForcedUnrestrictedUpdate(context, state)
    diag = system.GetOutputPort("diagnostics").Eval(context)
    assert diag[ODOMETRY_DIAGNOSTICS_LABELS.index("n_rejected")] == 3
    assert diag[ODOMETRY_DIAGNOSTICS_LABELS.index("n_accepted")] == 0
    x = system.GetOutputPort("vehicle_state_estimate").Eval(context)
    assert np.all(np.isfinite(x)) and np.allclose(
        columns(x, STATE_LABELS, *XYZ), [0, 0, 1], atol=1e-4
    )
    assert system.GetOutputPort("valid").Eval(context)[0] == 0.0
    # A NaN IMU sample is refused too (counted), the state stays finite.
    system.GetInputPort("imu_measurement").FixValue(context, np.full(6, np.nan))
    context.SetTime(0.01)
    system.CalcForcedUnrestrictedUpdate(context, context.get_mutable_state())
    diag = system.GetOutputPort("diagnostics").Eval(context)
    assert diag[ODOMETRY_DIAGNOSTICS_LABELS.index("n_bad_imu")] == 1
    assert np.all(np.isfinite(system.GetOutputPort("vehicle_state_estimate").Eval(context)))


def test_the_imu_integral_is_the_imus_acceleration_integrated_once_and_twice():
    """A level body accelerating up at 1 m/s^2 for 1 s (no pose: dead reckoning): the
    ``imu_integral`` port reads the IMU's velocity change and displacement in W, gravity
    removed (the VO's inertial bundle adjustment takes their differences)."""
    system = Odometry(params=OdometryParams(), imu=ImuParams(), initial_position_m=[0, 0, 1])
    context = system.CreateDefaultContext()
    system.GetInputPort("imu_measurement").FixValue(context, np.r_[0, 0, 9.81 + 1.0, 0, 0, 0])
    simulator = Simulator(system, context)
    simulator.AdvanceTo(1.0)
    m = system.GetOutputPort("imu_integral").Eval(context)
    # From the first sample on (one IMU period after the start): v = a T, p = a T^2 / 2.
    T = 1.0 - 1.0 / ImuParams().rate_hz
    np.testing.assert_allclose(m[:6], [0, 0, T, 0, 0, 0.5 * T * T], atol=1e-9)
    # ... and the filter's accelerometer bias it was integrated with (the start's, 0).
    np.testing.assert_array_equal(m[6:], system.ekf(context).x.b_a)
    # The estimate integrated the same acceleration.
    x = system.GetOutputPort("vehicle_state_estimate").Eval(context)
    np.testing.assert_allclose(columns(x, STATE_LABELS, *XYZ), [0, 0, 1 + 0.5 * T * T], atol=1e-9)


def test_scenario_rejects_bad_odometry_fields():
    from hapticnav.common.errors import ConfigError

    for override, field in (
        ("odometry.pose_source=lidar", "odometry.pose_source"),
        ("odometry.feedback=maybe", "odometry.feedback"),
        ("imu.accel_noise_density=-1", "imu.accel_noise_density"),
        ("odometry.mocap.latency_s=0.9", "odometry.mocap.latency_s"),
        ("odometry.history_s=0.001", "odometry.history_s"),
        ("scripted_reference.path=zigzag", "scripted_reference.path"),
    ):
        with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
            load_scenario(overrides=[override])


def test_noisy_truth_source_has_its_documented_noise_drift_and_latency():
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    from hapticnav.systems.pose_source import TruthPoseSource

    truth = np.r_[1.0, 0, 0, 0, 0.5, -0.2, 1.0, np.zeros(6)]
    errors = []
    for seed in range(8):
        builder = DiagramBuilder()
        source = builder.AddSystem(
            TruthPoseSource(
                rate_hz=30.0,
                position_noise_m=0.005,
                attitude_noise_rad=math.radians(0.3),
                position_drift_m_per_sqrt_s=0.002,
                attitude_drift_rad_per_sqrt_s=math.radians(0.02),
                latency_s=0.033,
                seed=seed,
            )
        )
        const = builder.AddSystem(ConstantVectorSource(truth))
        builder.Connect(const.get_output_port(), source.GetInputPort("vehicle_state"))
        diagram = builder.Build()
        simulator = Simulator(diagram)
        simulator.Initialize()
        context = source.GetMyContextFromRoot(simulator.get_context())
        seen = {}
        for k in range(1, 30 * 16):
            simulator.AdvanceTo(k / 30.0 + 0.04)
            z = source.GetOutputPort("pose_measurement").Eval(context)
            # Released 33 ms after its capture, stamped with the capture time.
            t_capture, seq = columns(z, POSE_MEASUREMENT_LABELS, "t_capture", "seq")
            assert simulator.get_context().get_time() - t_capture >= 0.033 - 1e-9
            p_measured = columns(z, POSE_MEASUREMENT_LABELS, *XYZ)
            seen[int(seq)] = p_measured - columns(truth, STATE_LABELS, *XYZ)
        errors.append(np.array([seen[i] for i in sorted(seen)]))
    e = np.array([err[: min(len(x) for x in errors)] for err in errors])  # (seeds, N, 3)
    # Early on: white noise dominates (std 5 mm per axis).
    assert 0.0035 < e[:, :30].std() < 0.0065
    # After ~15 s the drift adds 0.002 * sqrt(15) = 7.7 mm std per axis: total ~9 mm.
    late = e[:, -30:].std()
    assert 0.006 < late < 0.013, late


def test_sigma_and_position_std_are_the_filter_covariance_s_whenever_read():
    """``sigma`` and the diagnostics' ``sigma_position_m`` are computed from the filter's
    covariance when read (the filter computes it only then): at the start, the initial
    covariance's (before the first step too), and after each step the covariance's at that
    step, which the IMU's noise makes grow."""
    params = OdometryParams()
    system = Odometry(params=params, imu=ImuParams(), initial_position_m=[0, 0, 1])
    simulator = Simulator(system)
    context = simulator.get_mutable_context()
    system.GetInputPort("imu_measurement").FixValue(context, np.r_[0.1, 0, 9.81, 0, 0, 0.2])
    index = ODOMETRY_DIAGNOSTICS_LABELS.index("sigma_position_m")
    fresh = system.CreateDefaultContext()
    assert system.GetOutputPort("diagnostics").Eval(fresh)[index] == pytest.approx(
        params.initial_position_sigma_m
    )
    simulator.Initialize()
    diagnostics = system.GetOutputPort("diagnostics").Eval(context)
    assert diagnostics[index] == pytest.approx(params.initial_position_sigma_m)
    previous = 0.0
    for t in (0.02, 0.1, 0.5):
        simulator.AdvanceTo(t)
        ekf = system.ekf(context)
        P = ekf.P
        sigma = system.GetOutputPort("sigma").Eval(context)
        np.testing.assert_array_equal(sigma, np.sqrt(np.diagonal(P)))
        position_std = system.GetOutputPort("diagnostics").Eval(context)[index]
        assert position_std == pytest.approx(math.sqrt(np.linalg.eigvalsh(P[0:3, 0:3]).max()))
        assert t - 0.0021 < ekf.t <= t and sigma[0] > previous
        previous = sigma[0]
