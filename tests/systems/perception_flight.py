"""Short scripted flights with the camera and the perception block (shared by the tests).

The vehicle (plant + low-level controller) follows a minimum-jerk straight line between two
points at constant yaw; the camera renders at 30 Hz and ``perception`` runs on the images
with ground-truth poses (the plant's state).
"""

from dataclasses import dataclass

import cv2
import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from hapticnav.perception.camera_model import CameraParams
from hapticnav.perception.params import PerceptionParams
from hapticnav.systems.camera import AddVehicleCamera
from hapticnav.systems.low_level import LowLevelController
from hapticnav.systems.perception import Perception
from hapticnav.systems.quadrotor import AddQuadrotorPlant
from hapticnav.systems.reference import ScriptedReference


class MinimumJerkLine:
    """``p(t)`` from ``start`` to ``end`` in ``duration_s`` (minimum jerk), then held."""

    def __init__(self, start, end, duration_s: float):
        self.start = np.asarray(start, dtype=float)
        self.delta = np.asarray(end, dtype=float) - self.start
        self.T = float(duration_s)

    def evaluate(self, t: float):
        s = min(max(t / self.T, 0.0), 1.0)
        inside = 0.0 < t < self.T
        pos = 10 * s**3 - 15 * s**4 + 6 * s**5
        vel = (30 * s**2 - 60 * s**3 + 30 * s**4) / self.T if inside else 0.0
        acc = (60 * s - 180 * s**2 + 120 * s**3) / self.T**2 if inside else 0.0
        return self.start + pos * self.delta, vel * self.delta, acc * self.delta


@dataclass
class Flight:
    diagram: object
    simulator: Simulator
    quad: object
    camera: object
    perception: Perception
    intrinsics: object
    state_log: object
    diagnostics_log: object

    @property
    def context(self):
        return self.simulator.get_context()

    def pipeline(self):
        return self.perception.pipeline(self.perception.GetMyContextFromRoot(self.context))

    def output(self, name):
        return self.perception.GetOutputPort(name).Eval(
            self.perception.GetMyContextFromRoot(self.context)
        )

    def render_gray(self, X_WB) -> np.ndarray:
        """Re-render the camera (in the flight's own context) with the vehicle at ``X_WB``."""
        plant_context = self.quad.plant.GetMyMutableContextFromRoot(self.context)
        self.quad.plant.SetFreeBodyPose(plant_context, self.quad.body, X_WB)
        sensor = self.camera.GetSubsystemByName("rgbd_sensor")
        image = sensor.color_image_output_port().Eval(sensor.GetMyContextFromRoot(self.context))
        return cv2.cvtColor(image.data, cv2.COLOR_RGBA2GRAY)


def fly(
    scenario,
    start,
    end,
    duration_s,
    *,
    hold_s=0.0,
    params=None,
    target_image=None,
    camera_params=None,
    publish_delay_s=0.0,
):
    """Build and run the flight from ``start`` to ``end`` (scenario's initial position must be
    ``start``); returns a :class:`Flight` after ``duration_s + hold_s`` simulated seconds.
    ``camera_params``: the camera (default ``CameraParams()``: synchronous, gl);
    ``publish_delay_s``: the perception's (> 0: in its worker process)."""
    builder = DiagramBuilder()
    quad = AddQuadrotorPlant(builder, scenario)
    plant = quad.plant
    vehicle_state = plant.get_state_output_port(quad.model_instance)
    controller = builder.AddSystem(
        LowLevelController(params=scenario.low_level_controller, vehicle=quad.vehicle)
    )
    builder.Connect(vehicle_state, controller.GetInputPort("vehicle_state"))
    builder.Connect(
        controller.GetOutputPort("rotor_thrusts"), quad.rotor_saturation.get_input_port()
    )
    reference = builder.AddSystem(
        ScriptedReference(
            path=MinimumJerkLine(start, end, duration_s),
            rate_hz=scenario.low_level_controller.rate_hz,
        )
    )
    for port in ("x_desired", "v_desired", "a_desired"):
        builder.Connect(reference.GetOutputPort(port), controller.GetInputPort(port))
    camera_params = camera_params or CameraParams()
    camera, intrinsics, X_BC = AddVehicleCamera(builder, quad, camera_params)
    perception = builder.AddSystem(
        Perception(
            intrinsics=intrinsics,
            X_BC=X_BC,
            params=params or PerceptionParams(),
            rate_hz=camera_params.rate_hz,
            target_image=target_image,
            publish_delay_s=publish_delay_s,
        )
    )
    builder.Connect(camera.GetOutputPort("color_image"), perception.GetInputPort("color_image"))
    builder.Connect(vehicle_state, perception.GetInputPort("vehicle_state"))
    state_log = LogVectorOutput(vehicle_state, builder, publish_period=1e-3)
    diagnostics_log = LogVectorOutput(
        perception.GetOutputPort("diagnostics"), builder, publish_period=1.0 / 30.0
    )
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.Initialize()
    simulator.AdvanceTo(duration_s + hold_s)
    return Flight(
        diagram, simulator, quad, camera, perception, intrinsics, state_log, diagnostics_log
    )


def target_gray(scenario) -> np.ndarray:
    """The scenario's target image as uint8 gray."""
    image = cv2.imread(str(scenario.path(scenario.target.image)), cv2.IMREAD_GRAYSCALE)
    assert image is not None
    return image
