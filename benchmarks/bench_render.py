"""Benchmark of the camera's render cost per frame (headless RenderEngineVtk, Mesa on the CPU).

Renders the default room from a moving vehicle pose (so nothing is cached) and prints the
median and 95th percentile (ms) per frame for 752 x 480 and 376 x 240, colour only and colour
+ depth (both outputs of the continuous RgbdSensor evaluated per frame, as the camera's holds
do). Also the process CPU time per frame (all threads: Mesa renders on every core) and the
bound it puts on the real-time factor of a 30 Hz camera: cores / (30 x CPU s per frame), the
rate at which this machine could render even with nothing else to do.
Run: python benchmarks/bench_render.py [--frames N]. The machine is shared: +-30 %.
"""

import argparse
import os
import time

import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.framework import DiagramBuilder

from hapticnav.config.scenario import load_scenario
from hapticnav.perception.camera_model import CameraParams
from hapticnav.systems.camera import AddCamera
from hapticnav.systems.quadrotor import AddQuadrotorPlant


def _bench(width, height, depth, frames):
    scenario = load_scenario()
    builder = DiagramBuilder()
    quad = AddQuadrotorPlant(builder, scenario)
    frame = quad.plant.GetFrameByName("camera_optical", quad.model_instance)
    params = CameraParams(width_px=width, height_px=height, depth=depth)
    camera, _ = AddCamera(
        builder,
        plant=quad.plant,
        scene_graph=quad.scene_graph,
        body=quad.body,
        X_BC=frame.GetFixedPoseInBodyFrame(),
        params=params,
    )
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = quad.plant.GetMyMutableContextFromRoot(context)
    sensor = camera.GetSubsystemByName("rgbd_sensor")
    sensor_context = sensor.GetMyContextFromRoot(context)
    samples, cpu = [], []
    for i in range(frames + 3):
        # Along the box obstacle at 1.2 m, 1 cm per frame.
        quad.plant.SetFreeBodyPose(
            plant_context, quad.body, RigidTransform([-1.6, -2.3 + 0.01 * i, 1.0])
        )
        start, start_cpu = time.perf_counter(), time.process_time()
        sensor.color_image_output_port().Eval(sensor_context)
        if depth:
            sensor.depth_image_32F_output_port().Eval(sensor_context)
        if i >= 3:  # the first renders load textures
            samples.append(1e3 * (time.perf_counter() - start))
            cpu.append(1e3 * (time.process_time() - start_cpu))
    return float(np.median(samples)), float(np.percentile(samples, 95)), float(np.median(cpu))


def main(argv=None):
    parser = argparse.ArgumentParser(description="camera render cost per frame")
    parser.add_argument("--frames", type=int, default=40)
    args = parser.parse_args(argv)
    cores = os.cpu_count() or 1
    print(
        f"{'image':>10} {'output':>14} {'median ms':>10} {'p95 ms':>8} {'cpu ms':>7} "
        f"{'wall s/sim s @30Hz':>19} {'cpu s/sim s @30Hz':>18} {'RTF bound':>10}"
    )
    for width, height in ((752, 480), (376, 240)):
        for depth in (False, True):
            median, p95, cpu = _bench(width, height, depth, args.frames)
            label = "colour+depth" if depth else "colour"
            # With every core rendering, no schedule runs faster than cpu / cores.
            bound = cores / (30 * cpu / 1e3)
            print(
                f"{width:>4} x {height:<3} {label:>14} {median:>10.1f} {p95:>8.1f} {cpu:>7.1f} "
                f"{30 * median / 1e3:>19.2f} {30 * cpu / 1e3:>18.2f} {bound:>10.2f}"
            )


if __name__ == "__main__":
    main()
