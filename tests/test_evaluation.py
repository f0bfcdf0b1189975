"""Map and target metrics against ground truth (hapticnav.analysis.map) on hand-made rooms."""

import math

import numpy as np
import pytest

from hapticnav.analysis.map import evaluate_map, seen_surface_keys, target_error_m
from hapticnav.config.scenario import Box, Cylinder, Scenario, Target
from hapticnav.perception.camera_model import CameraIntrinsics, look_at
from hapticnav.perception.occupancy import CubeState, OccupancyMap
from hapticnav.world.geometry import rotation_rpy_deg, true_surface_keys

K = CameraIntrinsics.from_fov()


def _room(*obstacles, target=None):
    return Scenario(obstacles=list(obstacles), target=target or Target(enabled=False))


BOX = Box(name="box", size_m=[0.8, 0.8, 2.0], position_m=[0.0, 0.0, 1.0])


def _centers(keys, cube=0.1):
    return (np.asarray(keys) + 0.5) * cube


def test_rotation_matches_drake_roll_pitch_yaw():
    from pydrake.math import RollPitchYaw

    rpy = [10.0, -20.0, 30.0]
    np.testing.assert_allclose(
        rotation_rpy_deg(rpy), RollPitchYaw(np.radians(rpy)).ToRotationMatrix().matrix()
    )


def test_true_surface_keys_are_the_shell_of_a_box():
    keys = true_surface_keys(_room(BOX), 0.1)
    centers = _centers(keys)
    # Every cube touches the surface: its centre within half a cube (+ boundary) of a face.
    half = np.array([0.4, 0.4, 1.0])
    distance_to_surface = np.min(np.abs(np.abs(centers - [0, 0, 1.0]) - half), axis=1)
    assert np.all(distance_to_surface <= 0.05 + 1e-9)
    # No interior cube.
    assert not np.any(np.all(np.abs(centers - [0, 0, 1.0]) < half - 0.1, axis=1))
    # Cylinders: cubes at the radius.
    cylinder = Cylinder(radius_m=0.3, length_m=1.0, position_m=[2, 0, 1])
    c = _centers(true_surface_keys(_room(cylinder), 0.1)) - [2, 0, 1]
    radial = np.linalg.norm(c[:, :2], axis=1)
    side = np.abs(c[:, 2]) < 0.4
    assert np.all(np.abs(radial[side] - 0.3) < 0.1)


def test_the_camera_sees_only_the_facing_side_within_range():
    room = _room(BOX)
    X_WC = look_at([-2.5, 0.0, 1.0], [0.0, 0.0, 1.0])
    seen = seen_surface_keys(room, [X_WC], K, 0.1)
    centers = _centers(seen)
    assert len(seen) > 100
    # The -x face only (its cubes span x in [-0.5, -0.3]); nothing of the back or the top.
    assert np.all(centers[:, 0] < -0.25)
    assert centers[:, 2].max() < 2.0
    # Grazing views can be left out: only the central part of the face is seen within 15 deg.
    narrow = seen_surface_keys(room, [X_WC], K, 0.1, max_incidence_deg=15.0)
    assert 0 < len(narrow) < len(seen)
    # Out of range (5 m) or looking away: nothing.
    far = look_at([-6.0, 0.0, 1.0], [0.0, 0.0, 1.0])
    assert len(seen_surface_keys(room, [far], K, 0.1)) == 0
    away = look_at([-2.5, 0.0, 1.0], [-5.0, 0.0, 1.0])
    assert len(seen_surface_keys(room, [away], K, 0.1)) == 0
    # Circling the box sees all four sides (not the top from below it).
    poses = [
        look_at([2.5 * math.cos(a), 2.5 * math.sin(a), 1.0], [0, 0, 1.0])
        for a in np.linspace(0, 2 * math.pi, 36, endpoint=False)
    ]
    all_sides = _centers(seen_surface_keys(room, poses, K, 0.1))
    for axis in (0, 1):
        assert all_sides[:, axis].min() < -0.35 and all_sides[:, axis].max() > 0.35


def test_another_obstacle_hides_what_is_behind_it():
    pillar = Cylinder(name="pillar", radius_m=0.2, length_m=2.0, position_m=[-1.2, 0, 1.0])
    X_WC = look_at([-2.5, 0.0, 1.0], [0.0, 0.0, 1.0])
    alone = _centers(seen_surface_keys(_room(BOX), [X_WC], K, 0.1))
    hidden = _centers(seen_surface_keys(_room(BOX, pillar), [X_WC], K, 0.1))
    box_hidden = hidden[hidden[:, 0] > -0.6]  # the box's cubes (the pillar's are at x < -1)
    assert len(box_hidden) < len(alone) - 20
    # The shadow: from x = -2.5 the pillar (|y| < 0.2 at 1.3 m) hides |y| < ~0.2*2.5/1.3.
    assert np.all(np.abs(box_hidden[:, 1]) > 0.2)
    # The pillar's own front is seen.
    assert np.any(hidden[:, 0] < -1.3)


def test_evaluate_map_scores_perfect_empty_and_wrong_maps():
    from hapticnav.systems.map_source import ground_truth_map

    room = _room(BOX)
    poses = [look_at([-2.5, 0.0, 1.0], [0.0, 0.0, 1.0])]
    perfect = evaluate_map(ground_truth_map(room), room, poses, K)
    assert perfect["map_precision"] == 1.0 and perfect["map_recall"] == 1.0
    assert perfect["n_obstacle_cubes"] == perfect["n_true_surface_cubes"]
    assert 0 < perfect["n_seen_surface_cubes"] < perfect["n_true_surface_cubes"]

    empty = evaluate_map(OccupancyMap(), room, poses, K)
    assert math.isnan(empty["map_precision"]) and empty["map_recall"] == 0.0

    # Only the seen face mapped, plus 10 spurious cubes 2 m away.
    seen = seen_surface_keys(room, poses, K, 0.1)
    partial = OccupancyMap()
    partial.set_state(_centers(seen), CubeState.OBSTACLE)
    partial.set_state(_centers(seen[:10]) - [2.0, 0.0, 0.0], CubeState.OBSTACLE)
    result = evaluate_map(partial, room, poses, K)
    assert result["map_recall"] == 1.0
    assert result["map_recall_all"] < 0.5
    assert result["map_precision"] == pytest.approx(len(seen) / (len(seen) + 10))
    with pytest.raises(ValueError, match="camera_poses"):
        evaluate_map(partial, room, np.eye(4), K)
    with pytest.raises(ValueError, match="occupancy_map"):
        evaluate_map(None, room, poses, K)


def test_target_error():
    room = _room(target=Target(enabled=True, position_m=[4.49, 0.4, 1.2]))
    assert target_error_m([4.49, 0.43, 1.16, 1.0, 12], room) == pytest.approx(0.05)
    assert target_error_m([4.49, 0.4, 1.2], room) == 0.0
    assert math.isnan(target_error_m([0.0, 0.0, 0.0, 0.0, 0], room))  # not valid
    assert math.isnan(target_error_m(None, room))
    assert math.isnan(target_error_m([4.49, 0.4, 1.2], _room()))  # no target in the room
    with pytest.raises(ValueError, match="estimate"):
        target_error_m([1.0, 2.0], room)


def test_precision_tolerance_is_one_cube_on_both_sides_of_a_boundary_face():
    """The box's -x face lies on the cube boundary x = -0.4 m: an OBSTACLE cube one cube in
    front of the face's cubes ([-0.6, -0.5)) and one behind ([-0.2, -0.1)) are equally far
    (10-20 cm) from the surface, and both count; two cubes out on either side do not."""
    room = _room(BOX)
    pose = look_at([-2.0, 0.0, 1.0], [0.0, 0.0, 1.0])[None]

    def precision(x):
        occupancy = OccupancyMap()
        occupancy.set_state([[x, 0.05, 1.05]], CubeState.OBSTACLE, 0.0)
        return evaluate_map(occupancy, room, pose, K)["map_precision"]

    assert precision(-0.45) == 1.0 and precision(-0.35) == 1.0  # on the face
    assert precision(-0.55) == 1.0 and precision(-0.25) == 1.0  # one cube out / in
    assert precision(-0.65) == 0.0 and precision(-0.15) == 0.0  # two cubes out / in
    # The one-layer keys (ground-truth map, recall) keep floor(p / c): one side only.
    one = {tuple(k) for k in true_surface_keys(room, 0.1)}
    both = {tuple(k) for k in true_surface_keys(room, 0.1, both_sides=True)}
    assert one < both and (-5, 0, 10) in both
