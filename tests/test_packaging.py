"""The package's layout as pyproject declares it: every package of the source tree is listed,
and the models and scenarios ship as package data resolved the same way from any folder."""

import fnmatch
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from hapticnav.common.errors import ConfigError
from hapticnav.config.resources import DEFAULT_SCENARIO, MODELS_DIR, SCENARIOS_DIR, resolve_path

ROOT = Path(__file__).resolve().parent.parent
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]


def test_every_source_package_is_listed():
    found = {
        ".".join(p.parent.relative_to(ROOT).parts)
        for p in (ROOT / "hapticnav").rglob("__init__.py")
    }
    found |= {"hapticnav.scenarios"} | {
        ".".join(("hapticnav", *d.relative_to(ROOT).parts))
        for d in [ROOT / "models", *(ROOT / "models").iterdir()]
        if d.is_dir() and d.name != "__pycache__"
    }
    assert set(PYPROJECT["packages"]) == found


def test_every_data_file_is_package_data():
    for package, folder in (("hapticnav.models", "models"), ("hapticnav.scenarios", "scenarios")):
        assert PYPROJECT["package-dir"][package] == folder
        for path in (ROOT / folder).rglob("*"):
            if path.is_dir() or path.suffix == ".py" or "__pycache__" in path.parts:
                continue
            rel = path.relative_to(ROOT / folder)
            owner = ".".join((package, *rel.parent.parts))
            globs = PYPROJECT["package-data"].get(owner, [])
            assert any(fnmatch.fnmatch(rel.name, g) for g in globs), f"{folder}/{rel} not shipped"


def test_package_urls_resolve_from_any_folder(tmp_path):
    assert DEFAULT_SCENARIO == SCENARIOS_DIR / "default.yaml" and DEFAULT_SCENARIO.is_file()
    sdf = resolve_path("package://hapticnav/models/quadrotor/pelican.sdf")
    assert sdf == MODELS_DIR / "quadrotor" / "pelican.sdf" and sdf.is_file()
    # The same from an unrelated working folder, in a fresh interpreter.
    code = (
        "from hapticnav.config.scenario import load_scenario; s = load_scenario(); "
        "print(s.path(s.vehicle.model))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, check=True
    )
    assert Path(out.stdout.strip()) == sdf


def test_an_unknown_package_folder_is_refused():
    with pytest.raises(ConfigError, match="package://hapticnav/models"):
        resolve_path("package://hapticnav/elsewhere/x.png")
