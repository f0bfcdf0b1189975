"""Generate the PNG textures used by the hapticnav scenes (numpy + OpenCV only).

Run from anywhere (the default output is ``textures/`` next to this file)::

    python models/generate_textures.py            # writes models/textures/*.png
    python models/generate_textures.py OUT_DIR    # writes into OUT_DIR instead

The output is deterministic (each random texture has its own fixed seed, the target is drawn
from fixed coordinates), so regenerating reproduces the committed pixels exactly.

Textures
--------
box_obstacle.png, cylinder_obstacle.png
    Dense, multi-scale, high-contrast random shapes (rectangles, rotated rectangles,
    triangles, discs) that give Shi-Tomasi many well-spread corners from 1 m to 4 m. No
    period (nothing for Lucas-Kanade to alias on). Warm palette for the box, cool palette for
    the cylinder. The cylinder texture wraps seamlessly around u = 0 / 1.
wall.png, floor.png
    Mid-grey, low-contrast panels / tiles with faint seams: few corners, so that the walls
    and the floor do not create spurious obstacles in the occupancy map.
target.png
    Our own logo-like emblem on a white background with a black border: an asymmetric
    composition of bold shapes and letter strokes, distinctive for ORB + RANSAC homography.
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

OUT_DIR = Path(__file__).resolve().parent / "textures"

# Fixed seeds, one per texture, so each image is independent of the others.
SEEDS = {
    "box_obstacle": 20130601,
    "cylinder_obstacle": 20130602,
    "wall": 20130603,
    "floor": 20130604,
}

# BGR palettes with a wide spread of luminance (corners need grey-level contrast).
BOX_PALETTE = [
    (20, 20, 30),  # near black
    (235, 245, 250),  # cream white
    (30, 40, 200),  # red
    (20, 120, 240),  # orange
    (40, 210, 250),  # yellow
    (25, 20, 80),  # maroon
    (120, 170, 230),  # peach
    (15, 55, 95),  # brown
]
CYLINDER_PALETTE = [
    (25, 20, 15),  # near black
    (250, 245, 235),  # white
    (180, 80, 20),  # blue
    (110, 40, 10),  # navy
    (200, 200, 40),  # teal
    (70, 190, 40),  # green
    (240, 200, 140),  # light sky
    (120, 130, 30),  # dark teal
]


def _random_colour(rng: np.random.Generator, palette) -> tuple[int, int, int]:
    """A palette colour, jittered a little."""
    c = palette[int(rng.integers(len(palette)))]
    jitter = rng.integers(-12, 13, size=3)
    return tuple(int(np.clip(v + j, 0, 255)) for v, j in zip(c, jitter, strict=True))


def _shape_polygon(rng: np.random.Generator, cx: float, cy: float, size: float) -> np.ndarray:
    """Vertices of a random rectangle (maybe rotated) or triangle centred near (cx, cy)."""
    kind = rng.random()
    if kind < 0.45:  # axis-aligned rectangle
        w, h = size * rng.uniform(0.4, 1.0), size * rng.uniform(0.4, 1.0)
        pts = np.array([[-w, -h], [w, -h], [w, h], [-w, h]]) / 2
    elif kind < 0.8:  # rotated rectangle
        w, h = size * rng.uniform(0.3, 1.0), size * rng.uniform(0.3, 1.0)
        a = rng.uniform(0, np.pi)
        rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        pts = (np.array([[-w, -h], [w, -h], [w, h], [-w, h]]) / 2) @ rot.T
    else:  # triangle with well-separated angles
        angles = rng.uniform(0, 2 * np.pi) + np.array([0, 2.1, 4.2]) + rng.uniform(-0.4, 0.4, 3)
        r = size * 0.55 * rng.uniform(0.7, 1.0, 3)
        pts = np.stack([r * np.cos(angles), r * np.sin(angles)], axis=1)
    return pts + np.array([cx, cy])


def obstacle_texture(
    seed: int, palette, width: int, height: int, wrap_u: bool = False
) -> np.ndarray:
    """Layered random shapes at several scales (large, medium, small).

    Sizes are in units of ``height`` so the corner density per metre is the same for the
    box (square texture) and the cylinder (2:1 texture wrapped around its circumference).
    With ``wrap_u`` every shape is also drawn shifted by +-width so the left and right edges
    join without a seam.
    """
    rng = np.random.default_rng(seed)
    shift = 4  # sub-pixel precision for the anti-aliased polygons
    img = np.empty((height, width, 3), np.uint8)
    img[:] = _random_colour(rng, palette)
    area_scale = width / height
    # (number of shapes per square texture, min size, max size, disc probability) as
    # fractions of the texture height.
    layers = [
        (40, 0.12, 0.36, 0.15),
        (90, 0.045, 0.12, 0.2),
        (260, 0.016, 0.05, 0.25),
    ]
    for count, smin, smax, p_disc in layers:
        for _ in range(int(round(count * area_scale))):
            cx, cy = rng.uniform(0, width), rng.uniform(0, height)
            size = rng.uniform(smin, smax) * height
            colour = _random_colour(rng, palette)
            offsets = (-width, 0, width) if wrap_u else (0,)
            if rng.random() < p_disc:
                r = int(round(size * 0.5 * (1 << shift)))
                for dx in offsets:
                    centre = (int(round((cx + dx) * (1 << shift))), int(round(cy * (1 << shift))))
                    cv2.circle(img, centre, r, colour, -1, cv2.LINE_AA, shift)
            else:
                pts = _shape_polygon(rng, cx, cy, size)
                for dx in offsets:
                    p = np.round((pts + [dx, 0]) * (1 << shift)).astype(np.int32)
                    cv2.fillPoly(img, [p], colour, cv2.LINE_AA, shift)
    return img


def wall_texture(seed: int, size: int = 1024, panels: int = 3, base: int = 150) -> np.ndarray:
    """Mid-grey plaster panels with faint seams and a very gentle tone change per panel."""
    rng = np.random.default_rng(seed)
    img = np.full((size, size), float(base))
    step = size / panels
    for i in range(panels):
        for j in range(panels):
            y0, y1 = int(round(i * step)), int(round((i + 1) * step))
            x0, x1 = int(round(j * step)), int(round((j + 1) * step))
            img[y0:y1, x0:x1] += rng.uniform(-3, 3)
    # Faint seams between the panels (3 px, 8 grey levels darker).
    for k in range(1, panels):
        c = int(round(k * step))
        img[c - 1 : c + 2, :] -= 8
        img[:, c - 1 : c + 2] -= 8
    img = cv2.GaussianBlur(img, (0, 0), 1.2)
    grey = np.clip(np.round(img), 0, 255).astype(np.uint8)
    return cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)


def floor_texture(seed: int, size: int = 1024, tiles: int = 4) -> np.ndarray:
    """Warm mid-grey floor tiles, each with a slightly different tone, faint grout lines."""
    rng = np.random.default_rng(seed)
    img = np.empty((size, size, 3))
    img[:] = (120.0, 128.0, 135.0)  # BGR: a light warm grey
    step = size / tiles
    for i in range(tiles):
        for j in range(tiles):
            y0, y1 = int(round(i * step)), int(round((i + 1) * step))
            x0, x1 = int(round(j * step)), int(round((j + 1) * step))
            img[y0:y1, x0:x1] += rng.uniform(-4, 4)
    for k in range(tiles + 1):
        c = int(round(k * step)) % size
        for idx in (c - 1, c, (c + 1) % size):
            img[idx, :] -= 10
            img[:, idx] -= 10
    img = cv2.GaussianBlur(img, (0, 0), 1.0)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def target_texture(size: int = 500) -> np.ndarray:
    """A compact, asymmetric, high-contrast emblem (our own design, not a real logo).

    Four flat shapes with 18 corners of different angles: a red pennant, a blue acute
    triangle, a black stepped "L" and a black irregular quadrilateral, on white inside a
    black frame. The shapes sit in the central ~250 px of the 500 px image on purpose: ORB's
    coarse pyramid levels (which are the ones that match when the target is seen at half
    size or less) ignore a 31 px border of each level, so corners near the edge of the image
    would only be described at the fine levels.
    """
    s = size / 500.0  # the coordinates below are for a 500 px image
    sh = 4  # sub-pixel bits for the anti-aliased polygons
    black, red, blue = (15, 15, 15), (30, 30, 200), (140, 60, 10)
    shapes = [
        ([(131, 131), (267, 131), (229, 186), (267, 241), (131, 241)], red),
        ([(288, 127), (373, 148), (318, 237)], blue),
        ([(131, 263), (186, 263), (186, 318), (275, 318), (275, 373), (131, 373)], black),
        ([(297, 263), (373, 254), (369, 373), (309, 352)], black),
    ]
    img = np.full((size, size, 3), 255, np.uint8)
    b = int(round(14 * s))
    cv2.rectangle(img, (0, 0), (size - 1, size - 1), black, 2 * b)
    for pts, colour in shapes:
        arr = np.round(np.array(pts, float) * s * (1 << sh)).astype(np.int32)
        cv2.fillPoly(img, [arr], colour, cv2.LINE_AA, sh)
    return img


def generate(out_dir: Path | str = OUT_DIR) -> dict[str, Path]:
    """Draw every texture and write it as PNG into ``out_dir``; returns name -> path."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    images = {
        "box_obstacle": obstacle_texture(SEEDS["box_obstacle"], BOX_PALETTE, 1024, 1024),
        "cylinder_obstacle": obstacle_texture(
            SEEDS["cylinder_obstacle"], CYLINDER_PALETTE, 2048, 1024, wrap_u=True
        ),
        "wall": wall_texture(SEEDS["wall"]),
        "floor": floor_texture(SEEDS["floor"]),
        "target": target_texture(),
    }
    paths = {}
    for name, img in images.items():
        path = out_dir / f"{name}.png"
        if not cv2.imwrite(str(path), img, [cv2.IMWRITE_PNG_COMPRESSION, 9]):
            raise OSError(f"could not write {path}")
        paths[name] = path
    return paths


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    out = Path(argv[0]) if argv else OUT_DIR
    for name, path in generate(out).items():
        print(f"{name:18s} {path} ({path.stat().st_size / 1024:.0f} KiB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
