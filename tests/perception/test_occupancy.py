"""Occupancy map: every transition, the same-viewpoint guard, vanishing, caching, targets."""

import math

import numpy as np
import pytest

from hapticnav.perception.occupancy import (
    CubeState,
    OccupancyMap,
    OccupancyParams,
    read_saved_map,
)

P = np.array([[1.03, 2.04, 0.55]])  # inside cube key (10, 20, 5)
CAMERAS = [np.array([0.0, 0.0, 1.0]) + [0.0, 0.1 * i, 0.0] for i in range(5)]


def test_keys_and_centres():
    m = OccupancyMap()
    assert m.cube_size == 0.10
    np.testing.assert_array_equal(
        m.keys([[1.03, 2.04, 0.55], [-0.01, 0.0, 0.0]]), [[10, 20, 5], [-1, 0, 0]]
    )
    np.testing.assert_allclose(m.key_centers([[10, 20, 5]]), [[1.05, 2.05, 0.55]])
    assert OccupancyMap(cube_size=0.2).cube_size == 0.2


def test_free_occupied_obstacle_transitions():
    m = OccupancyMap(OccupancyParams(obstacle_threshold=3))
    assert m.states_at(P)[0] == CubeState.FREE and len(m) == 0
    assert m.insert_points(P, CAMERAS[0], 0.0) == 1
    assert m.states_at(P)[0] == CubeState.OCCUPIED
    assert m.insert_points(P, CAMERAS[1], 0.1) == 1
    assert m.states_at(P)[0] == CubeState.OCCUPIED
    assert m.insert_points(P, CAMERAS[2], 0.2) == 1
    assert m.states_at(P)[0] == CubeState.OBSTACLE
    record = m.cube_records(P)
    assert record["count"][0] == 3
    np.testing.assert_allclose(record["last_camera_W"][0], CAMERAS[2])
    assert record["time_s"][0] == 0.2
    # Stays OBSTACLE with more inliers.
    m.insert_points(P, CAMERAS[3], 0.3)
    assert m.states_at(P)[0] == CubeState.OBSTACLE
    np.testing.assert_allclose(m.centers(CubeState.OBSTACLE), [[1.05, 2.05, 0.55]])


def test_threshold_one_goes_straight_to_obstacle():
    m = OccupancyMap(OccupancyParams(obstacle_threshold=1))
    m.insert_points(P, CAMERAS[0], 0.0)
    assert m.states_at(P)[0] == CubeState.OBSTACLE


def test_same_viewpoint_guard():
    m = OccupancyMap(OccupancyParams(same_viewpoint_m=0.05, obstacle_threshold=3))
    m.insert_points(P, CAMERAS[0], 0.0)
    # Hovering: many frames from (nearly) the same camera position do not count.
    for i in range(10):
        counted = m.insert_points(P, CAMERAS[0] + [0.0, 0.004 * i, 0.0], 0.1 * (i + 1))
        assert counted == 0
    record = m.cube_records(P)
    assert record["count"][0] == 1 and m.states_at(P)[0] == CubeState.OCCUPIED
    assert record["time_s"][0] == pytest.approx(1.0)  # refreshed though not counted
    # A camera 6 cm away counts.
    assert m.insert_points(P, CAMERAS[0] + [0.06, 0.0, 0.0], 2.0) == 1
    assert m.cube_records(P)["count"][0] == 2


def test_many_points_in_one_cube_count_once_per_viewpoint():
    m = OccupancyMap()
    points = np.array([[1.01, 2.01, 0.51], [1.09, 2.09, 0.59], [1.05, 2.02, 0.53], [0.5, 0.5, 0.5]])
    assert m.insert_points(points, CAMERAS[0], 0.0) == 2
    assert len(m) == 2
    np.testing.assert_array_equal(m.cube_records(points)["count"], [1, 1, 1, 1])


@pytest.mark.parametrize(
    "off", [{"free_space_excess": 0}, {"free_space_margin_m": math.inf}], ids=["excess0", "inf"]
)
def test_insertion_is_vectorised_and_matches_a_reference(off):
    """With the free-space evidence switched off (either way) the map is the paper's exactly:
    every cube's count and state as a per-point reference computes them, none removed."""
    rng = np.random.default_rng(3)
    m = OccupancyMap(OccupancyParams(obstacle_threshold=3, same_viewpoint_m=0.05, **off))
    reference: dict = {}
    for step in range(8):
        camera = np.array([0.0, 0.03 * step, 1.0])  # every other step within 5 cm
        points = rng.uniform([0.0, 0.0, 0.0], [1.0, 1.0, 1.0], size=(2000, 3))
        counted = m.insert_points(points, camera, float(step))
        expected = 0
        for key in {tuple(k) for k in np.floor(points / 0.1).astype(int)}:
            record = reference.get(key)
            if record is None:
                reference[key] = [1, camera]
                expected += 1
            elif np.linalg.norm(record[1] - camera) > 0.05:
                record[0] += 1
                record[1] = camera
                expected += 1
        assert counted == expected and m.last_carved == 0
    keys, states = m.keys_and_states()
    assert keys.dtype == np.int64 and states.dtype == np.int8 and len(keys) == len(reference)
    counts = m.cube_records(m.key_centers(keys))["count"]
    for key, state, count in zip(map(tuple, keys), states, counts, strict=True):
        assert count == reference[key][0]
        assert state == (CubeState.OBSTACLE if count >= 3 else CubeState.OCCUPIED)


def test_ignored_and_target_are_not_changed_by_insertion():
    m = OccupancyMap(OccupancyParams(obstacle_threshold=1))
    q = np.array([[3.05, 0.05, 0.05]])
    m.set_state(P, CubeState.IGNORED)
    m.set_state(q, CubeState.TARGET)
    for camera in CAMERAS:
        m.insert_points(np.concatenate((P, q)), camera, 1.0)
    assert m.states_at(P)[0] == CubeState.IGNORED and m.states_at(q)[0] == CubeState.TARGET
    # FREE removes.
    m.set_state(P, CubeState.FREE)
    assert m.states_at(P)[0] == CubeState.FREE and len(m) == 1


def test_set_target_marks_rays_and_keeps_a_single_target():
    m = OccupancyMap()
    m.set_state([[1.55, 0.05, 1.05]], CubeState.OBSTACLE)  # an obstacle on the ray
    target = np.array([3.05, 0.05, 1.05])
    origins = np.array([[0.05, 0.05, 1.05], [0.05, 1.05, 1.05]])
    m.set_target(target, origins, target - origins, time_s=1.0)
    assert m.counts()[CubeState.TARGET] == 1
    np.testing.assert_allclose(m.centers(CubeState.TARGET), [target])
    assert m.states_at([[1.55, 0.05, 1.05]])[0] == CubeState.IGNORED
    ignored = m.centers(CubeState.IGNORED)
    # First ray along x at y = z = 0.05..: 30 cubes from x=0 to x=2.9 (target cube excluded).
    on_first_ray = ignored[
        (np.abs(ignored[:, 1] - 0.05) < 1e-9) & (np.abs(ignored[:, 2] - 1.05) < 1e-9)
    ]
    assert len(on_first_ray) == 30
    assert not np.any(np.all(np.isclose(ignored, target), axis=1))
    # Every ignored cube is within a cube diagonal of one of the rays.
    d = target - origins
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    offsets = ignored[:, None, :] - origins[None]
    along = np.einsum("nkj,kj->nk", offsets, d)
    distance = np.linalg.norm(offsets - along[..., None] * d[None], axis=2).min(axis=1)
    assert np.all(distance <= math.sqrt(3) * 0.05 + 1e-9)
    # A new target moves the TARGET cube: only one remains.
    new_target = np.array([3.05, 0.55, 1.05])
    m.set_target(new_target, origins[:1], new_target - origins[:1], time_s=2.0)
    np.testing.assert_allclose(m.centers(CubeState.TARGET), [new_target])


def test_target_surface_becomes_ignored_and_stays_free():
    params = OccupancyParams(obstacle_threshold=1, target_clear_radius_m=0.5)
    m = OccupancyMap(params)
    target = np.array([4.45, 0.75, 1.25])
    # A textured target plate in the plane x = 4.45 (triangulated like any surface), and a
    # real obstacle 1 m in front of it.
    ys, zs = np.meshgrid(np.arange(0.35, 1.2, 0.1), np.arange(0.85, 1.7, 0.1))
    plate = np.column_stack([np.full(ys.size, 4.45), ys.ravel(), zs.ravel()])
    obstacle = np.array([[3.45, 0.75, 1.25]])
    m.insert_points(np.vstack([plate, obstacle]), [0.0, 0.0, 1.2], 0.0)
    m.set_target(target, np.zeros((0, 3)), np.zeros((0, 3)), 1.0)
    distance = np.linalg.norm(m.key_centers(m.keys(plate)) - target, axis=1)
    near = distance <= 0.5
    states = m.states_at(plate)
    assert np.all(states[near & (distance > 1e-9)] == CubeState.IGNORED)
    assert np.all(states[~near] == CubeState.OBSTACLE)
    assert m.states_at(obstacle)[0] == CubeState.OBSTACLE
    assert m.states_at(target[None])[0] == CubeState.TARGET
    # Later points on the plate do not raise its cubes again.
    m.insert_points(plate, [1.0, 0.0, 1.2], 2.0)
    assert np.all(m.states_at(plate)[near] != CubeState.OBSTACLE)
    # Radius 0: the plate stays an obstacle.
    off = OccupancyMap(OccupancyParams(obstacle_threshold=1, target_clear_radius_m=0.0))
    off.insert_points(plate, [0.0, 0.0, 1.2], 0.0)
    off.set_target(target, np.zeros((0, 3)), np.zeros((0, 3)), 1.0)
    assert np.count_nonzero(off.states_at(plate) == CubeState.OBSTACLE) == len(plate) - 1


def test_vanishing_by_distance_and_age():
    m = OccupancyMap(OccupancyParams(vanish_distance_m=2.0, vanish_age_s=5.0))
    near_old = [[0.55, 0.05, 0.05]]
    near_new = [[0.05, 0.55, 0.05]]
    far_new = [[3.05, 0.05, 0.05]]
    m.insert_points(near_old, CAMERAS[0], 0.0)
    m.insert_points(np.concatenate((near_new, far_new)), CAMERAS[0], 4.0)
    assert m.vanish([0.0, 0.0, 0.0], 4.5) == 1  # far_new (3.05 m > 2 m)
    assert m.states_at(far_new)[0] == CubeState.FREE
    assert m.vanish([0.0, 0.0, 0.0], 5.5) == 1  # near_old, 5.5 s old
    assert m.states_at(near_old)[0] == CubeState.FREE
    assert m.states_at(near_new)[0] == CubeState.OCCUPIED
    assert m.vanish([0.0, 0.0, 0.0], 5.5) == 0
    # Defaults: distance 8 m, no age limit.
    d = OccupancyMap()
    d.insert_points([[7.9, 0.0, 0.0], [8.2, 0.0, 0.0]], CAMERAS[0], 0.0)
    assert d.vanish([0.0, 0.0, 0.0], 1e6) == 1 and len(d) == 1


def test_centers_cached_until_a_change():
    m = OccupancyMap(OccupancyParams(obstacle_threshold=1))
    v0 = m.version
    m.insert_points(P, CAMERAS[0], 0.0)
    assert m.version > v0
    first = m.centers(CubeState.OBSTACLE)
    assert m.centers(CubeState.OBSTACLE) is first  # O(1): the same cached object
    assert not first.flags.writeable
    v1 = m.version
    m.insert_points(P, CAMERAS[0], 0.1)  # guarded, but the time refresh is a change
    m.vanish([0.0, 0.0, 0.0], 0.2)  # nothing removed: no version bump
    v2 = m.version
    m.vanish([0.0, 0.0, 0.0], 0.3)
    assert m.version == v2 >= v1
    m.insert_points([[0.05, 0.05, 0.05]], CAMERAS[1], 1.0)
    second = m.centers(CubeState.OBSTACLE)
    assert second is not first and len(second) == 2
    assert m.counts() == {
        CubeState.FREE: 0,
        CubeState.OCCUPIED: 0,
        CubeState.OBSTACLE: 2,
        CubeState.IGNORED: 0,
        CubeState.TARGET: 0,
    }
    assert m.centers(CubeState.FREE).shape == (0, 3)


def test_copy_is_independent():
    m = OccupancyMap()
    m.insert_points(P, CAMERAS[0], 0.0)
    c = m.copy()
    c.insert_points([[0.05, 0.05, 0.05]], CAMERAS[0], 0.0)
    assert len(m) == 1 and len(c) == 2 and c.version > m.version


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda m: m.insert_points(np.zeros((2, 2)), np.zeros(3), 0.0), "points_W"),
        (lambda m: m.insert_points([[np.nan, 0, 0]], np.zeros(3), 0.0), "points_W"),
        (lambda m: m.insert_points(P, np.zeros(2), 0.0), "p_WC"),
        (lambda m: m.insert_points(P, np.zeros(3), math.nan), "time_s"),
        (lambda m: m.vanish(np.zeros(3), math.inf), "time_s"),
        (lambda m: m.insert_points([[1e9, 0, 0]], np.zeros(3), 0.0), "cube keys"),
        (lambda m: m.set_target(np.zeros(3), np.zeros((1, 3)), np.zeros((1, 3)), 0.0), "non-zero"),
    ],
)
def test_bad_inputs(call, match):
    with pytest.raises(ValueError, match=match):
        call(OccupancyMap())


def test_bad_params():
    with pytest.raises(ValueError, match="cube_size_m"):
        OccupancyParams(cube_size_m=0.0).validate()
    with pytest.raises(ValueError, match="obstacle_threshold"):
        OccupancyParams(obstacle_threshold=0).validate()
    with pytest.raises(ValueError, match="vanish_distance_m"):
        OccupancyParams(vanish_distance_m=-1.0).validate()
    with pytest.raises(ValueError, match=r"free_space_excess: got -1; allowed: an integer >= 0"):
        OccupancyParams(free_space_excess=-1).validate()
    with pytest.raises(ValueError, match=r"free_space_margin_m: got -0.1"):
        OccupancyParams(free_space_margin_m=-0.1).validate()


def test_a_snapshot_is_read_only_and_shared_by_deepcopy():
    """What the perception block publishes: a copy that cannot change, so Drake's copies of
    the block's state may share it."""
    import copy

    occupancy = OccupancyMap(OccupancyParams(obstacle_threshold=1))
    occupancy.insert_points(np.array([[1.0, 0.0, 1.0]]), np.zeros(3), 0.0)
    snap = occupancy.snapshot()
    assert snap.read_only and not occupancy.read_only
    assert snap.version == occupancy.version
    np.testing.assert_array_equal(
        snap.centers(CubeState.OBSTACLE), occupancy.centers(CubeState.OBSTACLE)
    )
    assert copy.deepcopy(snap) is snap
    clone = copy.deepcopy(occupancy)  # a writable map's deep copy is a copy
    assert clone is not occupancy and clone.version == occupancy.version
    for call in (
        lambda m: m.insert_points(np.array([[2.0, 0.0, 1.0]]), np.zeros(3), 1.0),
        lambda m: m.set_state(np.array([[2.0, 0.0, 1.0]]), CubeState.OBSTACLE),
        lambda m: m.vanish(np.zeros(3), 1.0),
        lambda m: m.clear(),
        lambda m: m.clear_target(),
    ):
        with pytest.raises(ValueError, match="read-only snapshot"):
            call(snap)
    assert len(snap) == 1  # unchanged
    writable = snap.copy()
    writable.clear()
    assert len(writable) == 0 and len(snap) == 1


def test_read_saved_map_returns_a_run_folders_map_or_none(tmp_path):
    """``map.npz`` as the run writes it reads back key for key and state for state; a folder
    without it, or a file without that map, gives None."""
    occupancy = OccupancyMap(cube_size=0.1)
    occupancy.set_state(np.array([[0.05, 0.05, 1.05], [1.25, -0.35, 0.45]]), CubeState.OBSTACLE)
    keys, states = occupancy.keys_and_states()
    path = tmp_path / "map.npz"
    np.savez_compressed(path, cube_size_m=0.1, final_keys=keys, final_states=states)
    read_keys, read_states, cube = read_saved_map(path)
    np.testing.assert_array_equal(read_keys, keys)
    np.testing.assert_array_equal(read_states, states)
    assert cube == 0.1 and set(read_states) == {CubeState.OBSTACLE}
    assert read_saved_map(path, "inspection") is None
    assert read_saved_map(tmp_path / "none.npz") is None


# ---------------------------------------------------------------- free-space evidence
WALL_X = 2.05  # a wall of cubes x key 20, y keys -5..4, z keys 5..14


def _wall_points(rng, n):
    """``n`` points on the wall plane x = WALL_X, 2 cm of noise across it."""
    return np.column_stack(
        (
            WALL_X + rng.normal(0.0, 0.02, n),
            rng.uniform(-0.5, 0.5, n),
            rng.uniform(0.5, 1.5, n),
        )
    )


def _camera(i):
    """Viewpoints 10 cm apart in front of the wall, 1.8-2.2 m from it."""
    return np.array([0.0 - 0.1 * (i % 3), 0.1 * i - 0.4, 1.0])


def test_a_phantom_in_front_of_a_wall_is_carved_and_the_wall_stays():
    """A cube made OBSTACLE by three wrong points (1 m in front of the wall) loses it once rays
    to the wall from distinct viewpoints cross it more often than it was hit by
    ``free_space_excess``: it is removed, while every wall cube (hit by the same rays' points)
    stays OBSTACLE, as in the map without the free-space evidence."""
    phantom = np.array([[1.05, 0.05, 1.05]])
    maps = {}
    for excess in (0, 2):
        rng = np.random.default_rng(0)
        m = OccupancyMap(OccupancyParams(free_space_excess=excess))
        for i in range(3):  # the phantom is hit from three viewpoints: OBSTACLE
            m.insert_points(np.concatenate((_wall_points(rng, 300), phantom)), _camera(i), i)
        assert m.states_at(phantom)[0] == CubeState.OBSTACLE
        missed = []
        for i in range(3, 9):  # then only the wall is seen, through the phantom's cube
            m.insert_points(_wall_points(rng, 300), _camera(i), i)
            missed.append(m.cube_records(phantom)["found"][0])
        maps[excess] = m
    paper, carving = maps[0], maps[2]
    assert paper.states_at(phantom)[0] == CubeState.OBSTACLE  # the paper's map keeps it
    assert carving.states_at(phantom)[0] == CubeState.FREE
    # Removed at its 3 + 2 = 5th miss: the 5th of the six wall-only batches (each crosses it).
    assert missed == [True, True, True, True, False, False]
    wall = paper.centers(CubeState.OBSTACLE)
    wall = wall[np.abs(wall[:, 0] - WALL_X) < 0.1]
    assert len(wall) >= 90  # the wall's 100 cubes, nearly all OBSTACLE
    assert np.all(carving.states_at(wall) == CubeState.OBSTACLE)


def _grazing_wall_map(params: OccupancyParams, incidence_deg: float = 20.0) -> OccupancyMap:
    """A wall y = 0.05 (x 1-3 m) seen from 30 viewpoints at ``incidence_deg`` to its plane,
    40 points a view (so its cubes are not hit at every view) with 5 cm of depth noise along
    each ray (clipped to the 0.1 m range error the triangulation filter bounds)."""
    rng = np.random.default_rng(0)
    m = OccupancyMap(params)
    for i in range(30):
        camera = np.array([0.06 * i, 0.0, 1.0])
        camera[1] = 0.05 + (2.0 - camera[0]) * math.tan(math.radians(incidence_deg))
        p = np.column_stack(
            (rng.uniform(1.0, 3.0, 40), np.full(40, 0.05), rng.uniform(0.6, 1.4, 40))
        )
        ray = (p - camera) / np.linalg.norm(p - camera, axis=1)[:, None]
        p += np.clip(rng.normal(0.0, 0.05, 40), -0.1, 0.1)[:, None] * ray
        m.insert_points(p, camera, float(i))
    return m


def test_a_wall_seen_at_a_grazing_angle_is_not_carved_by_its_own_points():
    """At 20 deg to the wall a ray runs within a cube of it for 0.3 m before its point, through
    wall cubes this view does not hit: a batch does not miss the cubes next to those it hits,
    and the wall keeps every OBSTACLE cube of the map without free-space evidence."""
    paper = _grazing_wall_map(OccupancyParams(free_space_excess=0))
    carving = _grazing_wall_map(OccupancyParams(free_space_excess=2))
    assert paper.counts()[CubeState.OBSTACLE] > 100
    np.testing.assert_array_equal(
        carving.centers(CubeState.OBSTACLE), paper.centers(CubeState.OBSTACLE)
    )


def test_a_ray_stops_the_margin_short_of_its_point():
    """A surface's point whose depth error puts it 0.33 m past the surface cube's near face
    (x 2.0 m) does not carve that cube when the margin covers the error (0.4 m) and does with
    a 0.1 m margin (the cube is not the point's cube's neighbour, so only the margin guards it)."""
    surface = np.array([[2.05, 0.05, 1.05]])
    behind = np.array([[2.33, 0.05, 1.05]])  # cube x key 23
    states = {}
    for margin in (0.4, 0.1):
        params = OccupancyParams(
            free_space_excess=1, free_space_margin_m=margin, obstacle_threshold=1
        )
        m = OccupancyMap(params)
        m.insert_points(surface, [0.0, 0.0, 1.05], 0.0)
        for i in range(4):
            m.insert_points(behind, [0.0, 0.05 + 0.1 * i, 1.05], 1.0 + i)
        states[margin] = m.states_at(surface)[0]
    assert states[0.4] == CubeState.OBSTACLE and states[0.1] == CubeState.FREE


def test_misses_have_the_same_viewpoint_guard_and_a_hit_overrides_a_miss():
    """Hovering, the rays of many batches through a cube count one miss, like its hits; a
    batch that hits a cube (or its neighbour) does not miss it."""
    m = OccupancyMap(OccupancyParams(free_space_excess=1, obstacle_threshold=1))
    cube = np.array([[1.05, 0.05, 1.05]])
    camera = np.array([0.0, 0.05, 1.05])
    m.insert_points(cube, camera + [0.0, 0.3, 0.0], 0.0)  # one hit, from elsewhere
    wall = np.array([[3.05, 0.05, 1.05]])  # straight behind the cube
    for i in range(10):  # hovering within 5 cm: one miss, 1 - 1 < 1, the cube stays
        m.insert_points(wall, camera + [0.0, 0.0, 0.004 * i], 0.1 * (i + 1))
    record = m.cube_records(cube)
    assert record["state"][0] == CubeState.OBSTACLE and record["count"][0] == 1
    # A batch that also hits the cube's neighbour, from a new viewpoint: no miss.
    m.insert_points(np.concatenate((wall, [[1.15, 0.05, 1.05]])), camera + [0.1, 0, 0], 2.0)
    assert m.states_at(cube)[0] == CubeState.OBSTACLE
    # A second distinct viewpoint's miss: misses 2 - hits 1 = excess 1, carved.
    m.insert_points(wall, camera + [0.2, 0.0, 0.0], 3.0)
    assert m.states_at(cube)[0] == CubeState.FREE and m.last_carved == 1


def test_an_occupied_cube_gathers_misses_and_goes_when_it_becomes_obstacle():
    """OCCUPIED cubes do not repel and may be a surface still collecting inliers: misses do not
    remove them, but count once they reach OBSTACLE, at the next miss (5 - 3 >= excess 1)."""
    m = OccupancyMap(OccupancyParams(free_space_excess=1, obstacle_threshold=3))
    cube = np.array([[1.05, 0.05, 1.05]])
    m.insert_points(cube, [0.0, 0.35, 1.05], 0.0)
    for i in range(4):  # four misses from distinct viewpoints, through the cube to a wall
        m.insert_points([[3.05, 0.05, 1.05]], [-0.1 * i, 0.05, 1.05], 1.0 + i)
        assert m.states_at(cube)[0] == CubeState.OCCUPIED
    m.insert_points(cube, [0.0, 0.45, 1.05], 5.0)  # inlier 2: OCCUPIED
    assert m.states_at(cube)[0] == CubeState.OCCUPIED
    m.insert_points(cube, [0.0, 0.55, 1.05], 6.0)  # inlier 3: OBSTACLE
    assert m.states_at(cube)[0] == CubeState.OBSTACLE
    m.insert_points([[3.05, 0.05, 1.05]], [-0.5, 0.05, 1.05], 7.0)  # its next miss: 5 - 3 >= 1
    assert m.states_at(cube)[0] == CubeState.FREE and m.last_carved == 1


def test_free_space_evidence_leaves_ignored_and_target_cubes():
    """The target's cubes (IGNORED rays, TARGET) are not the rays' to carve."""
    m = OccupancyMap(OccupancyParams(free_space_excess=1))
    ignored, target = np.array([[1.05, 0.05, 1.05]]), np.array([[1.55, 0.05, 1.05]])
    m.set_state(ignored, CubeState.IGNORED)
    m.set_state(target, CubeState.TARGET)
    for i in range(6):
        m.insert_points([[3.05, 0.05, 1.05]], [0.0, 0.05 + 0.1 * (i % 2), 1.05 + 0.1 * i], i)
    assert m.states_at(ignored)[0] == CubeState.IGNORED
    assert m.states_at(target)[0] == CubeState.TARGET
