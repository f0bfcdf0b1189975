"""The IMU, the pose source and the ``odometry`` EKF in a diagram: the wiring helper.

:func:`AddOdometry` adds (scenario ``imu`` and ``odometry``):

- ``pose_source: ground_truth``: nothing; the plant's state is what the consumers read (the
  ablation without any estimator).
- otherwise: ``imu_sensors``, ``imu`` (:func:`hapticnav.systems.imu.AddImu`),
  the pose source (``mocap`` / ``noisy_truth``: :class:`~hapticnav.systems.pose_source.
  TruthPoseSource` on the plant state; ``visual_odometry``: the ``camera`` and
  :class:`~hapticnav.systems.visual_odometry.VisualOdometry` on its images, reading the
  odometry's ``scale_drift`` for its scale correction and its ``imu_integral`` for the
  inertial bundle adjustment) and ``odometry``
  (:class:`~hapticnav.systems.odometry.Odometry`). With ``odometry.feedback: estimate`` the
  EKF's 13-vector is returned for the consumers, else the plant's state (the EKF still runs
  and is logged).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from hapticnav.common.run_schema import (
    BIAS_LABELS,
    ESTIMATE_LOG,
    IMU_LABELS,
    IMU_UNIT,
    ODOMETRY_DIAGNOSTICS_LABELS,
    ODOMETRY_DIAGNOSTICS_LOG,
    ODOMETRY_DIAGNOSTICS_UNIT,
    POSE_MEASUREMENT_LABELS,
    POSE_MEASUREMENT_UNIT,
    SIGMA_LABELS,
    SIGMA_UNIT,
    STATE_LABELS,
    STATE_UNIT,
    VO_DIAGNOSTICS_LABELS,
    VO_DIAGNOSTICS_LOG,
    VO_DIAGNOSTICS_UNIT,
)
from hapticnav.diagram.health import AddSignalFault, CameraImagePort
from hapticnav.systems.camera import AddVehicleCamera
from hapticnav.systems.imu import AddImu
from hapticnav.systems.odometry import Odometry
from hapticnav.systems.pose_source import TruthPoseSource
from hapticnav.systems.visual_odometry import VisualOdometry


@dataclass
class OdometryHandles:
    """What :func:`AddOdometry` added (None where absent)."""

    feedback_state: object  # the 13-vector OutputPort the consumers read
    estimate_state: object  # the EKF's (or the plant's, with ground_truth) 13-vector
    imu: object = None
    pose_source: object = None
    odometry: object = None
    camera: object = None
    signals: list = field(default_factory=list)  # (name, port, labels, unit)


def AddOdometry(builder, scenario, quad, vehicle_state) -> OdometryHandles:
    """Adds the IMU, the pose source and the EKF of ``scenario`` (see the module docstring)."""
    params = scenario.odometry
    if params.pose_source == "ground_truth":
        return OdometryHandles(feedback_state=vehicle_state, estimate_state=vehicle_state)
    imu = AddImu(
        builder, plant=quad.plant, body=quad.body, params=scenario.imu, seed=scenario.random_seed
    )
    # With the visual odometry, the EKF also follows its scale against the IMU's (the VO's
    # health monitor names a drift of it).
    health = scenario.health
    vision = params.pose_source == "visual_odometry"
    odometry = builder.AddSystem(
        Odometry(
            params=params,
            imu=scenario.imu,
            initial_position_m=scenario.vehicle.initial_position_m,
            initial_yaw_rad=math.radians(scenario.vehicle.initial_yaw_deg),
            scale_window_s=health.vo_scale_window_s if vision else 0.0,
            scale_min_excitation_m=health.vo_scale_min_excitation_m,
        )
    )
    odometry.set_name("odometry")
    # An injected imu_bias_step acts between the IMU and the EKF (imu_fault).
    imu_port = AddSignalFault(
        builder, scenario, imu.GetOutputPort("imu_measurement"), "imu_bias_step", "imu_fault"
    )
    builder.Connect(imu_port, odometry.GetInputPort("imu_measurement"))
    estimate = odometry.GetOutputPort("vehicle_state_estimate")
    handles = OdometryHandles(
        feedback_state=estimate if params.feedback == "estimate" else vehicle_state,
        estimate_state=estimate,
        imu=imu,
        odometry=odometry,
    )
    if params.pose_source in ("mocap", "noisy_truth"):
        p = getattr(params, params.pose_source)
        drift_p = getattr(p, "position_drift_m_per_sqrt_s", 0.0)
        drift_th = math.radians(getattr(p, "attitude_drift_deg_per_sqrt_s", 0.0))
        source = builder.AddSystem(
            TruthPoseSource(
                rate_hz=p.rate_hz,
                position_noise_m=p.position_noise_m,
                attitude_noise_rad=math.radians(p.attitude_noise_deg),
                position_drift_m_per_sqrt_s=drift_p,
                attitude_drift_rad_per_sqrt_s=drift_th,
                latency_s=p.latency_s,
                seed=scenario.random_seed,
                name=params.pose_source,
            )
        )
        builder.Connect(vehicle_state, source.GetInputPort("vehicle_state"))
    else:
        camera, intrinsics, X_BC = AddVehicleCamera(builder, quad, scenario.camera)
        source = builder.AddSystem(
            VisualOdometry(
                intrinsics=intrinsics,
                X_BC=X_BC.GetAsMatrix4(),
                params=params.visual_odometry,
                rate_hz=scenario.camera.rate_hz,
                prior_period_s=1.0 / scenario.imu.rate_hz,
                scale_window_s=health.vo_scale_window_s,
            )
        )
        image = CameraImagePort(builder, scenario, camera)
        builder.Connect(image, source.GetInputPort("color_image"))
        builder.Connect(estimate, source.GetInputPort("vehicle_state_prior"))
        # The VO's scale against the IMU's, for its scale correction (held in the odometry's
        # discrete state: no algebraic loop with the poses the odometry reads).
        builder.Connect(odometry.GetOutputPort("scale_drift"), source.GetInputPort("scale_drift"))
        # The IMU's integral, for the inertial bundle adjustment (computed from the filter:
        # sampled by the VO at the camera's instants, no algebraic loop either).
        builder.Connect(odometry.GetOutputPort("imu_integral"), source.GetInputPort("imu_integral"))
        handles.camera = camera
        handles.signals.append(
            (
                VO_DIAGNOSTICS_LOG,
                source.GetOutputPort("diagnostics"),
                VO_DIAGNOSTICS_LABELS,
                VO_DIAGNOSTICS_UNIT,
            )
        )
        handles.signals.append(
            (
                "odometry.scale_drift",
                odometry.GetOutputPort("scale_drift"),
                ["scale", "excitation_m"],
                "1, m",
            )
        )
    # An injected pose_dropout acts between the pose source and the EKF (pose_fault).
    pose_port = AddSignalFault(
        builder, scenario, source.GetOutputPort("pose_measurement"), "pose_dropout", "pose_fault"
    )
    builder.Connect(pose_port, odometry.GetInputPort("pose_measurement"))
    handles.pose_source = source
    name = source.get_name()
    handles.signals += [
        (ESTIMATE_LOG, estimate, STATE_LABELS, STATE_UNIT),
        ("odometry.sigma", odometry.GetOutputPort("sigma"), SIGMA_LABELS, SIGMA_UNIT),
        ("odometry.valid", odometry.GetOutputPort("valid"), ["valid"], "1"),
        (
            "odometry.pose_sigma",
            odometry.GetOutputPort("pose_sigma"),
            ["position_m", "attitude_rad"],
            "m, rad",
        ),
        (
            ODOMETRY_DIAGNOSTICS_LOG,
            odometry.GetOutputPort("diagnostics"),
            ODOMETRY_DIAGNOSTICS_LABELS,
            ODOMETRY_DIAGNOSTICS_UNIT,
        ),
        ("imu.imu_measurement", imu.GetOutputPort("imu_measurement"), IMU_LABELS, IMU_UNIT),
        ("imu.bias", imu.GetOutputPort("bias"), BIAS_LABELS, IMU_UNIT),
        (
            f"{name}.pose_measurement",
            source.GetOutputPort("pose_measurement"),
            POSE_MEASUREMENT_LABELS,
            POSE_MEASUREMENT_UNIT,
        ),
    ]
    return handles
