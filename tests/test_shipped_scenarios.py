"""Every shipped scenario end to end, cut short: the run completes with every health monitor
on (so its camera's images were never empty, black, frozen or late), the perception finds
corners in them and, in the visual-odometry flight, the VO initialises. The camera exactly as
the scenario has it (synchronous or worker-process render, the same resolution: a background
render's blind frames can show at full resolution, in some processes and not in others); a
few seconds keep it cheap. The full runs: benchmarks/bench_scenarios.py
(docs/benchmarks.md).
"""

import json

import numpy as np
import pytest

from hapticnav.config.resources import SCENARIOS_DIR
from hapticnav.config.scenario import load_scenario
from hapticnav.simulation.run import RunFailed, run

SCENARIOS = sorted(p.stem for p in SCENARIOS_DIR.glob("*.yaml"))
#: Simulated seconds per scenario: past the take-off, and past the VO's initialisation in the
#: spiral (about 3.4 s: it needs the take-off's parallax) and in the vision-only experiment (about
#: 1.8 s).
DURATION_S = {"spiral": 5.0, "vision_only": 3.0}
CHEAP = ["logging.plots=false"]


def test_every_shipped_scenario_is_covered():
    assert {"default", "spiral", "outdoor", "vision_only"} <= set(SCENARIOS)


@pytest.mark.parametrize("name", SCENARIOS)
def test_a_shipped_scenario_runs_with_real_images(tmp_path, name):
    duration = DURATION_S.get(name, 2.5)
    scenario = load_scenario(
        SCENARIOS_DIR / f"{name}.yaml",
        overrides=CHEAP + [f"duration_s={duration}", "viewer.record=false"],
    )
    try:
        result = run(scenario, out_dir=tmp_path, progress=False)
    except RunFailed as e:
        metrics = json.loads((tmp_path / "metrics.json").read_text())
        pytest.fail(f"{name}: {metrics['status']}: {e}")
    assert result.metrics["status"] == "completed"
    has_camera = (
        scenario.map_source == "perception" or scenario.odometry.pose_source == "visual_odometry"
    )
    assert ("health_camera" in result.metrics["monitors"]) == has_camera
    logs = result.logs
    assert result.metrics["collisions"] == 0
    if "perception.diagnostics" in logs:
        t = logs["perception.diagnostics.time"]
        corners = result.columns("perception.diagnostics", "n_corners")[t > 1.0]
        # (At the outdoor start the camera sees mostly the plain ground: a few corners.)
        assert corners.max() > 0, f"{name}: images without a corner (blind camera?)"
    if "visual_odometry.diagnostics" in logs:
        initialised = result.columns("visual_odometry.diagnostics", "n_initialisations")[-1]
        assert initialised >= 1, f"{name}: VO never initialised"
        assert np.isfinite(result.metrics["odometry_final_error_m"])


def test_a_blind_camera_never_completes(tmp_path):
    # The spiral with VTK and an image delay. A VTK / EGL stack on Drake's background-thread
    # camera (RgbdSensorAsync) can render nothing (black frames with a few stray pixels), and a
    # flight on such images has no odometry worth the name. Whatever the render does, the run
    # must not be a blind "completed": either its images are real (the VO tracks features) or
    # the camera monitor stops it with the cause.
    scenario = load_scenario(
        SCENARIOS_DIR / "spiral.yaml",
        overrides=["camera.renderer=vtk", "camera.render_delay_s=0.025", "duration_s=2.5",
                   "camera.perception_delay_s=0",
                   "logging.plots=false", "viewer.record=false"],
    )  # fmt: skip
    try:
        result = run(scenario, out_dir=tmp_path, progress=False)
    except RunFailed:
        metrics = json.loads((tmp_path / "metrics.json").read_text())
        assert metrics["status"] == "failed" and metrics["monitor"] == "health_camera"
        assert "camera:" in metrics["error"]
        assert metrics["stopped_at_s"] < 2.0  # start-up 0.5 s + the black tolerance 1 s
        return
    tracked = result.columns("visual_odometry.diagnostics", "n_tracked")
    assert tracked.max() > 20, "a completed run whose images had no features"
