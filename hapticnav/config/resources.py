"""Where the packaged models and scenarios are, in a checkout, an editable install or a wheel.

``models/`` and ``scenarios/`` live at the repository's top level and are installed as the
packages ``hapticnav.models`` and ``hapticnav.scenarios`` (pyproject's ``package-dir``). The root
that ``package://hapticnav/`` names is the folder holding both: the repository root in a
checkout or an editable install, ``site-packages/hapticnav`` after ``pip install .``.
"""

from __future__ import annotations

from pathlib import Path

import hapticnav.models
import hapticnav.scenarios
from hapticnav.common.errors import ConfigError

#: ``models/`` (the vehicle SDF, textures, the target image).
MODELS_DIR = Path(hapticnav.models.__file__).resolve().parent
#: ``scenarios/`` (``default.yaml``, ``spiral.yaml``, ...).
SCENARIOS_DIR = Path(hapticnav.scenarios.__file__).resolve().parent
#: The folder ``package://hapticnav/`` points at (holds ``models/`` and ``scenarios/``).
PACKAGE_ROOT = MODELS_DIR.parent
#: The default scenario, run by ``hapticnav simulate`` without arguments.
DEFAULT_SCENARIO = SCENARIOS_DIR / "default.yaml"

_PREFIX = "package://hapticnav/"
_FOLDERS = {"models": MODELS_DIR, "scenarios": SCENARIOS_DIR}


def scenario_file(name: str) -> Path:
    """A shipped scenario by stem, e.g. ``scenario_file("spiral")``."""
    return SCENARIOS_DIR / f"{name}.yaml"


def resolve_path(path: str, base_dir: Path | None = None) -> Path:
    """Resolves ``package://hapticnav/models/...`` / ``.../scenarios/...``, or a path relative to
    ``base_dir`` (absolute paths and ``~`` as given)."""
    if path.startswith(_PREFIX):
        folder, _, rest = path[len(_PREFIX) :].partition("/")
        if folder not in _FOLDERS:
            raise ConfigError(
                f"path {path!r}: allowed: package://hapticnav/models/... or "
                "package://hapticnav/scenarios/..."
            )
        return _FOLDERS[folder] / rest
    if path.startswith("package://"):
        raise ConfigError(f"path {path!r}: unknown package; allowed: package://hapticnav/...")
    p = Path(path).expanduser()
    if not p.is_absolute() and base_dir is not None:
        p = base_dir / p
    return p
