"""Procedural rooms: ``hapticnav scenario generate`` writes valid, reproducible scenarios whose
layout and operator schedule meet the generator's promises."""

import math

import cv2
import numpy as np
import pytest

from hapticnav.cli import main
from hapticnav.common.errors import ConfigError
from hapticnav.config.scenario import load_scenario
from hapticnav.world.generate import RoomRanges, generate_room, photographs

SEEDS = range(12)


@pytest.fixture(scope="module")
def images():
    return photographs()


def _footprint_gap(a, b):
    """Exact horizontal gap between two obstacle footprints, by dense sampling of a's
    outline against b's distance (m)."""
    from hapticnav.world.generate import _footprint_distance

    if a.shape == "cylinder":
        angle = np.linspace(0, 2 * math.pi, 720, endpoint=False)
        outline = np.stack([np.cos(angle), np.sin(angle)], 1) * a.radius_m + a.position_m[:2]
    else:
        sx, sy = a.size_m[0] / 2, a.size_m[1] / 2
        u = np.linspace(-1, 1, 200)
        outline = np.concatenate(
            [np.stack([u * sx, np.full_like(u, s * sy)], 1) for s in (-1, 1)]
            + [np.stack([np.full_like(u, s * sx), u * sy], 1) for s in (-1, 1)]
        ) + np.asarray(a.position_m[:2])
    as_dict = {
        "shape": b.shape,
        "position_m": b.position_m,
        "radius_m": getattr(b, "radius_m", 0.0),
        "size_m": getattr(b, "size_m", [0.0, 0.0, 0.0]),
    }
    return min(_footprint_distance(p, as_dict) for p in outline)


def test_same_seed_same_room_and_seeds_differ(images):
    a, _ = generate_room(3, images=images)
    b, _ = generate_room(3, images=images)
    c, _ = generate_room(4, images=images)
    assert a == b
    assert a != c


@pytest.mark.parametrize("obstacles", [1, 3, 5])
def test_written_rooms_are_valid_and_keep_their_promises(obstacles, tmp_path):
    ranges = RoomRanges()
    alpha = 12.5
    for seed in SEEDS:
        out = tmp_path / f"seed{seed}.yaml"
        assert main(["scenario", "generate", "--seed", str(seed), "--obstacles",
                     str(obstacles), "--out", str(out)]) == 0  # fmt: skip
        sc = load_scenario(out)  # valid (textures exist, obstacles inside the room, ...)
        length, width, height = sc.room.size_m
        assert ranges.length_m[0] <= length <= ranges.length_m[1]
        assert ranges.width_m[0] <= width <= ranges.width_m[1]
        assert ranges.height_m[0] <= height <= ranges.height_m[1]
        assert len(sc.obstacles) == obstacles
        assert {o.shape for o in sc.obstacles} == (
            {"box", "cylinder"} if obstacles > 1 else {sc.obstacles[0].shape}
        )
        start = np.asarray(sc.vehicle.initial_position_m)
        for i, a in enumerate(sc.obstacles):
            half_x = a.radius_m if a.shape == "cylinder" else a.size_m[0] / 2
            assert a.position_m[0] - half_x >= start[0] + ranges.start_clearance_m - 1e-9
            for b in sc.obstacles[i + 1 :]:
                assert _footprint_gap(a, b) >= ranges.min_gap_m - 0.01
            # Taller than the flight altitude (the camera sees a face, not a top).
            assert a.position_m[2] * 2 > ranges.altitude_m + 0.5
        # Target photograph on the +x wall, not used by any obstacle.
        assert sc.target.position_m[0] == pytest.approx(length / 2, abs=0.02)
        assert sc.target.image not in {o.texture for o in sc.obstacles}
        # The four periods: take-off + inspection until 29.5 s, hover hands off until 33 s,
        # piloted until 40.5 s, then no segment (hands off).
        segs = sc.operator.segments
        assert segs[0].t_start_s == 0.5 and segs[-1].t_end_s == 40.5
        hover = next(s for s in segs if not s.hand_on)
        assert (hover.t_start_s, hover.t_end_s) == (29.5, 33.0)
        # Rate control: the planned piloted leg ends 3-4 m from the target; the inspection
        # has a sideways (parallax) pass.
        p = start[:2].copy()
        for s in segs:
            if s.hand_on:
                p = p + alpha * np.asarray(s.p_des_start_m[:2]) * (s.t_end_s - s.t_start_s)
        to_target = np.asarray(sc.target.position_m[:2]) - p
        assert 3.0 <= np.linalg.norm(to_target) <= 4.0
        # ... with the target within the bearing limit of the camera's axis (+x) ...
        bearing = np.degrees(np.arctan2(abs(to_target[1]), to_target[0]))
        assert bearing <= ranges.approach_bearing_max_deg + 1e-6
        # ... and the plate keeps the photograph's aspect, 1 m on its longer side.
        image = cv2.imread(str(sc.path(sc.target.image)))
        w, h = sc.target.size_m
        assert max(w, h) == pytest.approx(ranges.target_size_m)
        assert w / h == pytest.approx(image.shape[1] / image.shape[0], rel=0.01)
        inspection = [s for s in segs if s.hand_on and s.t_end_s <= 29.5 and s.t_start_s >= 4]
        sideways = max(abs(s.p_des_start_m[1]) * (s.t_end_s - s.t_start_s) for s in inspection)
        assert alpha * sideways > 1.0
        # Every hand target is inside the master's 80 mm workspace.
        assert max(np.linalg.norm(s.p_des_start_m) for s in segs) < 0.08


def test_a_folder_of_photographs_is_used(tmp_path, images):
    folder = tmp_path / "photos"
    folder.mkdir()
    for src in images[:3]:
        (folder / src.name).write_bytes(src.read_bytes())
    data, _ = generate_room(0, obstacles=2, images=photographs(folder))
    used = {data["target"]["image"]} | {o["texture"] for o in data["obstacles"]}
    assert used <= {str(p) for p in sorted(folder.iterdir())}


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--seed", "-1"], "--seed: got -1"),
        (["--seed", "0", "--obstacles", "9"], "--obstacles: got 9"),
        # More than 5 does not fit every room the generator draws (docs/faults.md).
        (
            ["--seed", "7", "--obstacles", "6"],
            "--obstacles: got 6; allowed: an integer 0 <= K <= 5",
        ),  # noqa: E501
        (["--seed", "0", "--out", "room.txt"], "--out: got 'room.txt'"),
        (["--seed", "0", "--textures", "/no/such/folder"], "--textures: got '/no/such/folder'"),
    ],
)
def test_bad_arguments_are_one_line_errors(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["scenario", "generate", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err


def test_the_target_is_a_photograph_the_detector_can_identify(tmp_path, images):
    # Smooth pictures (gradients: no keypoint) mixed with the photographs: every seed's target
    # is one the detector finds keypoints in, and a set of smooth pictures alone is refused.
    plain = []
    for i in range(3):
        path = tmp_path / f"plain{i}.png"
        gradient = np.tile(np.linspace(40 + 20 * i, 220, 320).astype(np.uint8), (240, 1))
        cv2.imwrite(str(path), cv2.merge([gradient] * 3))
        plain.append(path)
    mixed = plain + list(images[:2])
    targets = {generate_room(seed, images=mixed)[0]["target"]["image"] for seed in SEEDS}
    assert targets and targets <= {str(p) for p in images[:2]}
    textures = {
        ob["texture"] for seed in SEEDS for ob in generate_room(seed, images=mixed)[0]["obstacles"]
    }
    assert textures & {str(p) for p in plain}  # smooth pictures still texture obstacles
    with pytest.raises(ConfigError, match="--textures.*none of which the target detector"):
        generate_room(0, images=plain)


def test_too_few_photographs(tmp_path, images):
    folder = tmp_path / "one"
    folder.mkdir()
    (folder / images[0].name).write_bytes(images[0].read_bytes())
    with pytest.raises(ConfigError, match="at least 2 images"):
        photographs(folder)


def test_the_most_obstacles_allowed_are_placed_for_every_seed(images):
    """K = MAX_GENERATED_OBSTACLES is placed for each seed, well within the layouts drawn (a
    bound on the work, not a time)."""
    from hapticnav.world.generate import MAX_GENERATED_OBSTACLES

    for seed in (0, 7, 11, 23):
        data, summary = generate_room(seed, obstacles=MAX_GENERATED_OBSTACLES, images=images)
        assert len(data["obstacles"]) == MAX_GENERATED_OBSTACLES
        assert summary["attempts"] <= 250, (seed, summary["attempts"])
