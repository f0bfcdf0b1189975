"""The health monitors and the injected faults in a diagram: the wiring helpers.

- :func:`CameraImagePort`: the image the camera's consumers (perception, visual odometry)
  read: the camera's own, or the ``camera_fault`` block's when the scenario injects a camera
  fault.
- :func:`AddSignalFault`: a :class:`~hapticnav.systems.signal_fault.SignalFault` in a
  vector signal's path (pose, IMU, hand force) when the scenario injects that fault.
- :func:`channel_fault_spans`: the channel's outages and delay spikes.
- :func:`AddHealthMonitors`: the ``health_*`` blocks on what the diagram has (camera, visual
  odometry, EKF, and always the divergence monitor), wired from the subsystems' names.

What each monitor checks is :mod:`hapticnav.health.checks`; ``docs/faults.md`` designs what
each fault does.
"""

from __future__ import annotations

from pydrake.common.value import AbstractValue
from pydrake.systems.sensors import ImageRgba8U

from hapticnav.health.checks import (
    DIVERGED,
    FAILED,
    CameraCheck,
    DivergenceCheck,
    EkfCheck,
    VisualOdometryCheck,
)
from hapticnav.health.faults import channel_faults, signal_effect
from hapticnav.health.params import CAMERA_FAULTS
from hapticnav.systems.camera_fault import CameraFault
from hapticnav.systems.health_monitor import HealthMonitor
from hapticnav.systems.signal_fault import SignalFault

#: Entries of the visual odometry's diagnostics read by its monitor (VO_DIAGNOSTICS_LABELS).
_VO_STATUS, _VO_INITIALISATIONS = 1, 8
#: Entries of the odometry's diagnostics read by the EKF monitor (ODOMETRY_DIAGNOSTICS_LABELS).
_EKF_ACCEPTED, _EKF_REJECTED, _EKF_CHI2 = 0, 1, 3


def CameraImagePort(builder, scenario, camera):
    """The ``color_image`` port the camera's consumers read (adds ``camera_fault`` once when
    the scenario injects a camera fault)."""
    if not any(f.kind in CAMERA_FAULTS for f in scenario.faults):
        return camera.GetOutputPort("color_image")
    if builder.HasSubsystemNamed("camera_fault"):
        return builder.GetSubsystemByName("camera_fault").GetOutputPort("color_image")
    c = scenario.camera
    fault = builder.AddSystem(
        CameraFault(
            faults=scenario.faults, width_px=c.width_px, height_px=c.height_px, rate_hz=c.rate_hz
        )
    )
    builder.Connect(camera.GetOutputPort("color_image"), fault.GetInputPort("color_image"))
    return fault.GetOutputPort("color_image")


def AddSignalFault(builder, scenario, port, kind: str, name: str):
    """``port`` itself, or the output of a ``name`` fault block fed by it when the scenario
    injects faults of ``kind`` (pose_dropout, imu_bias_step, operator_release)."""
    effect = signal_effect(scenario.faults, kind, port.size())
    if not effect:
        return port
    block = builder.AddSystem(SignalFault(effect=effect, name=name))
    builder.Connect(port, block.get_input_port())
    return block.get_output_port()


def channel_fault_spans(scenario) -> dict:
    """Keyword arguments of :class:`~hapticnav.systems.channel.Channel` for the faults."""
    outages, spikes = channel_faults(scenario.faults)
    return {"outages_s": outages, "delay_spikes_s": spikes}


def AddHealthMonitors(builder, scenario, vehicle_state) -> dict[str, str]:
    """Adds the monitors (none with ``health.enabled`` false); returns ``{name: kind}``.

    ``vehicle_state``: the plant's 13-vector (ground truth)."""
    p = scenario.health
    if not p.enabled:
        return {}
    kinds = {}
    has = builder.HasSubsystemNamed
    get = builder.GetSubsystemByName

    def add(name, kind, inputs, make_check, evaluate, sources):
        monitor = builder.AddSystem(
            HealthMonitor(
                name=name,
                kind=kind,
                rate_hz=p.rate_hz,
                inputs=inputs,
                make_check=make_check,
                evaluate=evaluate,
            )
        )
        for port_name, source in sources.items():
            builder.Connect(source, monitor.GetInputPort(port_name))
        kinds[name] = kind

    if has("camera"):
        camera = get("camera")
        image = CameraImagePort(builder, scenario, camera)
        model = AbstractValue.Make(ImageRgba8U(0, 0))
        sources = {"color_image": image, "vehicle_state": vehicle_state}
        inputs = [("color_image", model, False), ("vehicle_state", 13, False)]
        if camera.HasOutputPort("image_time"):
            sources["image_time"] = camera.GetOutputPort("image_time")
            inputs.append(("image_time", 1, False))

        def camera_eval(check, t, u):
            image_time = None if u.get("image_time") is None else float(u["image_time"][0])
            return check.update(t, u["color_image"].data, u["vehicle_state"], image_time)

        frame_age_s = 1.0 / scenario.camera.rate_hz + scenario.camera.render_delay_s
        add(
            "health_camera",
            FAILED,
            inputs,
            lambda: CameraCheck(p, frame_age_s),
            camera_eval,
            sources,
        )

    if has("visual_odometry"):

        def vo_eval(check, t, u):
            d = u["diagnostics"]
            scale = u.get("scale_drift")
            return check.update(t, float(d[_VO_STATUS]), float(d[_VO_INITIALISATIONS]), scale)

        vo = get("visual_odometry").GetOutputPort("diagnostics")
        inputs = [("diagnostics", vo.size(), False)]
        sources = {"diagnostics": vo}
        if has("odometry"):  # the VO's scale against the IMU's
            sources["scale_drift"] = get("odometry").GetOutputPort("scale_drift")
            inputs.append(("scale_drift", 2, False))
        add(
            "health_visual_odometry",
            FAILED,
            inputs,
            lambda: VisualOdometryCheck(p),
            vo_eval,
            sources,
        )

    if has("odometry"):
        odometry = get("odometry")
        sigma = odometry.GetOutputPort("sigma")
        diag = odometry.GetOutputPort("diagnostics")

        def ekf_eval(check, t, u):
            d = u["diagnostics"]
            return check.update(
                t, u["sigma"], float(d[_EKF_ACCEPTED]), float(d[_EKF_REJECTED]), float(d[_EKF_CHI2])
            )

        add(
            "health_ekf",
            FAILED,
            [("sigma", sigma.size(), False), ("diagnostics", diag.size(), False)],
            lambda: EkfCheck(p),
            ekf_eval,
            {"sigma": sigma, "diagnostics": diag},
        )

    # Divergence: always. The reference is the virtual slave's x_v or the scripted reference.
    sources = {"vehicle_state": vehicle_state}
    inputs = [("vehicle_state", 13, False)]
    reference_name = None
    for system, port, label in (
        ("virtual_slave", "x_v", "virtual slave"),
        ("reference", "x_desired", "scripted reference"),
    ):
        if has(system):
            sources["reference"] = get(system).GetOutputPort(port)
            inputs.append(("reference", 3, False))
            reference_name = label
            break
    others = {}
    for system, port, label in (
        ("odometry", "vehicle_state_estimate", "EKF estimate"),
        ("passivity_supervisor", "tank_energy", "tank energy"),
    ):
        if has(system):
            key = f"{system}.{port}"
            source = get(system).GetOutputPort(port)
            sources[key] = source
            inputs.append((key, source.size(), False))
            others[key] = label

    def divergence_eval(check, t, u):
        extra = {label: u[key] for key, label in others.items()}
        return check.update(t, u["vehicle_state"], u.get("reference"), extra)

    room = scenario.room.size_m
    add(
        "health_divergence",
        DIVERGED,
        inputs,
        lambda: DivergenceCheck(p, room, reference_name or "reference"),
        divergence_eval,
        sources,
    )
    return kinds
