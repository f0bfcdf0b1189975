"""How far the target is identified, at the paper's camera and at smaller ones.

Renders the default room with the scenario's camera (the gl engine, rendering in this process's
thread) from points straight in front of the target at 1.2 m height, 2-7 m away, at each
``--sizes`` resolution (the field of view unchanged), and runs the scenario's target detector
(its defaults) on each image. Prints, per resolution and distance, whether the target was
identified and with how many homography inliers (the threshold beside it). A camera with half
the pixels across sees the target as if twice as far: the identification range shrinks with the
resolution, whatever the rest of the pipeline costs.

    python benchmarks/bench_target_range.py [--sizes 752x480 376x240] [--distances 2 3 4 5 6 7]
        [--write-docs]

``--write-docs`` puts the table in this benchmark's section of docs/benchmarks.md.
"""

from __future__ import annotations

import argparse

import _report
import cv2
import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

from hapticnav.config.scenario import load_scenario
from hapticnav.diagram.builder import build_diagram
from hapticnav.diagram.perception import target_gray_image
from hapticnav.perception.target_detector import TargetDetector


def identification(width: int, height: int, distances: list[float]) -> list[tuple]:
    scenario = load_scenario(
        overrides=[
            f"camera.width_px={width}",
            f"camera.height_px={height}",
            "logging.plots=false",
            "viewer.record=false",
            # The render in this thread (the same engine), so that the RgbdSensor is reached
            # directly: the scenario's worker-process camera has no such subsystem.
            "camera.render_delay_s=0",
            "camera.perception_delay_s=0",
        ]
    )
    built = build_diagram(scenario)
    context = built.diagram.CreateDefaultContext()
    plant = built.quadrotor.plant
    plant_context = plant.GetMyContextFromRoot(context)
    body = plant.GetBodyByName("base_link")
    sensor = built.perception.camera.GetSubsystemByName("rgbd_sensor")
    sensor_context = sensor.GetMyContextFromRoot(context)
    detector = TargetDetector(target_gray_image(scenario), scenario.perception.target)
    target = np.asarray(scenario.target.position_m, float)
    rows = []
    for distance in distances:
        p = target - np.array([distance, 0.0, 0.0])
        p[2] = 1.2
        plant.SetFreeBodyPose(plant_context, body, RigidTransform(RollPitchYaw(0, 0, 0), p))
        rgba = sensor.GetOutputPort("color_image").Eval(sensor_context).data
        result = detector.detect(cv2.cvtColor(rgba, cv2.COLOR_RGBA2GRAY))
        inliers = getattr(result, "inliers", None) if result is not None else None
        rows.append((distance, result is not None, inliers, detector.threshold))
    return rows


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", nargs="+", default=["752x480", "376x240"])
    parser.add_argument("--distances", nargs="+", type=float, default=[2, 3, 4, 5, 6, 7])
    args, report = _report.parse(parser, __file__, argv)
    table = report.table([("camera", 9), "distance m", "identified", ("inliers", 8), "threshold"])
    for size in args.sizes:
        width, height = (int(v) for v in size.lower().split("x"))
        for distance, found, inliers, threshold in identification(width, height, args.distances):
            shown = "-" if inliers is None else str(inliers)
            table.add(size, f"{distance:.1f}", "yes" if found else "no", shown, threshold)
    report.finish()


if __name__ == "__main__":
    main()
