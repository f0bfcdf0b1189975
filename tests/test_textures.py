"""Checks on the committed scene textures in models/textures/ (see models/README.md).

- obstacles give many more Shi-Tomasi corners than the walls and the floor;
- the target has a moderate number of ORB keypoints, is re-identified after a perspective warp
  at half size, and is not "identified" inside the obstacle textures;
- the generator reproduces the committed images exactly.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import cv2
import numpy as np
import pytest

MODELS = Path(__file__).resolve().parents[1] / "models"
TEXTURES = MODELS / "textures"
OBSTACLES = ["box_obstacle", "cylinder_obstacle"]
PLAIN = ["wall", "floor"]
ALL = [*OBSTACLES, *PLAIN, "target"]

MIN_OBSTACLE_CORNERS = 150
MIN_TARGET_INLIERS = 20  # the paper's identification threshold
MAX_SPURIOUS_INLIERS = 10
RANSAC_REPROJ_PX = 5.0


def _gray(name: str) -> np.ndarray:
    img = cv2.imread(str(TEXTURES / f"{name}.png"), cv2.IMREAD_GRAYSCALE)
    assert img is not None, f"missing texture {name}.png (run models/generate_textures.py)"
    return img


def _corners(gray: np.ndarray) -> int:
    small = cv2.resize(gray, (300, 300), interpolation=cv2.INTER_AREA)
    c = cv2.goodFeaturesToTrack(small, maxCorners=1000, qualityLevel=0.01, minDistance=5)
    return 0 if c is None else len(c)


def _orb(gray: np.ndarray, nfeatures: int = 500):
    return cv2.ORB_create(nfeatures=nfeatures).detectAndCompute(gray, None)


def _homography_inliers(template: np.ndarray, scene: np.ndarray) -> int:
    """ORB + cross-checked Hamming matches + RANSAC homography: number of inliers."""
    kp_t, des_t = _orb(template)
    kp_s, des_s = _orb(scene, nfeatures=1000)
    if des_t is None or des_s is None:
        return 0
    matches = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True).match(des_t, des_s)
    if len(matches) < 4:
        return 0
    src = np.float32([kp_t[m.queryIdx].pt for m in matches])
    dst = np.float32([kp_s[m.trainIdx].pt for m in matches])
    _, mask = cv2.findHomography(src, dst, cv2.RANSAC, RANSAC_REPROJ_PX)
    return 0 if mask is None else int(mask.sum())


@pytest.mark.parametrize("name", ALL)
def test_texture_exists_and_is_small(name):
    path = TEXTURES / f"{name}.png"
    assert path.is_file()
    assert path.stat().st_size < 1.5e6


@pytest.mark.parametrize("name", OBSTACLES)
def test_obstacles_have_many_corners(name):
    assert _corners(_gray(name)) >= MIN_OBSTACLE_CORNERS


@pytest.mark.parametrize("name", PLAIN)
def test_walls_and_floor_have_few_corners(name):
    fewest_obstacle = min(_corners(_gray(n)) for n in OBSTACLES)
    assert _corners(_gray(name)) <= MIN_OBSTACLE_CORNERS / 3
    assert _corners(_gray(name)) <= fewest_obstacle / 3


@pytest.mark.parametrize("name", PLAIN)
def test_walls_and_floor_are_mid_grey(name):
    # Not black under lighting, not saturated, and low contrast.
    img = cv2.imread(str(TEXTURES / f"{name}.png"))
    assert 90 <= img.mean() <= 200
    assert _gray(name).std() < 10


def test_cylinder_texture_wraps_without_seam():
    img = cv2.imread(str(TEXTURES / "cylinder_obstacle.png")).astype(float)
    seam = np.abs(img[:, 0] - img[:, -1]).mean()
    neighbours = np.abs(img[:, 1] - img[:, 0]).mean()
    assert seam <= 2 * neighbours + 1.0


def test_target_keypoint_count():
    kp, _ = _orb(_gray("target"))
    assert 25 <= len(kp) <= 150


# Corners of the target's image in a 752 x 480 frame: half size (250 px), seen obliquely
# and rotated, on a mid-grey wall.
WARPS = [
    [(250, 120), (500, 135), (490, 355), (260, 370)],  # yaw to one side
    [(270, 110), (490, 110), (500, 370), (250, 365)],  # pitched
    [(300, 100), (530, 150), (480, 380), (245, 330)],  # rolled about 12 deg
    [(240, 130), (480, 100), (500, 330), (255, 375)],  # yaw + roll, the other way
]


@pytest.mark.parametrize("quad", WARPS)
def test_target_redetected_after_perspective_warp(quad):
    target = _gray("target")
    h, w = target.shape
    H = cv2.getPerspectiveTransform(np.float32([[0, 0], [w, 0], [w, h], [0, h]]), np.float32(quad))
    scene = np.full((480, 752), 150, np.uint8)
    cv2.warpPerspective(
        target, H, (752, 480), dst=scene, flags=cv2.INTER_AREA, borderMode=cv2.BORDER_TRANSPARENT
    )
    assert _homography_inliers(target, scene) >= MIN_TARGET_INLIERS


@pytest.mark.parametrize("name", [*OBSTACLES, *PLAIN])
def test_target_not_found_in_other_textures(name):
    img = _gray(name)
    for scale in (1.0, 0.5):
        scene = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        assert _homography_inliers(_gray("target"), scene) < MAX_SPURIOUS_INLIERS


def test_generator_is_deterministic(tmp_path):
    spec = importlib.util.spec_from_file_location(
        "generate_textures", MODELS / "generate_textures.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    paths = module.generate(tmp_path)
    assert sorted(paths) == sorted(ALL)
    for name in ALL:
        fresh = cv2.imread(str(paths[name]), cv2.IMREAD_UNCHANGED)
        committed = cv2.imread(str(TEXTURES / f"{name}.png"), cv2.IMREAD_UNCHANGED)
        assert fresh.shape == committed.shape, name
        assert np.array_equal(fresh, committed), f"{name}.png differs from the generator output"
