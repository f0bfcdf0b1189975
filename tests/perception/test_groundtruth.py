"""Ground-truth surfaces and the precision/recall definitions on hand-made cases."""

import math

import numpy as np
import pytest

from hapticnav.perception.camera_model import pose_from_rotation_translation
from hapticnav.perception.groundtruth import (
    map_precision_recall,
    surface_cubes,
    surface_points_box,
    surface_points_cylinder,
)
from hapticnav.perception.occupancy import CubeState, OccupancyMap


def _rot_z(angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_box_points_lie_on_the_surface():
    X_WO = pose_from_rotation_translation(_rot_z(0.3), [1.0, 2.0, 0.5])
    size = np.array([0.4, 0.6, 1.0])
    points = surface_points_box(size, X_WO, spacing_m=0.02)
    p_O = (points - X_WO[:3, 3]) @ X_WO[:3, :3]
    # On the surface: inside the box and on at least one face.
    assert np.all(np.abs(p_O) <= size / 2 + 1e-12)
    assert np.all(np.max(np.abs(p_O) / (size / 2), axis=1) > 1 - 1e-12)
    # Dense: every face's grid spacing <= 2 cm.
    front = p_O[np.isclose(p_O[:, 0], 0.2)]
    assert len(np.unique(np.round(front[:, 1], 9))) >= 0.6 / 0.02


def test_cylinder_points_lie_on_the_surface():
    X_WO = pose_from_rotation_translation(np.eye(3), [0.0, 0.0, 1.0])
    points = surface_points_cylinder(0.25, 2.0, X_WO, spacing_m=0.02)
    p_O = points - X_WO[:3, 3]
    radius = np.linalg.norm(p_O[:, :2], axis=1)
    on_side = np.isclose(radius, 0.25)
    on_caps = np.isclose(np.abs(p_O[:, 2]), 1.0) & (radius <= 0.25 + 1e-12)
    assert np.all(on_side | on_caps) and on_side.sum() > 1000 and on_caps.sum() > 100
    keys = surface_cubes(points, 0.1)
    assert keys.dtype == np.int64 and len(np.unique(keys, axis=0)) == len(keys)
    assert keys[:, 2].min() == 0 and keys[:, 2].max() == 20


def test_precision_recall_definitions():
    true_keys = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]])
    m = OccupancyMap()
    centre = lambda k: (np.asarray(k, float) + 0.5) * 0.1  # noqa: E731
    # OBSTACLE cubes: two on the surface, one a cube away (diagonal: Chebyshev 1), one 2 away.
    m.set_state(centre([[0, 0, 0], [1, 0, 0], [2, 1, 1], [3, 2, 0]]), CubeState.OBSTACLE)
    m.set_state(centre([[3, 0, 0]]), CubeState.OCCUPIED)  # not OBSTACLE: no recall credit
    precision, recall = map_precision_recall(m, true_keys)
    assert precision == pytest.approx(3 / 4)
    assert recall == pytest.approx(2 / 4)
    # Restricted to the cubes seen: [0,0,0] and [3,0,0] -> 1 of 2.
    _, recall_seen = map_precision_recall(m, true_keys, seen_keys=[[0, 0, 0], [3, 0, 0], [9, 9, 9]])
    assert recall_seen == pytest.approx(1 / 2)
    precision_empty, recall_empty = map_precision_recall(OccupancyMap(), true_keys)
    assert math.isnan(precision_empty) and recall_empty == 0.0
    with pytest.raises(ValueError, match="occupancy_map"):
        map_precision_recall({}, true_keys)
    with pytest.raises(ValueError, match="size_xyz"):
        surface_points_box([0.1, -1.0, 0.1], np.eye(4))
    with pytest.raises(ValueError, match="radius_m"):
        surface_points_cylinder(0.0, 1.0, np.eye(4))
