"""The pipeline in a worker process: the same results as in this process, to the bit; its
errors and its exit reported in this process."""

import dataclasses
import os
import re
import signal

import numpy as np
import pytest

from hapticnav.common.errors import ConfigError, one_line
from hapticnav.common.worker import WorkerError
from hapticnav.perception.camera_model import CameraIntrinsics, look_at
from hapticnav.perception.occupancy import CubeState
from hapticnav.perception.params import PerceptionParams
from hapticnav.perception.pipeline import PerceptionPipeline
from hapticnav.perception.synthetic import random_logo, render_planes, wall_plane
from hapticnav.perception.worker import PipelineWorker

WALL_X_M = 2.5


@pytest.fixture(scope="module")
def frames():
    intrinsics = CameraIntrinsics.from_fov()
    wall = wall_plane(x_m=WALL_X_M, y_range_m=(-2.5, 2.5), z_range_m=(0.0, 2.5), seed=3)
    out = []
    for i in range(30):
        s = i / 29.0
        p_WC = np.array([0.2 * s, -0.4 + 0.8 * s, 1.2])
        X_WC = look_at(p_WC, [WALL_X_M, 0.5 * p_WC[1], 1.2])
        out.append((i / 30.0, render_planes([wall], intrinsics, X_WC)[0], X_WC))
    return intrinsics, out


def _counts_and_flags(diag):
    return {k: v for k, v in dataclasses.asdict(diag).items() if not k.startswith("ms_")}


def test_the_worker_gives_the_pipelines_results(frames):
    intrinsics, sequence = frames
    logo = random_logo(120, 160, seed=5)  # searched for, never seen
    local = PerceptionPipeline(intrinsics, PerceptionParams(), target_image=logo)
    worker = PipelineWorker(intrinsics, PerceptionParams(), target_image=logo)
    try:
        assert worker.pid != os.getpid()
        for t, gray, X_WC in sequence:
            expected = local.process(t, gray, X_WC)
            pending = worker.submit(t, gray, X_WC)
            diag, t_answered, ms_total, cpu_ms = pending.result()
            assert t_answered == t and ms_total > 0 and cpu_ms >= 0
            a, b = _counts_and_flags(expected), _counts_and_flags(diag)
            assert a.keys() == b.keys()
            for key in a:  # NaN (no baseline yet) equals NaN here
                assert a[key] == b[key] or (a[key] != a[key] and b[key] != b[key]), key
        assert local.map.counts()[CubeState.OBSTACLE] > 50  # the wall was mapped
        assert worker.map.version == local.map.version
        for state in (CubeState.OBSTACLE, CubeState.OCCUPIED):
            np.testing.assert_array_equal(worker.map.centers(state), local.map.centers(state))
        assert worker.target_estimate is None and local.target_estimate is None
        assert worker.n_target_rays == local.n_target_rays == 0
    finally:
        worker.close()


def test_an_error_in_the_worker_is_raised_here_with_its_traceback(frames):
    intrinsics, sequence = frames
    worker = PipelineWorker(intrinsics)
    try:
        t, gray, X_WC = sequence[0]
        with pytest.raises(
            WorkerError, match=r"(?s)perception worker failed.*ValueError.*t = 0\.5"
        ) as raised:
            worker.process(0.5, gray[:100], X_WC)  # the wrong image size
        # In one line (a run's metrics.json "error"), the cause is kept: the worker's exception.
        line = one_line(raised.value)
        assert "\n" not in line
        assert re.fullmatch(r"WorkerError: .*worker failed: ValueError: .*t = 0\.5.*", line), line
        assert worker.process(t, gray, X_WC).n_corners > 0  # it goes on with the next frame
    finally:
        worker.close()


def test_a_pipeline_that_cannot_be_built_fails_each_frame_with_the_cause(frames):
    intrinsics, sequence = frames
    worker = PipelineWorker(intrinsics, target_size_m=[1.0, -2.0])  # a negative size
    try:
        t, gray, X_WC = sequence[0]
        for _ in range(2):
            with pytest.raises(WorkerError, match=r"(?s)perception worker failed.*target_size_m"):
                worker.process(t, gray, X_WC)
    finally:
        worker.close()


def test_a_worker_that_dies_is_reported_with_its_exit_code(frames):
    intrinsics, sequence = frames
    worker = PipelineWorker(intrinsics)
    t, gray, X_WC = sequence[0]
    worker.process(t, gray, X_WC)
    os.kill(worker.pid, signal.SIGKILL)
    with pytest.raises(
        WorkerError, match=r"perception worker exited \(process \d+, exit code -9\)"
    ):
        worker.process(t, gray, X_WC)
    worker.close()
    with pytest.raises(WorkerError, match="closed"):
        worker.submit(t, gray, X_WC)


def test_wait_ready_says_when_the_pipeline_is_built_or_why_not(frames):
    intrinsics, sequence = frames
    worker = PipelineWorker(intrinsics)
    try:
        worker.wait_ready()
        worker.wait_ready()  # once ready, at once
        t, gray, X_WC = sequence[0]
        assert worker.process(t, gray, X_WC).n_corners > 0
    finally:
        worker.close()
    broken = PipelineWorker(intrinsics, target_size_m=[1.0, -2.0])
    try:
        with pytest.raises(WorkerError, match=r"(?s)perception worker failed.*target_size_m"):
            broken.wait_ready()
        t, gray, X_WC = sequence[0]
        for _ in range(2):  # every frame is answered with the same cause, in order
            with pytest.raises(WorkerError, match=r"(?s)perception worker failed.*target_size_m"):
                broken.process(t, gray, X_WC)
    finally:
        broken.close()


def test_the_worker_runs_opencv_on_the_threads_asked_for(frames):
    intrinsics, sequence = frames
    t, gray, X_WC = sequence[0]
    one = PipelineWorker(intrinsics)  # the default: one thread, the least CPU
    several = PipelineWorker(intrinsics, opencv_threads=3)
    try:
        assert one.opencv_threads() == 1
        assert several.opencv_threads() == 3
        one.process(t, gray, X_WC)  # a frame in flight is answered before the question
        assert one.opencv_threads() == 1
    finally:
        one.close()
        several.close()
    for bad in (0, 1.5, True):
        with pytest.raises(ConfigError, match=f"opencv_threads: got {bad!r}"):
            PipelineWorker(intrinsics, opencv_threads=bad)
