"""benchmarks/bench_generality.py judges a room's run: the outcome targets, and the odometry's
error bound when the vehicle flies on its own odometry."""

import json

import numpy as np
import pytest

from hapticnav.config.scenario import load_scenario


@pytest.fixture
def bench(benchmark_module):
    return benchmark_module("bench_generality")


def _point(tmp_path, ate_m, target_error_m=0.01):
    metrics = {
        "status": "completed",
        "collisions": 0,
        "min_clearance_m": 0.3,
        "final_target_distance_m": 0.49,
        "map_precision": 0.99,
        "map_recall": 0.6,
        "target_error_m": target_error_m,
        "odometry_ate_m": ate_m,
    }
    (tmp_path / "metrics.json").write_text(json.dumps(metrics))
    return tmp_path  # no logs.npz: the stop distance is nan, which the verdict does not use


@pytest.mark.parametrize(
    ("pose_source", "ate_m", "success"),
    [
        ("ground_truth", 0.20, True),  # the tracker's ATE is not judged
        ("visual_odometry", 0.04, True),
        ("visual_odometry", 0.06, False),
        ("visual_odometry", None, False),  # no ATE is not a pass
    ],
)
def test_a_vision_only_room_succeeds_only_within_the_ate_bound(
    bench, tmp_path, pose_source, ate_m, success
):
    scenario = load_scenario(None, overrides=[f"odometry.pose_source={pose_source}"])
    row = bench._row(0, "perception", _point(tmp_path, ate_m), scenario)
    assert row["success"] is success
    assert ("ATE" in row["why"]) is (not success)


@pytest.mark.parametrize(
    ("map_source", "target_error_m", "success"),
    [
        ("perception", 0.08, True),
        ("perception", 0.14, False),  # the camera's target is judged, as in the experiment
        ("perception", None, False),  # a target never localised is not a pass
        ("ground_truth", None, True),  # the oracle map localises no target
    ],
)
def test_a_room_on_the_cameras_map_succeeds_only_within_the_target_bound(
    bench, tmp_path, map_source, target_error_m, success
):
    scenario = load_scenario(None)
    row = bench._row(0, map_source, _point(tmp_path, None, target_error_m), scenario)
    assert row["success"] is success
    assert ("target error" in row["why"]) is (not success)


def test_a_map_only_run_that_failed_is_a_failure_in_the_tables(bench, tmp_path):
    # --map-only does not judge a completed run's outcome, but a run that stopped (here: a
    # target picture the detector refused) is listed with its cause, not dropped.
    scenario = load_scenario(None)
    done, failed = tmp_path / "done", tmp_path / "failed"
    done.mkdir()
    failed.mkdir()
    _point(done, None)
    error = "ConfigError: target.image: got 'x.png'; allowed: ..."
    (failed / "metrics.json").write_text(
        json.dumps({"status": "failed", "error": error, "collisions": 0})
    )
    rows = []
    for seed, folder, textures in ((300, done, "skimage"), (301, failed, "mahotas")):
        row = bench._row(seed, "perception", folder, scenario, map_only=True)
        row["textures"] = textures
        rows.append(row)
    assert rows[0]["success"] is None and rows[1]["success"] is False
    text = bench.tabulate(rows, tmp_path)
    assert "| perception | 2 | 0 | 0 % |" in text  # one judged run, failed
    assert f"- seed 301 (mahotas, perception): failed: {error}" in text
    assert "| 300 | skimage | perception | - |" in text  # the textures column, not judged


def test_the_source_table_gives_the_recall_of_the_surfaces_seen_square_on(bench):
    rows = [
        {"textures": "a", "map": "perception", "status": "completed", "map_precision": 1.0,
         "map_recall": 0.3, "map_recall_square_on": 0.5},
        {"textures": "a", "map": "perception", "status": "completed", "map_precision": 0.9,
         "map_recall": 0.4, "map_recall_square_on": 0.7},
        {"textures": "b", "map": "perception", "status": "failed", "map_precision": None,
         "map_recall": None},  # no map: no number, not a zero
    ]  # fmt: skip
    text = bench.source_table(rows)
    assert f"recall (seen <= {bench.SQUARE_ON_DEG:g} deg) mean" in text
    assert "| a | perception | 2 | 0.950 | 0.900 | 0.350 | 0.300 | 0.400 | 0.600 | 0.500 |" in text
    assert "| b | perception | 1 | - | - | - | - | - | - | - |" in text


def test_the_square_on_recall_is_read_from_a_run_folder(bench, tmp_path):
    # A run folder made by hand: the default room, the camera hovering at the start until the
    # end of the inspection, a map holding every other cube the camera saw. The recall over
    # every seen cube is then a half; the square-on one counts only the cubes seen within
    # SQUARE_ON_DEG, found here independently of the benchmark's reading of the folder.
    from hapticnav.analysis.map import seen_surface_keys
    from hapticnav.analysis.perception import camera_poses, inspection_end_s
    from hapticnav.common.run_schema import TRUTH_LOG
    from hapticnav.common.yaml12 import yaml_load
    from hapticnav.config.scenario import dump_scenario
    from hapticnav.export.run_folder import _camera_pose
    from hapticnav.perception.occupancy import CubeState, OccupancyMap

    scenario = load_scenario(None)
    (tmp_path / "scenario.yaml").write_text(dump_scenario(scenario))
    end = inspection_end_s(scenario)
    t = np.linspace(0.0, end + 5.0, 50)
    state = np.zeros((len(t), 13))
    state[:, 0] = 1.0  # identity attitude: the camera looks along +x
    state[:, 4:7] = [-3.0, 0.0, 1.2]
    np.savez(tmp_path / "logs.npz", **{TRUTH_LOG: state, TRUTH_LOG + ".time": t})
    X_BC = _camera_pose(yaml_load((tmp_path / "scenario.yaml").read_text()), tmp_path, [])
    poses = camera_poses(state[:1], X_BC)
    cube = scenario.perception.occupancy.cube_size_m
    intrinsics = scenario.camera.intrinsics()
    seen = seen_surface_keys(scenario, poses, intrinsics, cube)
    square_on = seen_surface_keys(
        scenario, poses, intrinsics, cube, max_incidence_deg=bench.SQUARE_ON_DEG
    )
    assert len(square_on) < len(seen)  # the room's cylinder is partly seen edge-on
    mapped = seen[::2]
    occupancy = OccupancyMap(cube_size=cube)
    occupancy.set_state(occupancy.key_centers(mapped), CubeState.OBSTACLE)
    keys, states = occupancy.keys_and_states()
    np.savez(tmp_path / "map.npz", cube_size_m=cube, inspection_keys=keys,
             inspection_states=states)  # fmt: skip
    expected = len({tuple(k) for k in mapped} & {tuple(k) for k in square_on}) / len(square_on)
    assert bench.recall_seen_within(tmp_path, scenario, 90.0) == pytest.approx(
        len(mapped) / len(seen)
    )
    got = bench.recall_seen_within(tmp_path, scenario, bench.SQUARE_ON_DEG)
    assert got == pytest.approx(expected)
