"""Recording in a run: pooled Meshcat servers, the CLI's --meshcat / --realtime / --no-record."""

import json
import subprocess
import sys

from hapticnav.simulation.run import run
from hapticnav.viz.meshcat_scene import ROOT
from hapticnav.viz.recording import embedded_commands


def test_runs_in_one_process_reuse_a_cleared_meshcat(tmp_path, make_scenario):
    first = run(
        make_scenario("duration_s=0.3", "map_source=ground_truth", "logging.plots=false"),
        out_dir=tmp_path / "first",
        progress=False,
    )
    second = run(
        make_scenario("duration_s=0.3", "reference_source=scripted", "logging.plots=false"),
        out_dir=tmp_path / "second",
        progress=False,
    )
    assert first.metrics["status"] == second.metrics["status"] == "completed"
    one = embedded_commands((tmp_path / "first" / "meshcat.html").read_text())
    two = embedded_commands((tmp_path / "second" / "meshcat.html").read_text())
    assert f"{ROOT}/map/0/OBSTACLE".encode() in one
    # The scripted run has no map and no forces: nothing of the first run leaked into its page.
    assert f"{ROOT}/map/".encode() not in two
    assert f"{ROOT}/forces/".encode() not in two
    assert f"{ROOT}/virtual_slave".encode() in two  # the ghost follows the scripted reference


def test_cli_meshcat_realtime_and_no_record(tmp_path):
    out = tmp_path / "run"
    command = [sys.executable, "-m", "hapticnav.cli", "simulate", "--quiet", "--no-record"]
    command += ["--meshcat", "--realtime", "--duration", "0.5", "--out", str(out)]
    command += ["--set", "map_source=ground_truth", "--set", "logging.plots=false"]
    proc = subprocess.run(command, capture_output=True, text=True, timeout=300, stdin=None)
    assert proc.returncode == 0, proc.stderr
    assert "meshcat: http://" in proc.stdout  # the live URL is printed
    assert not (out / "meshcat.html").exists()  # --no-record
    metrics = json.loads((out / "metrics.json").read_text())
    # Paced to real time: the simulated clock never runs ahead of the wall clock, counted from
    # the simulator's initialisation, which is a few ms before the run's timer starts (seen:
    # 0.483 s of wall time for 0.5 s). Unpaced, 0.5 s of this loop takes ~0.2-0.3 s.
    assert metrics["wall_time_s"] >= 0.5 - 0.05
    assert metrics["real_time_factor"] <= 1.12
