"""The camera's render in a process of its own: a scene description and :class:`RenderWorker`.

A render on a background *thread* of the simulation's process still holds the interpreter lock
for moderngl's calls (the draw calls, the clears), and the simulation's Python callbacks wait
for it (see :mod:`hapticnav.common.worker`, which this builds on). :class:`RenderWorker` draws in
a child process with a GL context of its own, into shared memory the parent reads.

:class:`SceneDescription` is what the child needs to draw what the scene's
:class:`~hapticnav.render.engine.GlRenderEngine` draws: the renderer's settings and, per
geometry, its shape, texture file, diffuse colour, label and pose (plain data, no Drake).
:func:`draw_items` turns it into :class:`~hapticnav.render.gl.DrawItem`\\ s of a
:class:`~hapticnav.render.gl.GlRenderer`; the engine builds its own items with it too, so both
draw the same scene to the bit.

One frame in flight: :meth:`RenderWorker.submit` sends the camera pose and the poses of the
moving geometries; :meth:`RenderWorker.wait` waits for the child and copies the image out of
the shared memory.

No Drake import: this module is pure Python.
"""

from __future__ import annotations

import mmap
import os
from dataclasses import dataclass

import numpy as np

from hapticnav.common.worker import WorkerError, WorkerProcess, serve
from hapticnav.render.gl import DirectionalLight, DrawItem, GlRenderer, PinholeView
from hapticnav.render.meshes import box_mesh, cylinder_mesh

__all__ = ["RenderWorker", "SceneDescription", "SceneItem", "WorkerError", "draw_items"]


@dataclass(frozen=True)
class SceneItem:
    """One geometry to draw.

    - ``key``: its identity (the engine uses the integer value of its ``GeometryId``).
    - ``shape``: ``("box", width, depth, height)`` or ``("cylinder", radius, length)``, m.
    - ``texture_path``: the ``phong/diffuse_map`` image file, or None (white).
    - ``diffuse``: RGBA in [0, 1], opaque; ``label``: its render label.
    - ``X_WG``: (4, 4) its pose when described; ``dynamic``: whether it moves (its pose is
      then sent with each frame).
    """

    key: int
    shape: tuple
    texture_path: str | None
    diffuse: tuple
    label: float
    X_WG: np.ndarray
    dynamic: bool


@dataclass(frozen=True)
class SceneDescription:
    """The renderer's settings (see :class:`~hapticnav.render.gl.GlRenderer`) and its items."""

    lights: tuple[DirectionalLight, ...]
    clear_rgb: tuple
    empty_label: float
    antialiasing: bool
    mipmaps: bool
    items: tuple[SceneItem, ...] = ()

    def renderer(self) -> GlRenderer:
        """A renderer with these settings (its GL context current in the calling thread)."""
        return GlRenderer(
            lights=list(self.lights),
            clear_rgb=self.clear_rgb,
            empty_label=self.empty_label,
            antialiasing=self.antialiasing,
            mipmaps=self.mipmaps,
        )


def shape_mesh(shape: tuple):
    """The :class:`~hapticnav.render.meshes.TriangleMesh` of a :class:`SceneItem` shape."""
    kind, *size = shape
    if kind == "box":
        return box_mesh(*size)
    if kind == "cylinder":
        return cylinder_mesh(*size)
    raise ValueError(f"shape: got {kind!r}; allowed: 'box', 'cylinder'")


def draw_item(renderer: GlRenderer, item: SceneItem) -> DrawItem:
    """``item`` as a :class:`DrawItem` of ``renderer`` (meshes and textures built once)."""
    mesh = renderer.mesh(item.shape, lambda: shape_mesh(item.shape))
    texture = renderer.texture(item.texture_path)
    drawn = DrawItem(mesh, texture, np.asarray(item.diffuse, dtype=np.float32), item.label)
    drawn.set_pose(item.X_WG)
    return drawn


def draw_items(renderer: GlRenderer, scene: SceneDescription) -> dict:
    """``{key: DrawItem}`` of every item of ``scene``, in its order."""
    return {item.key: draw_item(renderer, item) for item in scene.items}


class RenderWorker:
    """Renders ``scene`` through ``view`` in a child process (see the module).

    Args:
        scene: what to draw.
        view: the camera's intrinsics and clipping.
        depth_range: ``(min m, max m)`` to render a depth image too, or None.
    """

    def __init__(self, scene: SceneDescription, view: PinholeView, depth_range=None):
        self.dynamic_keys = [item.key for item in scene.items if item.dynamic]
        h, w = view.height, view.width
        color_bytes = h * w * 4
        depth_bytes = h * w * 4 if depth_range is not None else 0
        fd = os.memfd_create("hapticnav-camera")
        try:
            os.ftruncate(fd, color_bytes + depth_bytes)
            self._memory = mmap.mmap(fd, color_bytes + depth_bytes)
            self._process = WorkerProcess(
                "hapticnav.render.worker",
                "the camera's render worker",
                (scene, view, depth_range, fd),
                pass_fds=(fd,),
            )
        finally:
            os.close(fd)  # the mapping and the child keep the memory
        #: The last image (shared with the child: read it between :meth:`wait` and the next
        #: :meth:`submit`).
        self.color = np.ndarray((h, w, 4), np.uint8, self._memory, 0)
        self.depth = (
            np.ndarray((h, w, 1), np.float32, self._memory, color_bytes) if depth_bytes else None
        )
        self._pending = False

    @property
    def pid(self) -> int:
        """The worker process's id."""
        return self._process.pid

    def wait_ready(self) -> None:
        """Waits until the worker has built its renderer (raises its error if it could not)."""
        self._process.wait_ready()

    def submit(self, X_WC: np.ndarray, poses=()) -> None:
        """Starts a frame from camera pose ``X_WC`` (4x4) with ``poses``, ``(key, X_WG 4x4)``
        of the moving items; a frame still in flight is waited for first."""
        self.wait()
        self._process.send((np.asarray(X_WC, dtype=float), list(poses)))
        self._pending = True

    def wait(self) -> bool:
        """Waits for the frame in flight; True if there was one (:attr:`color` and
        :attr:`depth` then hold its images)."""
        if not self._pending:
            return False
        self._pending = False
        self._process.receive()
        return True

    def close(self) -> None:
        """Ends the worker process."""
        self._process.close()


# -- the child ------------------------------------------------------------------------------


def _make(init):
    scene, view, depth_range, fd = init
    size = os.fstat(fd).st_size
    memory = mmap.mmap(fd, size)
    os.close(fd)
    h, w = view.height, view.width
    renderer = scene.renderer()
    return {
        "renderer": renderer,
        "items": draw_items(renderer, scene),
        "view": view,
        "depth_range": depth_range,
        "color": np.ndarray((h, w, 4), np.uint8, memory, 0),
        "depth": None
        if depth_range is None
        else np.ndarray((h, w, 1), np.float32, memory, h * w * 4),
    }


def _handle(state, message):
    X_WC, poses = message
    items = state["items"]
    for key, X_WG in poses:
        items[key].set_pose(X_WG)
    renderer, view = state["renderer"], state["view"]
    renderer.render_color(items.values(), view, X_WC, state["color"])
    if state["depth"] is not None:
        renderer.render_depth(items.values(), view, X_WC, *state["depth_range"], state["depth"])


def _close(state):
    state["renderer"].release()


if __name__ == "__main__":
    serve(_make, _handle, _close)
