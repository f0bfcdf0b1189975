"""The photograph sets of pip packages for procedural rooms (hapticnav.world.texture_sources)."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from hapticnav.common.errors import ConfigError
from hapticnav.world import texture_sources
from hapticnav.world.generate import SKIMAGE_PHOTOGRAPHS, generate_room, photographs
from hapticnav.world.texture_sources import TEXTURE_SOURCES, TextureSource, collect


def test_a_source_is_collected_as_the_packages_own_photographs(tmp_path):
    pytest.importorskip("skimage")
    import skimage.data

    written = collect("skimage-unpicked", tmp_path / "unpicked")
    names = TEXTURE_SOURCES["skimage-unpicked"].files
    assert [p.name for p in written] == sorted(n.rsplit(".", 1)[0] + ".png" for n in names)
    assert not set(names) & set(SKIMAGE_PHOTOGRAPHS)  # none of the default set
    # Pixel for pixel the package's image (PNG is lossless), and a room takes the folder.

    root = Path(skimage.data.__file__).parent
    original = cv2.imread(str(root / "moon.png"), cv2.IMREAD_COLOR)
    assert np.array_equal(cv2.imread(str(tmp_path / "unpicked" / "moon.png")), original)
    data, _ = generate_room(3, images=photographs(tmp_path / "unpicked"))
    assert {Path(o["texture"]).parent for o in data["obstacles"]} == {tmp_path / "unpicked"}


def test_an_array_source_becomes_png_and_bad_sources_are_one_line_errors(tmp_path, monkeypatch):
    package = tmp_path / "fake_photos"
    package.mkdir()
    (package / "__init__.py").write_text("")
    gray = np.random.default_rng(0).integers(0, 256, (40, 50), dtype=np.uint8)
    np.savez(package / "aero.npz", data=gray)
    np.savez(package / "floats.npz", data=gray.astype(float))
    monkeypatch.syspath_prepend(str(tmp_path))
    sources = {
        "fake": TextureSource("fake-photos", "fake_photos", ("aero.npz",)),
        "floats": TextureSource("fake-photos", "fake_photos", ("floats.npz",)),
        "absent": TextureSource("no-such-package", "no_such_package_here", ("a.png",)),
    }
    monkeypatch.setattr(texture_sources, "TEXTURE_SOURCES", sources)
    (path,) = collect("fake", tmp_path / "out")
    assert np.array_equal(cv2.imread(str(path), cv2.IMREAD_GRAYSCALE), gray)
    with pytest.raises(ConfigError, match="--textures-source: got 'nope'; allowed: one of fake"):
        collect("nope", tmp_path / "out")
    with pytest.raises(ConfigError, match="needs the package no-such-package"):
        collect("absent", tmp_path / "out")
    with pytest.raises(ConfigError, match="floats.npz' is missing or not a readable image"):
        collect("floats", tmp_path / "out")
