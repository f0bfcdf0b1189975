"""Prep step of ``perception_on_images.py``: render two posed views of the default room.

Renders, with the simulation's camera (``hapticnav.systems.camera.AddVehicleCamera``: 752 x 480 px,
71 x 49 deg), two grayscale views of the textured box obstacle 2 m away from camera positions
18 cm apart, and writes ``examples/data/view_1.png``, ``view_2.png`` and ``poses.json`` (the
3x3 intrinsic matrix and the two 4x4 world-from-camera poses, Drake camera convention: x
right, y down, z forward). Run from the repository root::

    python examples/make_perception_example_data.py
"""

import json
import math
from pathlib import Path

import cv2
import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.framework import DiagramBuilder

from hapticnav.config.scenario import load_scenario
from hapticnav.perception.camera_model import CameraParams
from hapticnav.systems.camera import AddVehicleCamera
from hapticnav.systems.quadrotor import AddQuadrotorPlant

OUT = Path(__file__).resolve().parent / "data"
# Vehicle poses (position m, yaw deg): 2 m in front of the box's -x face, 18 cm apart in y.
VIEWS = [([-2.55, -1.65, 1.1], 0.0), ([-2.55, -1.47, 1.1], 2.0)]


def main():
    scenario = load_scenario()
    builder = DiagramBuilder()
    quad = AddQuadrotorPlant(builder, scenario)
    camera, intrinsics, X_BC = AddVehicleCamera(builder, quad, CameraParams())
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = quad.plant.GetMyMutableContextFromRoot(context)
    sensor = camera.GetSubsystemByName("rgbd_sensor")
    OUT.mkdir(parents=True, exist_ok=True)
    poses = {"K": intrinsics.K.tolist(), "width": intrinsics.width, "height": intrinsics.height}
    for i, (p_WB, yaw_deg) in enumerate(VIEWS, start=1):
        X_WB = RigidTransform(RollPitchYaw(0.0, 0.0, math.radians(yaw_deg)), p_WB)
        quad.plant.SetFreeBodyPose(plant_context, quad.body, X_WB)
        rgba = sensor.color_image_output_port().Eval(sensor.GetMyContextFromRoot(context)).data
        gray = cv2.cvtColor(rgba, cv2.COLOR_RGBA2GRAY)
        cv2.imwrite(str(OUT / f"view_{i}.png"), gray, [cv2.IMWRITE_PNG_COMPRESSION, 9])
        poses[f"X_WC{i}"] = np.round((X_WB @ X_BC).GetAsMatrix4(), 12).tolist()
    (OUT / "poses.json").write_text(json.dumps(poses, indent=1) + "\n")
    print(f"wrote {OUT}/view_1.png, view_2.png, poses.json")


if __name__ == "__main__":
    main()
