"""A run's Meshcat: created when the run is recorded or served live, saved as ``meshcat.html``.

:class:`RunViewer` is what :func:`hapticnav.simulation.run.run` uses: it owns (or borrows) the
``Meshcat``, starts the recording before the simulator is initialised and, after the
simulation, publishes it (a live browser gets the animation with its play controls) and writes
the standalone page ``Meshcat.StaticHtml()`` — the viewer's JavaScript inlined, ~2.3 MB plus the
recording, opened offline with any browser.
"""

from __future__ import annotations

import base64
import re
import threading
import time
from pathlib import Path

from pydrake.geometry import Meshcat

#: File name of the saved recording in a run folder.
HTML_NAME = "meshcat.html"
#: Root of the scene's own paths (``hapticnav.viz.meshcat_scene.ROOT``).
SCENE_ROOT = "/hapticnav"


def new_meshcat():
    """A ``Meshcat`` server on localhost (first free port from 7000)."""
    return Meshcat()


# Meshcat servers of finished runs, reused: a Meshcat is not freed while pydrake holds it, and
# a process can open only ports 7000-7099, so a test session or a sweep of hundreds of runs
# would run out. One server per concurrently recorded run at most.
_IDLE: list = []
_LOCK = threading.Lock()


def _clear(meshcat) -> None:
    meshcat.DeleteRecording()
    meshcat.Delete()  # /drake (Drake's visualizers)
    meshcat.Delete(SCENE_ROOT)


def acquire_meshcat():
    """An idle pooled ``Meshcat`` (cleared), or a new one."""
    with _LOCK:
        meshcat = _IDLE.pop() if _IDLE else None
    if meshcat is None:
        return new_meshcat()
    _clear(meshcat)
    return meshcat


def release_meshcat(meshcat) -> None:
    """Returns a ``Meshcat`` from :func:`acquire_meshcat` to the pool (cleared)."""
    _clear(meshcat)
    with _LOCK:
        _IDLE.append(meshcat)


class RunViewer:
    """The Meshcat of one run.

    Args:
        params: the scenario's ``viewer`` section (``record``, ``rate_hz``).
        meshcat: a ``Meshcat`` to draw in live (``hapticnav simulate --meshcat``); None: a
            pooled one (:func:`acquire_meshcat`) only when ``params.record``, returned to the
            pool by :meth:`save`.

    Attributes:
        meshcat: the ``Meshcat`` in use, or None (nothing drawn, nothing saved).
        seconds: wall time spent publishing and writing the recording, s.
    """

    def __init__(self, params, *, meshcat=None):
        self.params = params
        self.live = meshcat is not None
        self.record = bool(params.record)
        self._pooled = meshcat is None and self.record
        self.meshcat = meshcat if not self._pooled else acquire_meshcat()
        self.seconds = 0.0

    def start(self) -> None:
        """Starts the recording (call before ``Simulator.Initialize``)."""
        if self.meshcat is not None and self.record:
            # Without a live browser nothing needs to be sent while recording.
            self.meshcat.StartRecording(
                frames_per_second=self.params.rate_hz,
                set_visualizations_while_recording=self.live,
            )

    def save(self, out_dir: str | Path) -> Path | None:
        """Stops and publishes the recording, writes ``out_dir/meshcat.html``; returns its path
        (None when not recording)."""
        if self.meshcat is None or not self.record:
            return None
        start = time.perf_counter()
        self.meshcat.StopRecording()
        self.meshcat.PublishRecording()
        path = Path(out_dir) / HTML_NAME
        path.write_text(self.meshcat.StaticHtml())
        self.seconds = time.perf_counter() - start
        if self._pooled:  # the page is written: the server can serve the next run
            release_meshcat(self.meshcat)
            self.meshcat, self._pooled = None, False
        return path


def embedded_commands(html: str) -> bytes:
    """The Meshcat commands a saved page replays (its base64 ``data:`` payloads, decoded and
    concatenated; msgpack, so object paths appear as plain bytes). Used to check a page holds
    the scene without a browser."""
    payloads = re.findall(
        r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]*)"\)', html
    )
    return b"".join(base64.b64decode(p) for p in payloads)
