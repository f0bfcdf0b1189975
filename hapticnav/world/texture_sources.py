"""Sets of real photographs shipped inside pip-installable packages, for procedural rooms'
textures (no Drake import, no download).

Each source names a package and the photographs its wheel ships; :func:`collect` writes them
into a folder as PNG files, which ``hapticnav scenario generate --textures FOLDER`` and
``benchmarks/bench_generality.py --textures-source NAME`` take. None of these photographs was
chosen for this project: they are the packages' own demonstration images, read from the
installed package (nothing is redistributed).

The sources (package to pip-install; the licence as the package states it):

- ``skimage`` (scikit-image): the default set, :data:`~hapticnav.world.generate.SKIMAGE_PHOTOGRAPHS`
  (public domain, CC0 or CC BY: ``skimage/data/README.txt``);
- ``skimage-unpicked`` (scikit-image): the wheel's other photographs, which the default set
  leaves out: Hubble deep field, moon, retina, IHC and cell micrographs, micro-aneurysms, a
  motion-blurred clock, a printed page (the same README);
- ``scikit-learn``: ``china.jpg``, ``flower.jpg`` (CC BY 2.0:
  ``sklearn/datasets/images/README.txt``);
- ``pywavelets`` (PyWavelets): ``aero``, ``ascent`` (512 x 512 gray arrays; ascent public
  domain, aero with the package, MIT);
- ``mahotas``: ``DepartmentStore.jpg``, ``luispedro.jpg``, ``nuclear.png`` (with the package,
  MIT).

matplotlib's ``sample_data`` holds one photograph (``grace_hopper.jpg``; the other image is a
128 px drawing), fewer than a room needs (2), so it is no source here.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from hapticnav.common.errors import ConfigError
from hapticnav.world.generate import SKIMAGE_PHOTOGRAPHS


@dataclass(frozen=True)
class TextureSource:
    """The photographs one package ships."""

    # The pip package that ships them.
    package: str
    # The module whose folder holds them.
    module: str
    # Their paths in that folder (``.npz`` files hold a uint8 array under ``"data"``).
    files: tuple[str, ...]


#: The photograph sets, by name (see the module's table).
TEXTURE_SOURCES = {
    "skimage": TextureSource("scikit-image", "skimage.data", SKIMAGE_PHOTOGRAPHS),
    "skimage-unpicked": TextureSource(
        "scikit-image",
        "skimage.data",
        (
            "cell.png",
            "clock_motion.png",
            "hubble_deep_field.jpg",
            "ihc.png",
            "microaneurysms.png",
            "moon.png",
            "page.png",
            "retina.jpg",
        ),
    ),
    "scikit-learn": TextureSource(
        "scikit-learn", "sklearn.datasets.images", ("china.jpg", "flower.jpg")
    ),
    "pywavelets": TextureSource("PyWavelets", "pywt.data", ("aero.npz", "ascent.npz")),
    "mahotas": TextureSource(
        "mahotas",
        "mahotas.demos",
        ("data/DepartmentStore.jpg", "data/luispedro.jpg", "data/nuclear.png"),
    ),
}


def _read(path: Path) -> np.ndarray | None:
    if path.suffix == ".npz":
        with np.load(path) as data:
            image = np.asarray(data["data"])
        return image if image.dtype == np.uint8 and image.ndim in (2, 3) else None
    return cv2.imread(str(path), cv2.IMREAD_COLOR)


def collect(name: str, folder: str | Path) -> list[Path]:
    """Writes the photographs of source ``name`` into ``folder`` as PNG files (created if
    missing; files of the same names are replaced) and returns their paths, sorted.

    Raises:
        ConfigError: an unknown source, its package not installed, or a photograph missing
            from (or unreadable in) the installed package.
    """
    if name not in TEXTURE_SOURCES:
        raise ConfigError(
            f"--textures-source: got {name!r}; allowed: one of {', '.join(TEXTURE_SOURCES)}"
        )
    source = TEXTURE_SOURCES[name]
    try:
        module = importlib.import_module(source.module)
    except ImportError:
        raise ConfigError(
            f"--textures-source: {name!r} needs the package {source.package} "
            f"(pip install {source.package}, or pip install 'hapticnav[bench]')"
        ) from None
    root = Path(next(iter(module.__path__)))  # a package's folder (mahotas.demos: no __file__)
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for file in source.files:
        image = _read(root / file) if (root / file).is_file() else None
        if image is None:
            raise ConfigError(
                f"--textures-source: {name!r}: {str(root / file)!r} is missing or not a "
                f"readable image in the installed {source.package}; allowed: another source"
            )
        path = out / f"{Path(file).stem}.png"
        if not cv2.imwrite(str(path), image):
            raise ConfigError(f"--textures-source: could not write {str(path)!r}")
        written.append(path)
    return sorted(written)
