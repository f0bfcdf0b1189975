"""A :class:`~hapticnav.perception.pipeline.PerceptionPipeline` in a process of its own.

A pipeline on a background *thread* would hold the interpreter lock for its Python parts
(about 40 % of a frame), and a simulation's Python callbacks would wait for it (see
:mod:`hapticnav.common.worker`, which this builds on). :class:`PipelineWorker` runs the pipeline
in a child process and keeps, in the parent, what a consumer reads after each frame: the map,
the target estimate and its ray count.

Frames go in order, one in flight: :meth:`PipelineWorker.submit` sends ``(t, gray, X_WC,
pose_sigma)`` and
returns a :class:`PendingFrame`, whose :meth:`~PendingFrame.result` waits for the answer. The
child runs the same code on the same frames as a pipeline in the parent would, so the results
are the same to the bit. The map comes back when its ``version`` changed.

No Drake import: this module is pure Python.
"""

from __future__ import annotations

import time

import numpy as np

from hapticnav.common.errors import check_int
from hapticnav.common.worker import WorkerError, WorkerProcess, serve

__all__ = ["PendingFrame", "PipelineWorker", "WorkerError"]


class PendingFrame:
    """A frame sent to the worker; :meth:`result` waits for it (once)."""

    def __init__(self, worker: PipelineWorker, time_s: float):
        self._worker = worker
        self.time_s = time_s
        self._result = None

    def result(self):
        """``(diagnostics, t, wall ms, CPU ms)`` of the frame, timed in the worker (its CPU
        time counts all its threads); the worker's ``map``, ``target_estimate`` and
        ``n_target_rays`` are the frame's once this returns."""
        if self._result is None:
            self._result = self._worker._answer(self)
        return self._result


class PipelineWorker:
    """A perception pipeline in a child process, with the parent's view of its outputs.

    Args: those of :class:`~hapticnav.perception.pipeline.PerceptionPipeline`, and
    ``opencv_threads``: the child's OpenCV thread count (``cv2.setNumThreads``; None keeps
    OpenCV's default, one per core). The default 1 costs the least CPU, and in a simulation the
    worker shares the cores with the control loop and the render, where OpenCV's own threads
    would only contend with them (``benchmarks/bench_perception.py`` compares the two). The
    results are the same to the bit. The child starts here and builds its pipeline while the
    caller goes on; the first frame waits for it.

    Attributes (the last answered frame's; before any, an empty map):
        map: the pipeline's :class:`~hapticnav.perception.occupancy.OccupancyMap` (a
            read-only snapshot, once a frame changed it).
        target_estimate: (3,) or None; n_target_rays: int.
    """

    def __init__(self, intrinsics, params=None, target_image=None, target_size_m=None, *,
                 room_size_m=None, opencv_threads: int | None = 1):  # fmt: skip
        from hapticnav.perception.occupancy import OccupancyMap
        from hapticnav.perception.params import PerceptionParams

        if opencv_threads is not None:
            check_int("opencv_threads", opencv_threads, 1)

        params = params if params is not None else PerceptionParams()
        self.map = OccupancyMap(params.occupancy)
        self.target_estimate: np.ndarray | None = None
        self.n_target_rays = 0
        self._pending: PendingFrame | None = None
        self._process = WorkerProcess(
            "hapticnav.perception.worker",
            "the perception worker",
            (
                (intrinsics, params, target_image, target_size_m),
                {"room_size_m": room_size_m},
                opencv_threads,
            ),
        )

    @property
    def pid(self) -> int:
        """The worker process's id."""
        return self._process.pid

    def wait_ready(self) -> None:
        """Waits until the worker has built its pipeline (raises its error if it could not)."""
        self._process.wait_ready()

    def submit(self, time_s: float, gray: np.ndarray, X_WC, pose_sigma=None) -> PendingFrame:
        """Sends a frame (``pose_sigma`` as :meth:`PerceptionPipeline.process`'s); a frame
        still in flight is waited for first."""
        self.wait()
        self._process.send(("frame", float(time_s), np.ascontiguousarray(gray), X_WC, pose_sigma))
        self._pending = PendingFrame(self, float(time_s))
        return self._pending

    def wait(self):
        """The result of the frame in flight (None if there is none)."""
        return None if self._pending is None else self._pending.result()

    def process(self, time_s: float, gray: np.ndarray, X_WC, pose_sigma=None):
        """One frame, synchronously: its :class:`FrameDiagnostics`, as the pipeline's."""
        return self.submit(time_s, gray, X_WC, pose_sigma).result()[0]

    def opencv_threads(self) -> int:
        """The child's OpenCV thread count (``cv2.getNumThreads()`` there)."""
        self.wait()
        return self._process.request(("opencv_threads",))

    def close(self) -> None:
        """Ends the worker process."""
        self._process.close()

    def _answer(self, pending: PendingFrame):
        self._pending = None
        try:
            diag, ms_total, cpu_ms, new_map, estimate, n_rays = self._process.receive()
        except WorkerError as error:
            raise type(error)(f"{error} (on the frame of t = {pending.time_s:.6f} s)") from None
        if new_map is not None:
            self.map = new_map
        self.target_estimate, self.n_target_rays = estimate, n_rays
        return diag, pending.time_s, ms_total, cpu_ms


# -- the child ------------------------------------------------------------------------------


def _make(init):
    import cv2

    from hapticnav.perception.pipeline import PerceptionPipeline

    args, kwargs, opencv_threads = init
    if opencv_threads is not None:
        cv2.setNumThreads(opencv_threads)
    pipeline = PerceptionPipeline(*args, **kwargs)
    return {"pipeline": pipeline, "sent_version": pipeline.map.version}


def _handle(state, message):
    if message[0] == "opencv_threads":
        import cv2

        return cv2.getNumThreads()
    _, t, gray, X_WC, pose_sigma = message
    pipeline = state["pipeline"]
    start, start_cpu = time.perf_counter(), time.process_time()
    diag = pipeline.process(t, gray, X_WC, pose_sigma)
    ms_total = 1e3 * (time.perf_counter() - start)
    cpu_ms = 1e3 * (time.process_time() - start_cpu)
    new_map = None
    if pipeline.map.version != state["sent_version"]:
        new_map, state["sent_version"] = pipeline.map.snapshot(), pipeline.map.version
    return diag, ms_total, cpu_ms, new_map, pipeline.target_estimate, pipeline.n_target_rays


if __name__ == "__main__":
    serve(_make, _handle, lambda state: state["pipeline"].close())
