"""Procedural rooms (no Drake import): a random room, obstacles, textures, target and an
operator schedule of the paper's four periods, as scenario data.

:func:`generate_room` draws, from one seed:

- the room: ``x`` length, ``y`` width and height within :class:`RoomRanges`;
- ``K`` obstacles, boxes and cylinders alternating from a random first shape, each taller than
  the flight altitude, placed by rejection sampling so that their footprints keep
  ``min_gap_m`` from each other and from the walls, stay ``start_clearance_m`` ahead of the
  start, and stay ``target_clearance_m`` from the point where the vehicle stops in front of the
  target;
- textures: one photograph per obstacle and a different one as the target (one the target
  detector can identify: enough keypoints), from the given
  image list (:func:`photographs` finds the real photographs shipped inside scikit-image's
  wheel, or any folder's);
- the target plate on the ``+x`` wall;
- the operator's schedule, derived from the layout with the master's gain
  ``alpha = v_max / p_max`` (rate control: a hand held at ``p`` asks for ``alpha p``):
  take-off to the flight altitude; the inspection (a leg to a line ``inspection_standoff_m``
  before the nearest obstacle's front face, then a sideways pass across the obstacles' width:
  the camera looks along +x, so sideways motion gives the map its parallax); a hover with
  hands off outside the target's attractive area; a piloted leg to a point
  ``approach_distance_m`` from the target (3-4 m) chosen so that the straight legs keep clear
  of every obstacle, flown on (as the default scenario's) while the target's pull is not yet
  felt; then hands off (the field alone finishes).

``K`` is at most :data:`MAX_GENERATED_OBSTACLES` (5): what the default ranges place for every
seed measured.

A layout whose schedule cannot be made clear is redrawn (a finite number of attempts, then a
``ValueError`` naming the seed). The result is a plain ``dict`` in the scenario's YAML layout,
each obstacle a mapping whose ``_tag`` is its shape (``"!Box"``, ``"!Cylinder"``: Drake's
plain YAML data of a tagged variant); :func:`hapticnav.common.yaml12.yaml_dump` writes it and
:func:`hapticnav.config.scenario.load_scenario` validates it.
"""

import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from hapticnav.common.errors import ConfigError, check_positive, check_range, check_vector, dotted
from hapticnav.common.yaml12 import TAG_KEY
from hapticnav.perception.target_detector import (
    MIN_TARGET_KEYPOINTS,
    TargetDetector,
    TargetTextureError,
)
from hapticnav.teleop.operator_model import PILOTED_MAX_EXTENSION_S, PILOTED_UNTIL_PULL_N

#: The YAML tag of each obstacle shape (the scenario's Box | Cylinder variants).
OBSTACLE_TAGS = {"box": "Box", "cylinder": "Cylinder"}
#: The most obstacles :func:`generate_room` places: with the default :class:`RoomRanges`
#: (rooms 8-11 x 6-9 m, 1 m gaps, a 1.2 m clear approach) 5 fit every room it draws well within
#: its budget of layouts (``tests/test_generate.py`` bounds the layouts it takes), while 6 and
#: more do not fit every room. A larger K would need larger rooms.
MAX_GENERATED_OBSTACLES = 5
#: Image suffixes a texture folder may hold.
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
#: The colour photographs of real scenes inside scikit-image's wheel (``skimage/data``; no
#: download): cameraman, astronaut, coffee cup, cat, rocket, motorcycle, coins, bricks, grass,
#: gravel.
SKIMAGE_PHOTOGRAPHS = (
    "astronaut.png",
    "brick.png",
    "camera.png",
    "chelsea.png",
    "coffee.png",
    "coins.png",
    "grass.png",
    "gravel.png",
    "motorcycle_left.png",
    "rocket.jpg",
)


@dataclass
class RoomRanges:
    """The ranges a generated room is drawn from."""

    # Room length along x (the camera's direction at the start), m.
    length_m: list[float] = field(default_factory=lambda: [8.0, 11.0])
    # Room width along y, m.
    width_m: list[float] = field(default_factory=lambda: [6.0, 9.0])
    # Room height, m.
    height_m: list[float] = field(default_factory=lambda: [2.8, 3.5])
    # Box footprint edge and height, m.
    box_edge_m: list[float] = field(default_factory=lambda: [0.5, 1.0])
    box_height_m: list[float] = field(default_factory=lambda: [1.8, 2.6])
    # Cylinder radius and length, m.
    cylinder_radius_m: list[float] = field(default_factory=lambda: [0.2, 0.4])
    cylinder_length_m: list[float] = field(default_factory=lambda: [2.0, 2.6])
    # Smallest gap between two obstacles' footprints, and between a footprint and a wall, m
    # (the vehicle is 0.5 m wide).
    min_gap_m: float = 1.0
    # The obstacles' footprints start this far ahead (+x) of the start position, m.
    start_clearance_m: float = 3.0
    # Smallest distance from a footprint to the target's stop point, m.
    target_clearance_m: float = 1.5
    # Flight altitude, m.
    altitude_m: float = 1.2
    # Distance of the start from the -x wall, m.
    start_from_wall_m: float = 1.0
    # The inspection line lies this far before the nearest front face, m.
    inspection_standoff_m: float = 2.0
    # The piloted leg ends this far from the target, m (the paper's 3-4 m).
    approach_distance_m: list[float] = field(default_factory=lambda: [3.2, 3.8])
    # The piloted leg ends with the target at most this far off the camera's axis (the
    # vehicle faces +x; the paper's camera sees 71 deg across): the operator lets go with the
    # target in view, which the field needs to pull the vehicle to it.
    approach_bearing_max_deg: float = 25.0
    # A straight leg of the schedule keeps at least this clearance from every footprint, m.
    leg_clearance_m: float = 1.2
    # The hover point is at least this far from the target (its attractive area is ~4.5 m).
    hover_distance_m: float = 4.8
    # Target plate's longer edge, m (the other follows the photograph's aspect).
    target_size_m: float = 1.0
    # Stop distance in front of the target (the vision force's safety distance t_s), m.
    stop_distance_m: float = 0.5

    def validate(self, prefix: str = "generate") -> None:
        """Each range is ``[low, high]`` with ``0 < low <= high``; raises ConfigError naming
        ``prefix.field[i]``."""
        for name in (
            "length_m",
            "width_m",
            "height_m",
            "box_edge_m",
            "box_height_m",
            "cylinder_radius_m",
            "cylinder_length_m",
            "approach_distance_m",
        ):
            check_vector(dotted(prefix, name), getattr(self, name), 2)
            low, high = getattr(self, name)
            check_positive(f"{dotted(prefix, name)}[0]", low)
            check_range(f"{dotted(prefix, name)}[1]", high, low, 1e3)
        check_range(
            dotted(prefix, "approach_bearing_max_deg"), self.approach_bearing_max_deg, 0.0, 80.0
        )


def photographs(folder: str | Path | None = None) -> list[Path]:
    """The candidate texture photographs: the image files of ``folder`` (sorted), or the
    colour photographs shipped inside scikit-image (:data:`SKIMAGE_PHOTOGRAPHS`).

    Raises:
        ConfigError: no such folder, fewer than 2 images, or scikit-image not installed.
    """
    if folder is not None:
        path = Path(folder)
        if not path.is_dir():
            raise ConfigError(f"--textures: got {str(folder)!r}; allowed: an existing folder")
        images = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if len(images) < 2:
            raise ConfigError(
                f"--textures: got {str(folder)!r} with {len(images)} image(s); allowed: a "
                f"folder with at least 2 images ({', '.join(IMAGE_SUFFIXES)})"
            )
        return images
    try:
        import skimage.data  # noqa: PLC0415 - optional: only for the default photographs
    except ImportError:
        raise ConfigError(
            "--textures: not given and scikit-image is not installed; allowed: a folder of "
            "photographs, or pip install scikit-image (its wheel ships the default photographs)"
        ) from None
    root = Path(skimage.data.__file__).parent
    images = [root / name for name in SKIMAGE_PHOTOGRAPHS if (root / name).is_file()]
    if len(images) < 2:
        raise ConfigError(
            f"--textures: scikit-image at {root} ships {len(images)} of the photographs "
            f"{list(SKIMAGE_PHOTOGRAPHS)}; allowed: a folder of photographs instead"
        )
    return images


def _identifiable(image_path) -> bool:
    """Whether the target detector (default settings) finds enough keypoints in the
    photograph to identify it as the target."""
    gray = cv2.imread(str(image_path), cv2.IMREAD_GRAYSCALE)
    if gray is None:
        return False
    try:
        TargetDetector(gray)
    except TargetTextureError:
        return False
    return True


def _plate_size_m(image_path, longer_m: float) -> list[float]:
    """(width, height) m of a plate showing the photograph undistorted, its longer side
    ``longer_m``."""
    image = cv2.imread(str(image_path), cv2.IMREAD_UNCHANGED)
    if image is None or image.size == 0:
        raise ConfigError(f"--textures: {str(image_path)!r} is not a readable image")
    height, width = image.shape[:2]
    scale = longer_m / max(width, height)
    return [round(width * scale, 3), round(height * scale, 3)]


def _footprint_distance(p, obstacle) -> float:
    """Horizontal distance from the point ``p`` (2) to an obstacle's footprint, m."""
    c = obstacle["position_m"]
    dx, dy = abs(float(p[0]) - c[0]), abs(float(p[1]) - c[1])
    if obstacle["shape"] == "cylinder":
        return max(math.hypot(dx, dy) - obstacle["radius_m"], 0.0)
    size = obstacle["size_m"]
    return math.hypot(max(dx - 0.5 * size[0], 0.0), max(dy - 0.5 * size[1], 0.0))


def _half_xy(obstacle) -> np.ndarray:
    if obstacle["shape"] == "cylinder":
        return np.full(2, obstacle["radius_m"])
    return 0.5 * np.asarray(obstacle["size_m"][:2])


def _footprint_distances(points, obstacle) -> np.ndarray:
    """:func:`_footprint_distance` of each of ``points`` (N, 2), m."""
    offset = np.abs(np.asarray(points, float) - np.asarray(obstacle["position_m"][:2]))
    if obstacle["shape"] == "cylinder":
        return np.maximum(np.linalg.norm(offset, axis=1) - obstacle["radius_m"], 0.0)
    return np.linalg.norm(np.maximum(offset - _half_xy(obstacle), 0.0), axis=1)


def _segment_clearance(a, b, obstacles, step_m: float = 0.05) -> float:
    """Smallest footprint distance along the segment ``a -> b`` (2 each), sampled every
    ``step_m``, m."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    n = max(int(math.ceil(np.linalg.norm(b - a) / step_m)), 1)
    points = a + np.linspace(0.0, 1.0, n + 1)[:, None] * (b - a)
    if not obstacles:
        return math.inf
    return float(min(_footprint_distances(points, ob).min() for ob in obstacles))


def _place_obstacles(rng, k, room, start, stop, ranges: RoomRanges):
    half = 0.5 * np.asarray(room[:2])
    obstacles = []
    first_box = bool(rng.integers(0, 2))
    for i in range(k):
        is_box = (i % 2 == 0) == first_box
        for _ in range(200):
            if is_box:
                edge = rng.uniform(*ranges.box_edge_m, size=2)
                height = float(rng.uniform(*ranges.box_height_m))
                ob = {
                    "shape": "box",
                    "size_m": [float(edge[0]), float(edge[1]), height],
                    "position_m": [0.0, 0.0, 0.5 * height],
                }
            else:
                length = float(rng.uniform(*ranges.cylinder_length_m))
                ob = {
                    "shape": "cylinder",
                    "radius_m": float(rng.uniform(*ranges.cylinder_radius_m)),
                    "length_m": length,
                    "position_m": [0.0, 0.0, 0.5 * length],
                }
            h = _half_xy(ob)
            lo = np.array(
                [start[0] + ranges.start_clearance_m + h[0], -half[1] + ranges.min_gap_m + h[1]]
            )
            hi = half - ranges.min_gap_m - h
            if np.any(hi <= lo):
                continue
            xy = rng.uniform(lo, hi)
            ob["position_m"][:2] = [float(xy[0]), float(xy[1])]
            if _footprint_distance(stop, ob) < ranges.target_clearance_m:
                continue
            if any(_footprint_gap(ob, other) < ranges.min_gap_m for other in obstacles):
                continue
            obstacles.append(ob)
            break
        else:
            return None
    return obstacles


def _footprint_gap(a, b) -> float:
    """A lower bound of the horizontal gap between two footprints (boxes as their bounding
    circles' inner rectangles are treated exactly; cylinders as circles), m."""
    pa, pb = a["position_m"], b["position_m"]
    if a["shape"] == "cylinder" and b["shape"] == "cylinder":
        return math.hypot(pa[0] - pb[0], pa[1] - pb[1]) - a["radius_m"] - b["radius_m"]
    if a["shape"] == "cylinder":
        a, b = b, a
    if b["shape"] == "cylinder":
        return _footprint_distance(b["position_m"], a) - b["radius_m"]
    ha, hb = a["size_m"], b["size_m"]
    gx = abs(pa[0] - pb[0]) - 0.5 * ha[0] - 0.5 * hb[0]
    gy = abs(pa[1] - pb[1]) - 0.5 * ha[1] - 0.5 * hb[1]
    return math.hypot(max(gx, 0.0), max(gy, 0.0)) if gx > 0 or gy > 0 else max(gx, gy)


def _segments(waypoints, goal_directed_last: bool = False):
    """Operator segments from ``(t0, t1, hand_on, haptic_on, p_des)`` tuples; with
    ``goal_directed_last`` the last one (the piloted leg) goes on until the target's pull is
    felt, as the default scenario's
    (:data:`hapticnav.teleop.operator_model.PILOTED_UNTIL_PULL_N`)."""
    out = []
    for t0, t1, hand_on, haptic_on, p in waypoints:
        p = [round(float(v), 5) for v in p]
        out.append(
            {
                "t_start_s": round(float(t0), 3),
                "t_end_s": round(float(t1), 3),
                "hand_on": bool(hand_on),
                "haptic_on": bool(haptic_on),
                "p_des_start_m": p,
                "p_des_end_m": p,
            }
        )
    if goal_directed_last and out:
        out[-1]["until_pull_N"] = PILOTED_UNTIL_PULL_N
        out[-1]["max_extension_s"] = PILOTED_MAX_EXTENSION_S
    return out


def _schedule(rng, room, start, target, obstacles, ranges: RoomRanges, alpha: float):
    """The four periods, or None when no clear schedule exists for this layout."""
    half = 0.5 * np.asarray(room[:2])
    fronts = [ob["position_m"][0] - _half_xy(ob)[0] for ob in obstacles] or [half[0] - 3.0]
    x_insp = min(fronts) - ranges.inspection_standoff_m
    if x_insp < start[0] + 0.3:
        return None
    y_lo = min([ob["position_m"][1] - _half_xy(ob)[1] for ob in obstacles] or [-1.0]) - 0.5
    y_hi = max([ob["position_m"][1] + _half_xy(ob)[1] for ob in obstacles] or [1.0]) + 0.5
    y_margin = half[1] - 0.9
    y_lo, y_hi = max(y_lo, -y_margin), min(y_hi, y_margin)
    target_xy = np.asarray(target[:2])
    stop_xy = target_xy - np.array([ranges.stop_distance_m, 0.0])
    best = None
    for y_a, y_b in ((y_lo, y_hi), (y_hi, y_lo)):
        hover = np.array([x_insp, y_b])
        if np.linalg.norm(hover - target_xy) < ranges.hover_distance_m:
            continue
        for _ in range(60):
            r = rng.uniform(*ranges.approach_distance_m)
            bearing = math.radians(ranges.approach_bearing_max_deg)
            angle = rng.uniform(-bearing, bearing)
            p3 = target_xy - r * np.array([math.cos(angle), math.sin(angle)])
            if np.any(np.abs(p3) > half - 0.9):
                continue
            c1 = _segment_clearance(hover, p3, obstacles)
            c2 = _segment_clearance(p3, stop_xy, obstacles)
            score = min(c1, c2)
            if c1 >= ranges.leg_clearance_m and (best is None or score > best[0]):
                best = (score, y_a, y_b, p3)
    if best is None:
        return None
    _, y_a, y_b, p3 = best
    z_hand = (ranges.altitude_m - start[2]) / 3.5 / alpha
    t = 4.0
    legs = []
    # Inspection, 4 - 29.5 s: to (x_insp, y_a), then the sideways pass to y_b.
    p_start = np.asarray(start[:2])
    a = np.array([x_insp, y_a])
    d1, d2 = float(np.linalg.norm(a - p_start)), abs(y_b - y_a)
    duration = 25.5
    t1 = duration * d1 / (d1 + d2) if d1 + d2 > 0 else 0.5 * duration
    t1 = min(max(t1, 4.0), duration - 8.0)
    v1 = (a - p_start) / t1
    v2 = np.array([0.0, (y_b - y_a) / (duration - t1)])
    if max(np.linalg.norm(v1), np.linalg.norm(v2)) > 0.45:
        return None
    legs.append((t, t + t1, True, True, [*(v1 / alpha), 0.0]))
    legs.append((t + t1, 29.5, True, True, [*(v2 / alpha), 0.0]))
    # Hover, hands and haptics off, 29.5 - 33 s.
    legs.append((29.5, 33.0, False, False, [0.0, 0.0, 0.0]))
    # Piloted, 33 - 40.5 s, to p3 (3-4 m from the target).
    v3 = (p3 - np.array([x_insp, y_b])) / 7.5
    if np.linalg.norm(v3) > 0.6:
        return None
    legs.append((33.0, 40.5, True, True, [*(v3 / alpha), 0.0]))
    segments = _segments([(0.5, 4.0, True, True, [0.0, 0.0, z_hand])] + legs, True)
    return segments, {"inspection_x_m": x_insp, "pass_y_m": [y_a, y_b], "approach_end_m": p3}


def generate_room(
    seed: int,
    *,
    obstacles: int = 3,
    images: list[Path] | None = None,
    ranges: RoomRanges | None = None,
    master_gain_per_s: float = 12.5,
    attempts: int = 500,
):
    """A random scenario as YAML-ready data, and a summary of the layout.

    Args:
        seed: the generator's seed (an integer >= 0); the same seed gives the same room.
        obstacles: K, the number of obstacles (0 to :data:`MAX_GENERATED_OBSTACLES`).
        images: the texture photographs (:func:`photographs`); at least ``2`` (the target
            gets one no obstacle uses when there are more than K).
        ranges: the ranges (default :class:`RoomRanges`).
        master_gain_per_s: the master's ``alpha`` (v* = alpha p_m), 1/s.

    Returns:
        ``(data, summary)``: the scenario mapping (textures as the given paths; the caller
        writes them where the scenario file can name them) and a dict of the derived numbers.
    """
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"--seed: got {seed!r}; allowed: an integer >= 0")
    limit = MAX_GENERATED_OBSTACLES
    if isinstance(obstacles, bool) or not isinstance(obstacles, int) or not 0 <= obstacles <= limit:
        raise ConfigError(
            f"--obstacles: got {obstacles!r}; allowed: an integer 0 <= K <= {limit} "
            "(MAX_GENERATED_OBSTACLES: more do not fit the generated rooms reliably)"
        )
    check_positive("master.gain", master_gain_per_s)
    ranges = ranges or RoomRanges()
    ranges.validate()
    images = list(images) if images is not None else photographs()
    if len(images) < 2:
        raise ConfigError(f"--textures: got {len(images)} image(s); allowed: at least 2")
    rng = np.random.default_rng(seed)
    for attempt in range(1, attempts + 1):  # noqa: B007 - the summary reports it
        room = [
            float(rng.uniform(*ranges.length_m)),
            float(rng.uniform(*ranges.width_m)),
            float(rng.uniform(*ranges.height_m)),
        ]
        half = 0.5 * np.asarray(room)
        start = [float(-half[0] + ranges.start_from_wall_m), 0.0, 0.1]
        target_y = float(rng.uniform(-half[1] + 1.2, half[1] - 1.2))
        target = [float(half[0] - 0.01), target_y, ranges.altitude_m]
        stop = np.array([target[0] - ranges.stop_distance_m, target_y])
        placed = _place_obstacles(rng, obstacles, room, start, stop, ranges)
        if placed is None:
            continue
        plan = _schedule(rng, room, start, target, placed, ranges, master_gain_per_s)
        if plan is None:
            continue
        segments, summary = plan
        break
    else:
        raise ValueError(f"generate_room: no valid layout for seed {seed} in {attempts} attempts")
    order = list(rng.permutation(len(images)))
    # The target: the first photograph of the draw the target detector can identify (a plain
    # or very smooth picture has nothing to find it by); the obstacles take the others in turn.
    first = next((k for k in order if _identifiable(images[k])), None)
    if first is None:
        raise ConfigError(
            f"--textures: got {len(images)} image(s), none of which the target detector can "
            f"identify; allowed: at least one photograph with {MIN_TARGET_KEYPOINTS} or more "
            "keypoints (perception.target's defaults)"
        )
    target_image = images[first]
    others = [k for k in order if k != first]
    textures = [images[others[i % len(others)]] for i in range(obstacles)]
    colors = rng.uniform(0.2, 0.9, size=(max(obstacles, 1), 3))
    obstacle_data = []
    for i, (ob, texture) in enumerate(zip(placed, textures, strict=True)):
        # The shape is the obstacle's YAML tag (!Box, !Cylinder), not a field.
        fields = {k: v for k, v in ob.items() if k != "shape"}
        entry = {TAG_KEY: f"!{OBSTACLE_TAGS[ob['shape']]}", "name": f"{ob['shape']}_{i}", **fields}
        entry["texture"] = str(texture)
        entry["color_rgba"] = [round(float(c), 3) for c in colors[i]] + [1.0]
        obstacle_data.append(entry)
    data = {
        "duration_s": 50.0,
        "random_seed": int(seed),
        "reference_source": "teleoperation",
        "map_source": "perception",
        "room": {"size_m": [round(v, 3) for v in room]},
        "obstacles": obstacle_data,
        "target": {
            "enabled": True,
            "image": str(target_image),
            "position_m": [round(v, 3) for v in target],
            "rpy_deg": [0.0, 0.0, 180.0],
            "size_m": _plate_size_m(target_image, ranges.target_size_m),
        },
        "vehicle": {"initial_position_m": start},
        "operator": {"segments": segments},
    }
    summary = {
        "seed": seed,
        "room_m": room,
        "obstacles": [(ob["shape"], ob["position_m"][:2]) for ob in placed],
        "target_m": target,
        "attempts": attempt,  # the layouts drawn
        **{k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in summary.items()},
    }
    return data, summary
