"""Every script in examples/ runs (on a short duration) and does what its docstring says."""

import json
import runpy
import sys
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from pydrake.geometry import Meshcat

from hapticnav.viz.browser import read_rgb

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def run_example(name: str, *argv: str) -> dict:
    """Runs ``examples/<name>`` as ``__main__`` with ``argv``; returns its module globals."""
    saved = sys.argv
    sys.argv = [str(EXAMPLES / name), *argv]
    try:
        return runpy.run_path(str(EXAMPLES / name), run_name="__main__")
    finally:
        sys.argv = saved


def load_example(name: str) -> dict:
    """The module globals of ``examples/<name>`` without running its main."""
    return runpy.run_path(str(EXAMPLES / name), run_name="example")


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper_experiment")
    run_example("paper_experiment.py", "--duration", "1.0", "--out", str(out))
    return out


def test_paper_experiment_writes_logs_metrics_figures_and_recording(paper_run):
    metrics = json.loads((paper_run / "metrics.json").read_text())
    assert metrics["duration_s"] == pytest.approx(1.0)
    assert metrics["collisions"] == 0
    with np.load(paper_run / "logs.npz") as logs:
        assert logs["plant.vehicle_state.time"][-1] == pytest.approx(1.0)
        # Take-off has begun (the schedule's first segment starts at 0.5 s).
        assert logs["virtual_slave.x_v"][-1, 2] > logs["virtual_slave.x_v"][0, 2]
    for name in ("trajectory.png", "teleop_x.png", "forcefield.png"):
        assert read_rgb(paper_run / name).std() > 10.0, name
    assert (paper_run / "meshcat.html").stat().st_size > 2_000_000


def test_swap_controller_flies_the_loop_with_the_users_controller(tmp_path):
    module = run_example(
        "swap_controller.py",
        "--duration",
        "5.0",
        "--out",
        str(tmp_path),
        "--set",
        "map_source=ground_truth",
    )
    result = json.loads((tmp_path / "result.json").read_text())
    assert result["controller"] == "NearHoverController"
    # Take-off (0.5-4 s) at 0.25 m/s: the vehicle climbed with its virtual slave, tracking it
    # within centimetres, yaw held.
    assert result["final_virtual_slave_altitude_m"] > 0.8
    assert result["final_altitude_m"] == pytest.approx(
        result["final_virtual_slave_altitude_m"], abs=0.05
    )
    assert result["tracking_max_m"] < 0.05
    assert result["max_abs_yaw_deg"] < 2.0
    assert result["min_clearance_m"] > 0.0
    assert module["NearHoverController"].__doc__


def test_meshcat_replay_serves_the_saved_page(paper_run):
    replay = load_example("meshcat_replay.py")
    url, server = replay["serve"](paper_run)
    try:
        served = urllib.request.urlopen(url, timeout=30).read()
    finally:
        server.shutdown()
    assert served == (paper_run / "meshcat.html").read_bytes()
    with pytest.raises(FileNotFoundError, match="no recording"):
        replay["serve"](paper_run / "nowhere")


def test_meshcat_replay_rebuilds_the_motion_from_the_logs(paper_run):
    replay = load_example("meshcat_replay.py")
    meshcat, frames = replay["replay_logs"](paper_run, Meshcat(), rate_hz=20.0)
    assert frames == pytest.approx(20, abs=1)  # 1 s at 20 frames per second
    assert meshcat.HasPath("/replay/vehicle") and meshcat.HasPath("/replay/virtual_slave")


def test_perception_on_images_maps_the_two_views(tmp_path, capsys):
    plot = tmp_path / "map.png"
    run_example("perception_on_images.py", "--plot", str(plot))
    printed = capsys.readouterr().out
    assert "map cubes by state" in printed
    assert read_rgb(plot).std() > 10.0
