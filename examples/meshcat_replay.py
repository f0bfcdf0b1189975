"""Open a run's Meshcat recording: serve its standalone page, or replay its logs in a live Meshcat.

Every ``hapticnav simulate`` writes ``meshcat.html`` in its run folder: Drake's Meshcat viewer
with the whole recording inlined (the room, the vehicle, the map, the virtual slave, the forces,
the camera frustum and the trajectories, animated with play / pause / time controls). It opens
offline in any browser — double-click it — or over HTTP::

    python examples/meshcat_replay.py RUN_DIR                # serve RUN_DIR/meshcat.html
    python examples/meshcat_replay.py RUN_DIR --replay-logs  # rebuild the motion from logs.npz
    python examples/meshcat_replay.py RUN_DIR --screenshot shot.png   # headless Chromium

``--replay-logs`` needs no saved page: it draws the vehicle (a box) and the virtual slave from the
run's ``logs.npz`` in a fresh live Meshcat, as a recording you can scrub.
"""

import argparse
import functools
import http.server
import threading
import time
from pathlib import Path

import numpy as np

from hapticnav.viz.recording import HTML_NAME


def serve(run_dir: Path, *, port: int = 0, seconds: float | None = None):
    """Serves ``run_dir`` over HTTP on localhost; returns ``(url, server)`` (the server runs in
    a thread; it stops after ``seconds`` when given, else call ``server.shutdown()``)."""
    page = Path(run_dir) / HTML_NAME
    if not page.is_file():
        raise FileNotFoundError(f"{page}: no recording (run hapticnav simulate first)")
    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(run_dir))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", port), handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    if seconds is not None:
        threading.Timer(seconds, server.shutdown).start()
    url = f"http://127.0.0.1:{server.server_address[1]}/{HTML_NAME}"
    return url, server


def replay_logs(run_dir: Path, meshcat=None, *, rate_hz: float = 20.0):
    """Draws the vehicle and the virtual slave of ``run_dir/logs.npz`` in ``meshcat`` (a new
    one by default) as a published recording; returns the Meshcat and the number of frames."""
    from pydrake.common.eigen_geometry import Quaternion
    from pydrake.geometry import Box, Meshcat, Rgba
    from pydrake.math import RigidTransform

    meshcat = meshcat if meshcat is not None else Meshcat()
    with np.load(Path(run_dir) / "logs.npz") as logs:
        t, state = logs["plant.vehicle_state.time"], logs["plant.vehicle_state"]
        slave = logs["virtual_slave.x_v"] if "virtual_slave.x_v" in logs else None
    meshcat.SetObject("/replay/vehicle", Box(0.5, 0.5, 0.2), Rgba(0.2, 0.3, 0.9, 1.0))
    if slave is not None:
        meshcat.SetObject("/replay/virtual_slave", Box(0.5, 0.5, 0.2), Rgba(0.95, 0.4, 0.85, 0.35))
    meshcat.SetLine("/replay/trajectory", np.ascontiguousarray(state[:, 4:7].T), 2.0)
    meshcat.StartRecording(frames_per_second=rate_hz)
    frames = 0
    for k in np.unique(np.searchsorted(t, np.arange(t[0], t[-1], 1.0 / rate_hz))):
        q = state[k, :4] / np.linalg.norm(state[k, :4])
        meshcat.SetTransform(
            "/replay/vehicle", RigidTransform(Quaternion(q), state[k, 4:7]), float(t[k])
        )
        if slave is not None:
            meshcat.SetTransform("/replay/virtual_slave", RigidTransform(slave[k]), float(t[k]))
        frames += 1
    meshcat.StopRecording()
    meshcat.PublishRecording()
    return meshcat, frames


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path, help="a run folder (with meshcat.html, logs.npz)")
    parser.add_argument("--port", type=int, default=0, help="HTTP port (default: any free)")
    parser.add_argument("--seconds", type=float, help="stop after this long (default: Ctrl-C)")
    parser.add_argument("--replay-logs", action="store_true", help="replay logs.npz instead")
    parser.add_argument("--screenshot", type=Path, help="write a headless-Chromium PNG and exit")
    args = parser.parse_args(argv)

    if args.screenshot is not None:
        from hapticnav.viz.browser import screenshot

        print(f"wrote {screenshot(args.run_dir / HTML_NAME, args.screenshot)}")
        return args.screenshot
    if args.replay_logs:
        meshcat, frames = replay_logs(args.run_dir)
        print(f"replaying {frames} frames at {meshcat.web_url()}")
    else:
        url, server = serve(args.run_dir, port=args.port, seconds=args.seconds)
        print(f"serving {url}")
    try:
        deadline = time.monotonic() + (args.seconds if args.seconds is not None else 1e9)
        while time.monotonic() < deadline:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    return None


if __name__ == "__main__":
    main()
