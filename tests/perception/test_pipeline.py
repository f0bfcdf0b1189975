"""End-to-end pipeline on a rendered sequence: the wall appears in the map, the target is found."""

import numpy as np
import pytest

from hapticnav.perception.camera_model import CameraIntrinsics, look_at
from hapticnav.perception.groundtruth import map_precision_recall, surface_cubes
from hapticnav.perception.occupancy import CubeState
from hapticnav.perception.params import PerceptionParams
from hapticnav.perception.pipeline import PerceptionPipeline
from hapticnav.perception.synthetic import (
    TexturedPlane,
    picture_plane,
    random_logo,
    render_planes,
    wall_plane,
)

WALL_X_M = 2.5
LOGO_CENTRE_W = np.array([WALL_X_M - 0.001, 0.3, 1.3])
NO_PAIR = "no keyframe beyond the baseline threshold"


def _logo_plane(logo):
    pixel = 0.003  # 320 x 240 px -> 0.96 x 0.72 m
    height, width = logo.shape
    origin = LOGO_CENTRE_W + [0.0, pixel * (width - 1) / 2, pixel * (height - 1) / 2]
    return TexturedPlane(logo, origin, [0.0, -1.0, 0.0], [0.0, 0.0, -1.0], pixel)


@pytest.fixture(scope="module")
def sequence():
    intrinsics = CameraIntrinsics.from_fov()
    logo = random_logo(240, 320, seed=11)
    planes = [
        wall_plane(x_m=WALL_X_M, y_range_m=(-2.5, 2.5), z_range_m=(0.0, 2.5), seed=3),
        _logo_plane(logo),
    ]
    frames = []
    for i in range(75):
        s = i / 74.0
        p_WC = np.array([0.3 * s, -0.5 + 1.0 * s, 1.2 + 0.1 * np.sin(3 * s)])
        X_WC = look_at(p_WC, [WALL_X_M, 0.5 * p_WC[1] + 0.1, 1.2])
        image, _ = render_planes(planes, intrinsics, X_WC)
        frames.append((i / 30.0, image, X_WC))
    return intrinsics, logo, frames


def test_pipeline_maps_the_wall_and_localises_the_target(sequence):
    intrinsics, logo, frames = sequence
    pipeline = PerceptionPipeline(intrinsics, PerceptionParams(), target_image=logo)
    diagnostics = [pipeline.process(t, image, X_WC) for t, image, X_WC in frames]
    pipeline.close()
    updated = [d for d in diagnostics if d.map_updated]
    assert len(updated) > 40 / pipeline.params.map_every_n_frames
    assert np.median([d.n_inliers for d in updated]) > 150
    counts = pipeline.map.counts()
    assert counts[CubeState.OBSTACLE] > 300
    # The OBSTACLE cubes are the wall's surface: x key 24 or 25 (x in [2.4, 2.6)).
    obstacles = pipeline.map.centers(CubeState.OBSTACLE)
    on_wall = np.abs(obstacles[:, 0] - WALL_X_M) < 0.1 + 1e-9
    assert np.mean(on_wall) > 0.97
    # Precision against the wall surface cubes (Chebyshev-1 tolerance).
    ys, zs = np.meshgrid(np.arange(-2.5, 2.5, 0.02), np.arange(0.0, 2.5, 0.02))
    wall_points = np.column_stack((np.full(ys.size, WALL_X_M), ys.ravel(), zs.ravel()))
    precision, _ = map_precision_recall(pipeline.map, surface_cubes(wall_points, 0.1))
    assert precision > 0.97
    # The target: identified, localised within 3 cm, its cube TARGET, rays IGNORED.
    # The detector runs on every n-th frame (target_every_n_frames), between two map updates
    # (map_every_n_frames), the full frame on every other of them (until the target is
    # found: target_full_frame_every_n_searches), and finds the target in most of them.
    params = pipeline.params
    every, offset = params.target_every_n_frames, params.map_every_n_frames // 2
    tried = [d for d in diagnostics if d.ms_target > 0]
    search_frames = [i for i in range(len(frames)) if (i - offset) % every == 0]
    assert [i for i, d in enumerate(diagnostics) if d.ms_target > 0] == [
        i for i in search_frames if diagnostics[i].target_searched
    ]
    assert len(tried) >= len(search_frames) / params.target_full_frame_every_n_searches
    assert not any(d.target_searched and d.n_corners for d in diagnostics)
    assert sum(d.target_detected for d in tried) > 0.4 * len(tried)
    assert pipeline.target_estimate is not None
    assert np.linalg.norm(pipeline.target_estimate - LOGO_CENTRE_W) < 0.03
    assert counts[CubeState.TARGET] == 1 and counts[CubeState.IGNORED] > 20
    target_cube = pipeline.map.centers(CubeState.TARGET)[0]
    assert np.max(np.abs(target_cube - LOGO_CENTRE_W)) < 0.1


def test_mapping_every_other_frame_gives_nearly_the_map_of_every_frame(sequence):
    # The map counts a cube at most once per ``same_viewpoint_m`` of camera motion (here
    # ~1.4 cm a frame: once in ~4 frames), so the pairs of the frames between two map updates
    # add almost no count: every 2nd frame keeps nearly all the OBSTACLE cubes, all on the
    # wall, for half the map updates. A mapped frame detects its corners and tracks them
    # forward; the next frame completes its update (the points enter the map there).
    intrinsics, _, frames = sequence
    maps = {}
    for n in (1, 2):
        pipeline = PerceptionPipeline(intrinsics, PerceptionParams(map_every_n_frames=n))
        diagnostics = [pipeline.process(t, image, X_WC) for t, image, X_WC in frames]
        mapped = [i for i, d in enumerate(diagnostics) if d.n_corners]
        assert mapped == list(range(0, len(frames), n))
        started = [i for i in mapped if diagnostics[i].failure != NO_PAIR]
        assert started and started[0] > 0
        assert [i for i, d in enumerate(diagnostics) if d.n_pairs_tried] == [
            i + 1 for i in started if i + 1 < len(frames)
        ]
        assert not any(d.map_updated for i, d in enumerate(diagnostics) if (i - 1) % n)
        maps[n] = pipeline.map.centers(CubeState.OBSTACLE)
    assert len(maps[2]) > 0.85 * len(maps[1])
    assert np.all(np.abs(maps[2][:, 0] - WALL_X_M) < 0.1 + 1e-9)


def test_pipeline_hovering_adds_no_counts_and_handles_textureless(sequence):
    intrinsics, _, frames = sequence
    pipeline = PerceptionPipeline(intrinsics)
    # Up to a mapped frame (map_every_n_frames), whose viewpoint then hovers.
    last = 39 - 39 % pipeline.params.map_every_n_frames
    for t, image, X_WC in frames[: last + 1]:
        pipeline.process(t, image, X_WC)
    t_last, image_last, X_last = frames[last]
    # The next frame completes that frame's map update.
    assert pipeline.process(t_last + 1 / 30.0, image_last, X_last).map_updated
    before = pipeline.map.copy()
    # Hovering: the same view for 1 s; the buffer still holds older keyframes, but every
    # inlier comes from the same camera position as its cube's last one.
    for k in range(1, 31):
        d = pipeline.process(t_last + (k + 1) / 30.0, image_last, X_last)
        assert d.n_counted == 0
    assert pipeline.map.counts() == before.counts()
    # A textureless frame never raises and does not update the map.
    flat = np.full_like(image_last, 77)
    d = pipeline.process(t_last + 2.0, flat, frames[0][2])
    assert not d.map_updated and d.n_corners == 0
    with pytest.raises(ValueError, match="gray"):
        pipeline.process(10.0, image_last[:10], X_last)
    with pytest.raises(ValueError, match="X_WC"):
        pipeline.process(10.0, image_last, np.zeros((4, 4)))


def test_target_search_is_skipped_while_the_localised_target_is_out_of_view(sequence):
    intrinsics, logo, frames = sequence
    params = PerceptionParams(target_every_n_frames=1, target_full_frame_every_n_searches=1)
    pipeline = PerceptionPipeline(intrinsics, params, target_image=logo)
    t, image, X_WC = frames[10]
    p_WC = X_WC[:3, 3]
    away = look_at(p_WC, p_WC - np.array([1.0, 0.0, 0.0]))  # the wall and target behind
    # Not localised yet: every frame is searched, even one that cannot see the target.
    assert pipeline.process(t, image, away).ms_target > 0
    pipeline.target_estimate = LOGO_CENTRE_W.copy()
    assert pipeline.process(t + 0.1, image, away).ms_target == 0
    # In view again (the estimate projects into the image): searched and found.
    diag = pipeline.process(t + 0.2, image, X_WC)
    assert diag.ms_target > 0 and diag.target_detected
    # margin inf: always searched.
    always = PerceptionPipeline(
        intrinsics,
        PerceptionParams(target_view_margin=float("inf"), map_every_n_frames=1),
        target_image=logo,
    )
    always.target_estimate = LOGO_CENTRE_W.copy()
    assert always.process(t, image, away).ms_target > 0


def test_target_search_window_follows_the_target(sequence):
    intrinsics, logo, frames = sequence
    # Searches on every 3rd frame: 25 on the sequence, enough windowed ones to count.
    params = PerceptionParams(target_every_n_frames=3, target_full_frame_every_n_searches=1)
    pipeline = PerceptionPipeline(intrinsics, params, target_image=logo)
    searches = []  # (diagnostics, window, true centre pixel)
    for t, image, X_WC in frames:
        diag = pipeline.process(t, image, X_WC)
        if diag.target_searched:
            p_C = (LOGO_CENTRE_W - X_WC[:3, 3]) @ X_WC[:3, :3]
            searches.append((diag, pipeline.last_target_roi, intrinsics.project(p_C[None])[0]))
    first = next(i for i, (d, _, _) in enumerate(searches) if d.target_detected)
    assert all(d.target_roi is False for d, _, _ in searches[: first + 1])
    pairs = zip(searches[first:-1], searches[first + 1 :], strict=True)
    for (previous, _, _), (diag, window, centre) in pairs:
        # Windowed exactly when the previous search found the target ...
        assert diag.target_roi == previous.target_detected
        if window is not None:
            # ... around where the target is, and smaller than the image.
            u0, v0, u1, v1 = window
            assert u0 < centre[0] < u1 and v0 < centre[1] < v1
            assert (u1 - u0) * (v1 - v0) < 0.6 * intrinsics.width * intrinsics.height
    # The target (~220 x 160 px) has 20-45 inliers for a threshold of 15: the windowed
    # searches find it about as often as the full frame (a window that missed the target
    # would find it in none).
    windowed = [d for d, window, _ in searches if window is not None]
    assert len(windowed) >= 8 and sum(d.target_detected for d in windowed) >= 0.4 * len(windowed)
    assert sum(d.target_detected for d, _, _ in searches) > 10
    assert np.linalg.norm(pipeline.target_estimate - LOGO_CENTRE_W) < 0.03

    # A miss (the target occluded) returns to the full frame at the next search.
    t_last, _, _ = frames[-1]
    _, image, X_WC = frames[66]  # a view in which both searches find the target

    def next_search(gray):
        nonlocal t_last
        while True:
            t_last += 1 / 30.0
            diag = pipeline.process(t_last, gray, X_WC)
            if diag.target_searched:
                return diag

    diag = next_search(image)
    if not diag.target_detected:
        diag = next_search(image)
    assert diag.target_detected
    diag = next_search(np.full_like(image, 90))
    assert diag.target_roi and not diag.target_detected
    diag = next_search(image)
    assert not diag.target_roi
    # target_roi_margin inf: always the full frame.
    full = PerceptionPipeline(
        intrinsics,
        PerceptionParams(
            target_every_n_frames=3,
            target_full_frame_every_n_searches=1,
            target_roi_margin=float("inf"),
        ),
        target_image=logo,
    )
    diagnostics = [full.process(t, image, X_WC) for t, image, X_WC in frames]
    assert not any(d.target_roi for d in diagnostics)
    assert sum(d.target_searched for d in diagnostics) == 25


def test_target_roi_margin_is_validated():
    from hapticnav.common.errors import ConfigError

    for bad in (-0.1, float("nan")):
        with pytest.raises(ConfigError, match=r"perception\.target_roi_margin: got"):
            PerceptionParams(target_roi_margin=bad).validate()


def test_a_matched_pair_whose_points_all_fail_the_filters_ends_the_step(sequence):
    intrinsics, _, frames = sequence
    results = {}
    for retry in (False, True):
        params = PerceptionParams(map_every_n_frames=1)
        # The wall spans heights 0-2.5 m: every point is "near the floor" and fails. (Not the
        # range: the matcher searches only the depths within it, so nothing would match.)
        params.triangulation.z_floor_min_m = 2.6
        params.keyframes.retry_after_filter_failure = retry
        pipeline = PerceptionPipeline(intrinsics, params)
        results[retry] = [pipeline.process(t, image, X_WC) for t, image, X_WC in frames[:40]]
        assert len(pipeline.map) == 0
    n_pairs = 0
    for without, with_retry in zip(results[False][20:], results[True][20:], strict=True):
        # No point seeds a depth prior: the updates alternate between a bootstrap pair, which
        # seeds nothing, and the candidate pairs, whose corners are searched along their
        # epipolar segments (at most ``search_max_corners`` of them).
        if without.failure.startswith("bootstrap pair"):
            assert with_retry.failure == without.failure == "bootstrap pair: no seed point"
            continue
        n_pairs += 1
        # The pair matched (inliers), its points were all rejected: the map is not updated;
        # without retry only the first candidate is matched, with it all three.
        for diag in (without, with_retry):
            assert diag.n_inliers > 0.5 * params.search_max_corners and not diag.map_updated
            assert diag.failure == "no triangulated point passed the filters"
        assert without.n_pairs_tried == 1 and with_retry.n_pairs_tried == 3
    assert n_pairs >= 9


def _closest_point(o1, d1, o2, d2):
    """Midpoint of the closest points of two rays."""
    w, b = o1 - o2, d1 @ d2
    s = (b * (d2 @ w) - (d1 @ w)) / (1 - b * b)
    t = ((d2 @ w) - b * (d1 @ w)) / (1 - b * b)
    return 0.5 * (o1 + s * d1 + o2 + t * d2)


#: Points on the striped wall of :func:`_striped_wall_views` (x = 3 m).
STRIPE_POINTS = np.array([[3.0, 0.03, 1.1], [3.0, 0.27, 1.4], [3.0, 0.13, 1.3]])


def _striped_wall_views(ys, seed):
    """The intrinsics and a keyframe from each ``y`` (m) of a wall of vertical stripes (period
    0.1 m, a random grey level per row) 3 m ahead, looking along +x."""
    from hapticnav.perception.keyframes import Keyframe

    intrinsics = CameraIntrinsics.from_fov()
    period_px, pixel = 20, 0.005  # 0.1 m
    u = np.arange(800)
    rows = np.random.default_rng(seed).integers(60, 200, size=(500, 1))
    stripes = 128 + 100 * np.sin(2 * np.pi * u / period_px)[None, :]
    texture = np.clip(0.6 * stripes + 0.4 * rows, 0, 255).astype(np.uint8)
    wall = TexturedPlane(texture, [3.0, 2.0, 2.5], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0], pixel)
    frames = {}
    for y in ys:
        X_WC = look_at([0.0, y, 1.25], [3.0, y, 1.25])
        image, _ = render_planes([wall], intrinsics, X_WC)
        frames[y] = Keyframe(time_s=y, gray=image, X_WC=X_WC)
    return intrinsics, frames


def _phantoms(first, second, points, shift_y_m):
    """Where each of ``points`` triangulates when ``second`` matches it to the point
    ``shift_y_m`` along the wall instead (a repetition of the texture)."""
    phantoms = []
    for p in points:
        o1, o2 = first.p_WC, second.p_WC
        d1 = (p - o1) / np.linalg.norm(p - o1)
        q = p + [0.0, shift_y_m, 0.0]
        d2 = (q - o2) / np.linalg.norm(q - o2)
        phantoms.append(_closest_point(o1, d1, o2, d2))
    return np.array(phantoms)


def test_third_view_rejects_a_match_to_the_next_repetition_of_a_texture():
    """A wall of vertical stripes (period 0.1 m) seen from y = 0.2 m (newest) and y = 0 m:
    a corner matched to the next stripe instead of its own triangulates, consistently with
    both views, in front of the wall. From the keyframe halfway (y = 0.1 m) the true point
    lands on the same stripe and the phantom half a period off: the check keeps the first
    and rejects the second."""
    ys = (0.0, 0.1, 0.2)
    intrinsics, frames = _striped_wall_views(ys, seed=0)
    pipeline = PerceptionPipeline(intrinsics, PerceptionParams())
    for y in ys:
        pipeline.keyframes.add(frames[y])
    first, second = frames[0.2], frames[0.0]
    phantoms = _phantoms(first, second, STRIPE_POINTS, 0.1)  # the next stripe
    assert np.all(phantoms[:, 0] < 2.5)  # 0.5 m or more in front of the wall
    keep = pipeline._third_view_consistent(first, second, np.concatenate((STRIPE_POINTS, phantoms)))
    np.testing.assert_array_equal(keep, [True, True, True, False, False, False])


def test_intermediate_views_reject_a_match_two_repetitions_away():
    """The same stripes, with keyframes every 0.05 m between y = 0 and y = 0.2 m. A corner
    matched to the stripe two periods away lands exactly one period off from the halfway
    keyframe, on a stripe again: the halfway view alone keeps that phantom. From the keyframes
    a quarter and three quarters of the way it lands half a period off, and the mean over the
    three views rejects it, while the true points stay."""
    ys = (0.0, 0.05, 0.1, 0.15, 0.2)
    intrinsics, frames = _striped_wall_views(ys, seed=1)
    first, second = frames[0.2], frames[0.0]
    phantoms = _phantoms(first, second, STRIPE_POINTS, 0.2)  # two stripes away
    points = np.concatenate((STRIPE_POINTS, phantoms))
    verdicts = {}
    for fractions in ([0.5], [0.25, 0.5, 0.75]):
        pipeline = PerceptionPipeline(intrinsics, PerceptionParams(third_view_fractions=fractions))
        for y in ys:
            pipeline.keyframes.add(frames[y])
        verdicts[len(fractions)] = pipeline._third_view_consistent(first, second, points)
    np.testing.assert_array_equal(verdicts[1], [True] * 6)
    np.testing.assert_array_equal(verdicts[3], [True, True, True, False, False, False])
    assert PerceptionParams().third_view_fractions == [0.25, 0.5, 0.75]


def test_third_view_parameters_are_validated():
    from hapticnav.common.errors import ConfigError

    with pytest.raises(ConfigError, match=r"perception\.third_view_min_ncc: got 2"):
        PerceptionParams(third_view_min_ncc=2.0).validate()
    with pytest.raises(ConfigError, match=r"perception\.third_view_patch_px: got 4"):
        PerceptionParams(third_view_patch_px=4).validate()
    with pytest.raises(ConfigError, match=r"perception\.third_view_fractions\[1\]: got 1"):
        PerceptionParams(third_view_fractions=[0.5, 1.0]).validate()
    with pytest.raises(ConfigError, match=r"perception\.third_view_fractions: got \[\]"):
        PerceptionParams(third_view_fractions=[]).validate()


def test_points_on_the_rooms_known_walls_are_not_mapped(sequence):
    """Given the room, the textured wall the camera maps is the room's +x wall: its points
    (within ``occupancy.wall_margin_m`` of it) are not mapped, while the target on it is still
    localised; the same wall standing 1 m inside a larger room is an obstacle and is mapped."""
    from hapticnav.perception.pipeline import inside_room

    intrinsics, logo, frames = sequence
    obstacles, estimates = {}, {}
    for name, size_x in (("wall", 2 * WALL_X_M), ("inside", 2 * WALL_X_M + 2.0)):
        pipeline = PerceptionPipeline(
            intrinsics, PerceptionParams(), target_image=logo, room_size_m=[size_x, 10.0, 3.0]
        )
        for t, image, X_WC in frames[:45]:
            pipeline.process(t, image, X_WC)
        pipeline.close()
        obstacles[name] = pipeline.map.counts()[CubeState.OBSTACLE]
        estimates[name] = pipeline.target_estimate
    assert obstacles["wall"] == 0 and obstacles["inside"] > 150
    for estimate in estimates.values():
        assert np.linalg.norm(estimate - LOGO_CENTRE_W) < 0.05
    points = np.array([[1.0, 0.0, 1.0], [2.35, 0.0, 1.0], [0.0, -4.9, 1.0], [0.0, 0.0, 2.9]])
    np.testing.assert_array_equal(
        inside_room(points, [5.0, 10.0, 3.0], 0.2), [True, False, False, False]
    )
    assert inside_room(points, [5.0, 10.0, 3.0], np.inf).all()
    with pytest.raises(ValueError, match="room_size_m"):
        PerceptionPipeline(intrinsics, room_size_m=[5.0, -1.0, 3.0])
    from hapticnav.common.errors import ConfigError
    from hapticnav.perception.occupancy import OccupancyParams

    with pytest.raises(ConfigError, match=r"occupancy\.wall_margin_m: got -0.1"):
        OccupancyParams(wall_margin_m=-0.1).validate()


def test_the_target_size_gives_ranges_and_the_estimate(sequence):
    """With the logo's physical size (320 x 240 px at 3 mm: 0.96 x 0.72 m) every ray carries a
    range from the detection's outline, within 3 % of the true distance, and the estimate is
    within 2 cm of the logo's centre."""
    intrinsics, logo, frames = sequence
    pipeline = PerceptionPipeline(
        intrinsics, PerceptionParams(), target_image=logo, target_size_m=(0.96, 0.72)
    )
    for t, image, X_WC in frames:
        pipeline.process(t, image, X_WC)
    origins, _ = pipeline.localizer.rays()
    ranges = pipeline.localizer.ranges()
    assert len(ranges) > 10 and np.all(np.isfinite(ranges))
    truth = np.linalg.norm(LOGO_CENTRE_W - origins, axis=1)
    assert np.median(np.abs(ranges / truth - 1.0)) < 0.03
    assert np.linalg.norm(pipeline.target_estimate - LOGO_CENTRE_W) < 0.02
    with pytest.raises(ValueError, match="target_size_m"):
        PerceptionPipeline(intrinsics, target_image=logo, target_size_m=(0.96, -1.0))


@pytest.mark.parametrize(
    ("field", "value", "allowed"),
    [
        ("map_every_n_frames", 0, "an integer >= 1"),
        ("target_full_frame_every_n_searches", 1.5, "an integer >= 1"),
        ("search_max_corners", -1, "an integer >= 0"),
        ("fill_max_edge_m", -0.1, "0 <= value"),
        ("fill_spacing_m", 0.0, "0 < value"),
        ("fill_max_incidence_deg", 95.0, "0 < value <= 90"),
    ],
)
def test_the_rate_and_search_bound_fields_give_one_line_errors(field, value, allowed):
    from hapticnav.common.errors import ConfigError

    params = PerceptionParams()
    setattr(params, field, value)  # as yaml_load_typed assigns it
    with pytest.raises(ConfigError) as error:
        params.validate("perception")
    assert str(error.value) == f"perception.{field}: got {value!r}; allowed: {allowed}"


def test_full_frame_searches_run_on_every_other_search_frame_until_the_target_is_found(sequence):
    intrinsics, logo, frames = sequence
    params = PerceptionParams()
    every, offset = params.target_every_n_frames, params.map_every_n_frames // 2
    search_frames = [i for i in range(len(frames)) if (i - offset) % every == 0]
    # A target that is not in the images: never tracked, so the full frame is searched on
    # every target_full_frame_every_n_searches-th search frame only.
    absent = PerceptionPipeline(intrinsics, params, target_image=random_logo(240, 320, seed=5))
    searched = [i for i, (t, g, X) in enumerate(frames) if absent.process(t, g, X).target_searched]
    n = params.target_full_frame_every_n_searches
    assert searched == search_frames[::n]
    # The target in view, its window always too large (a margin of 50 outlines): the full
    # frame is searched on every search frame after one that found it.
    near = PerceptionPipeline(
        intrinsics, PerceptionParams(target_roi_margin=50.0), target_image=logo
    )
    diagnostics = [near.process(t, g, X) for t, g, X in frames]
    assert not any(d.target_roi for d in diagnostics)
    for previous, current in zip(search_frames[:-1], search_frames[1:], strict=True):
        if diagnostics[previous].target_detected:
            assert diagnostics[current].target_searched
    assert sum(diagnostics[i].target_detected for i in search_frames) > 0.5 * len(search_frames)


def _yawed(X_WC, angle_rad):
    out = X_WC.copy()
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    out[:3, :3] = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ X_WC[:3, :3]
    return out


@pytest.mark.parametrize("weigh", [True, False])
def test_pairs_from_poses_the_odometry_is_unsure_of_map_no_wrong_cubes(sequence, weigh):
    """The first 30 frames with their true poses and the odometry's confident standard
    deviations (0.5 mm, 0.01 deg) map the wall; then the pose drifts in yaw (an IMU bias the
    filter does not model) to 2 deg, with an attitude standard deviation of the drift's size
    (what the odometry's innovations give, ``ErrorStateEkf.pose_sigma``). Weighed by it, the
    drifting pairs map no cube off the wall; trusted, they map a phantom wall at the wrong
    depth."""
    intrinsics, _, frames = sequence
    params = PerceptionParams()
    params.triangulation.pose_uncertainty = weigh
    pipeline = PerceptionPipeline(intrinsics, params)
    ys, zs = np.meshgrid(np.arange(-2.5, 2.5, 0.02), np.arange(0.0, 2.5, 0.02))
    wall_points = np.column_stack((np.full(ys.size, WALL_X_M), ys.ravel(), zs.ravel()))
    wall = surface_cubes(wall_points, 0.1)
    start, end = 30, len(frames) - 1
    refused = 0
    for i, (t, image, X_WC) in enumerate(frames):
        error = np.radians(2.0) * max(i - start, 0) / (end - start)
        sigma = (0.0005, max(np.radians(0.01), error))
        refused += pipeline.process(t, image, _yawed(X_WC, error), sigma).n_pose_refused
        if i == start - 1:
            confident = pipeline.map.counts()[CubeState.OBSTACLE]
            assert confident > 200 and map_precision_recall(pipeline.map, wall)[0] == 1.0
    precision, _ = map_precision_recall(pipeline.map, wall)
    if weigh:
        assert precision == 1.0 and refused > 1000
    else:
        assert precision < 0.7 and refused == 0


FAR_WALL_X_M = 4.6


@pytest.fixture(scope="module")
def far_wall_sweep():
    """A sideways sweep (1 cm a frame) in front of a wall 4.6 m away: beyond the reach of the
    15-20 cm pairs (a point's expected range error there exceeds a cube)."""
    intrinsics = CameraIntrinsics.from_fov()
    wall = wall_plane(
        x_m=FAR_WALL_X_M, y_range_m=(-3.0, 3.0), z_range_m=(0.0, 2.5), seed=5, pixel_size_m=0.01
    )
    frames = []
    for i in range(60):
        p_WC = np.array([0.0, -0.3 + 0.01 * i, 1.2])
        X_WC = look_at(p_WC, [FAR_WALL_X_M, p_WC[1], 1.2])
        frames.append((i / 30.0, render_planes([wall], intrinsics, X_WC)[0], X_WC))
    return intrinsics, frames


@pytest.mark.parametrize("long_baseline_m", [0.0, 0.3])
def test_a_far_surface_is_mapped_by_long_pairs(far_wall_sweep, long_baseline_m):
    intrinsics, frames = far_wall_sweep
    params = PerceptionParams()
    params.keyframes.long_baseline_m = long_baseline_m
    pipeline = PerceptionPipeline(intrinsics, params)
    diagnostics = [pipeline.process(t, image, X_WC) for t, image, X_WC in frames]
    obstacles = pipeline.map.centers(CubeState.OBSTACLE)
    long_pairs = [d for d in diagnostics if d.long_pair]
    if long_baseline_m == 0:
        # The short pairs refuse the wall's points for their expected error: no map.
        assert not long_pairs and len(obstacles) < 10
        return
    # The short pairs' refusals bring long pairs (>= 30 cm), which map the wall; never two
    # long pairs in a row.
    assert long_pairs and all(d.baseline_m >= 0.3 for d in long_pairs if d.map_updated)
    updates = [d for d in diagnostics if d.n_pairs_tried]
    assert not any(a.long_pair and b.long_pair for a, b in zip(updates, updates[1:], strict=False))
    assert len(obstacles) > 100
    assert np.mean(np.abs(obstacles[:, 0] - FAR_WALL_X_M) < 0.1 + 1e-9) > 0.95


NEAR_WALL_X_M = 2.0


@pytest.mark.parametrize("fill_max_edge_m", [0.0, 0.4])
def test_a_far_surface_behind_a_near_one_is_mapped(fill_max_edge_m):
    # A near wall fills part of the view; the far wall's points are refused by the short
    # pairs as too uncertain. They still seed the depth prior, so the long pair's LK starts
    # on the far wall (the near points' median depth would start it ~45 px off at 0.3 m) and
    # maps it; without them no far cube was mapped. Meshed (0.4 m, the default), the
    # triangles from near points to far ones are 2.6 m long and left out: nothing between.
    intrinsics = CameraIntrinsics.from_fov()
    far = wall_plane(
        x_m=FAR_WALL_X_M, y_range_m=(-3.0, 3.0), z_range_m=(0.0, 2.5), seed=5, pixel_size_m=0.01
    )
    near = wall_plane(x_m=NEAR_WALL_X_M, y_range_m=(0.3, 2.0), z_range_m=(0.0, 2.5), seed=7)
    params = PerceptionParams()
    params.fill_max_edge_m = fill_max_edge_m
    pipeline = PerceptionPipeline(intrinsics, params)
    for i in range(60):
        p_WC = np.array([0.0, -0.3 + 0.01 * i, 1.2])
        X_WC = look_at(p_WC, [FAR_WALL_X_M, p_WC[1], 1.2])
        pipeline.process(i / 30.0, render_planes([far, near], intrinsics, X_WC)[0], X_WC)
    obstacles = pipeline.map.centers(CubeState.OBSTACLE)
    on_near = np.abs(obstacles[:, 0] - NEAR_WALL_X_M) <= 0.1 + 1e-9
    on_far = np.abs(obstacles[:, 0] - FAR_WALL_X_M) <= 0.1 + 1e-9
    assert np.count_nonzero(on_near) > 100
    assert np.count_nonzero(on_far) > 40
    assert np.all(on_near | on_far)


def test_the_first_pair_is_a_bootstrap_update_and_the_next_one_maps(sequence):
    # No triangulated point in view: the first update is the short-baseline bootstrap pair,
    # over its two frames like any update; it inserts nothing, and seeds the next update's
    # depth prior, which then maps.
    intrinsics, _, frames = sequence
    pipeline = PerceptionPipeline(intrinsics)
    diagnostics = [pipeline.process(t, image, X_WC) for t, image, X_WC in frames[:30]]
    done = next(i for i, d in enumerate(diagnostics) if d.n_pairs_tried)
    bootstrap = diagnostics[done]
    assert bootstrap.bootstrapped and not bootstrap.map_updated and bootstrap.n_counted == 0
    assert diagnostics[done - 1].n_corners and diagnostics[done - 1].n_depth_prior == 0
    assert bootstrap.n_inliers >= 0.5 * pipeline.params.search_max_corners
    start = next(i for i in range(done, len(diagnostics)) if diagnostics[i].n_corners)
    assert diagnostics[start].n_depth_prior > 0  # the others get the median of those
    assert diagnostics[start + 1].map_updated and diagnostics[start + 1].n_points > 150


def test_the_forward_tracks_triangulated_ahead_give_the_same_map(sequence, monkeypatch):
    # The mapped frame triangulates and filters every forward track and samples their
    # patches in the newest keyframe; the next frame takes its matches' points from those
    # rows. The map is the one of triangulating the matches themselves, to the bit.
    intrinsics, _, frames = sequence

    def run():
        pipeline = PerceptionPipeline(intrinsics)
        diagnostics = [pipeline.process(t, image, X_WC) for t, image, X_WC in frames[:45]]
        for d in diagnostics:
            d.ms_corners = d.ms_matching = d.ms_target = d.ms_total = 0.0
        return pipeline, diagnostics

    ahead, ahead_diagnostics = run()
    monkeypatch.setattr(PerceptionPipeline, "_triangulate_tracks", lambda *args: None)
    direct, direct_diagnostics = run()
    assert ahead_diagnostics == direct_diagnostics
    assert sum(d.map_updated for d in ahead_diagnostics) > 12
    assert ahead.map.counts()[CubeState.OBSTACLE] > 100
    for name in ("_codes", "_count", "_time", "_state"):
        assert np.array_equal(getattr(ahead.map, name), getattr(direct.map, name)), name


@pytest.fixture(scope="module")
def sparse_wall_sweep():
    """A sideways sweep in front of a wall 2.5 m away painted with a few flat-colour shapes:
    corners only where shapes meet, tens of pixels apart."""
    intrinsics = CameraIntrinsics.from_fov()
    wall = picture_plane(
        x_m=WALL_X_M, top_left_yz_m=(2.0, 2.4), size_px=(480, 800), seed=4, n_shapes=25
    )
    frames = []
    for i in range(60):
        p_WC = np.array([0.0, -0.3 + 0.01 * i, 1.2])
        X_WC = look_at(p_WC, [WALL_X_M, p_WC[1], 1.2])
        frames.append((i / 30.0, render_planes([wall], intrinsics, X_WC)[0], X_WC))
    return intrinsics, frames


def _wall_map(frames, intrinsics, fill_max_edge_m):
    params = PerceptionParams()
    params.fill_max_edge_m = fill_max_edge_m
    pipeline = PerceptionPipeline(intrinsics, params)
    triangles = sum(pipeline.process(t, image, X_WC).n_mesh_triangles for t, image, X_WC in frames)
    pipeline.close()
    return pipeline.map.centers(CubeState.OBSTACLE), triangles


def test_the_mesh_fills_a_sparsely_textured_wall_and_nothing_off_it(sparse_wall_sweep):
    intrinsics, frames = sparse_wall_sweep
    points_only, no_triangle = _wall_map(frames, intrinsics, 0.0)
    meshed, triangles = _wall_map(frames, intrinsics, 0.4)
    for obstacles in (points_only, meshed):
        assert np.all(np.abs(obstacles[:, 0] - WALL_X_M) <= 0.1 + 1e-9)
    assert len(points_only) > 20 and len(meshed) > 2 * len(points_only)
    assert no_triangle == 0 and triangles > 100
