"""A run folder's pictures and Meshcat page are real: PNGs not blank, the page holds the scene,
and a real headless browser shows it (the OBSTACLE and TARGET cube colours on screen)."""

import subprocess
import sys

import numpy as np
import pytest
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import Simulator

from hapticnav.config.scenario import load_scenario
from hapticnav.diagram.builder import build_diagram
from hapticnav.perception.occupancy import CubeState
from hapticnav.viz.browser import (
    dominant_colour,
    find_chromium,
    hue_deg,
    hue_mask,
    read_rgb,
    screenshot,
)
from hapticnav.viz.meshcat_scene import ROOT, set_cube_cloud
from hapticnav.viz.recording import embedded_commands

#: The run: the teleoperation loop on the ground-truth map (OBSTACLE and TARGET cubes from the
#: first instant), 2 s: take-off has begun.
OVERRIDES = ["map_source=ground_truth"]
DURATION_S = 2.0


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    command = [sys.executable, "-m", "hapticnav.cli", "simulate", "--quiet"]
    command += ["--duration", str(DURATION_S), "--out", str(out)]
    for item in OVERRIDES:
        command += ["--set", item]
    proc = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return out


@pytest.fixture(scope="module")
def empty_page(tmp_path_factory):
    path = tmp_path_factory.mktemp("empty") / "empty.html"
    path.write_text(Meshcat().StaticHtml())
    return path


def test_every_png_of_the_run_folder_is_a_real_picture(run_folder):
    pngs = sorted(run_folder.glob("*.png"))
    names = {p.name for p in pngs}
    for required in ("trajectory.png", "tracking.png", "teleop_x.png", "forcefield.png"):
        assert required in names, required
    for png in pngs:
        image = read_rgb(png).astype(float)
        assert image.shape[0] >= 200 and image.shape[1] >= 300, png.name
        # Not blank: a plot has axes, text and curves on a white canvas.
        assert image.std() > 10.0, png.name
        assert (image.min(axis=2) < 200).mean() > 0.005, png.name


def test_the_meshcat_page_holds_the_recorded_scene(run_folder, empty_page):
    page = run_folder / "meshcat.html"
    html = page.read_text()
    assert len(html) > len(empty_page.read_text()) + 50_000  # the scene, beyond the viewer
    commands = embedded_commands(html)
    for path in (
        f"{ROOT}/map/0/OBSTACLE",
        f"{ROOT}/map/0/TARGET",
        f"{ROOT}/virtual_slave",
        f"{ROOT}/forces/F_V",
        f"{ROOT}/camera/frustum",
        f"{ROOT}/trajectories/vehicle/0",
        f"{ROOT}/trajectories/virtual_slave/0",
        "/drake/illustration",
    ):
        assert path.encode() in commands, path
    assert b"animation" in commands  # the recording (PublishRecording)


@pytest.fixture(scope="module")
def chromium():
    exe = find_chromium()
    if exe is None:
        pytest.skip("no chromium executable found (Debian: apt-get install chromium; .ci/run does)")
    return exe


@pytest.fixture(scope="module")
def cube_colours(chromium, tmp_path_factory):
    """The OBSTACLE and TARGET colours as the browser renders them (its tone mapping shifts
    hues: the TARGET green comes out at ~100 deg): a reference page with one large patch of
    each, drawn by the scene's own call (set_cube_cloud)."""
    meshcat = Meshcat()
    grid = np.stack(np.meshgrid(np.arange(8), np.arange(8), indexing="ij"), -1).reshape(-1, 2)
    patches = {}
    for k, state in enumerate((CubeState.OBSTACLE, CubeState.TARGET)):
        centers = np.column_stack([grid * 0.05 + [2.0 * k - 1.2, -0.2], np.zeros(len(grid))])
        set_cube_cloud(meshcat, f"/reference/{state.name}", centers, state, 0.1)
        patches[state.name] = k
    meshcat.SetCameraPose([0.0, 0.0, 4.0], [0.0, 0.01, 0.0])
    page = tmp_path_factory.mktemp("reference") / "reference.html"
    page.write_text(meshcat.StaticHtml())
    rgb = read_rgb(screenshot(page, page.with_suffix(".png"), chromium=chromium))
    half = rgb.shape[1] // 2
    left = np.zeros(rgb.shape[:2], bool)
    left[:, :half] = True
    found = {
        "OBSTACLE": dominant_colour(rgb, left),
        "TARGET": dominant_colour(rgb, ~left),
    }
    # Sanity: the reference colours are the states' hues (red, green), whatever the tone map.
    assert found["OBSTACLE"][0] > 2 * max(found["OBSTACLE"][1:]), found
    assert found["TARGET"][1] > 1.4 * max(found["TARGET"][0], found["TARGET"][2]), found
    return found


def _colour_pixels(png, cube_colours) -> dict[str, int]:
    rgb = read_rgb(png)
    return {
        name: int(hue_mask(rgb, float(hue_deg(colour))).sum())
        for name, colour in cube_colours.items()
    }


def test_a_headless_browser_shows_the_map_cubes(run_folder, empty_page, cube_colours, tmp_path):
    shot = screenshot(run_folder / "meshcat.html", tmp_path / "run.png")
    empty = screenshot(empty_page, tmp_path / "empty.png")
    run_rgb = read_rgb(shot).astype(int)
    empty_rgb = read_rgb(empty).astype(int)
    assert run_rgb.shape == empty_rgb.shape
    changed = (np.abs(run_rgb - empty_rgb).max(axis=2) > 30).mean()
    assert changed > 0.2, changed  # the room, not the empty grid
    seen = _colour_pixels(shot, cube_colours)
    assert seen["OBSTACLE"] > 300, seen
    assert seen["TARGET"] > 20, seen
    assert max(_colour_pixels(empty, cube_colours).values()) < 5


def test_the_cube_colours_come_from_the_map(cube_colours, tmp_path):
    # The same scene with the map deleted: the room, the vehicle and the other drawings carry
    # (almost) no pixel of the OBSTACLE or TARGET colour.
    meshcat = Meshcat()
    scenario = load_scenario(overrides=OVERRIDES + ["duration_s=0.2"])
    built = build_diagram(scenario, meshcat=meshcat)
    Simulator(built.diagram).AdvanceTo(0.2)
    with_map = tmp_path / "with_map.html"
    with_map.write_text(meshcat.StaticHtml())
    meshcat.Delete(f"{ROOT}/map")
    without_map = tmp_path / "without_map.html"
    without_map.write_text(meshcat.StaticHtml())
    seen = _colour_pixels(screenshot(with_map, tmp_path / "a.png"), cube_colours)
    none = _colour_pixels(screenshot(without_map, tmp_path / "b.png"), cube_colours)
    assert seen["OBSTACLE"] > 300 and seen["TARGET"] > 20, seen
    assert none["OBSTACLE"] < 0.02 * seen["OBSTACLE"], (seen, none)
    assert none["TARGET"] < 0.1 * seen["TARGET"] + 1, (seen, none)
