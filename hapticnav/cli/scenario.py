"""``hapticnav scenario generate --seed N [--obstacles K] [--textures DIR] [--out FILE]
[--overwrite]``: a procedural room written as a scenario file (:mod:`hapticnav.world.generate`).

The chosen photographs are copied next to the scenario (``<out stem>_textures/``, as RGB PNG at
most 1024 px on a side) and named relative to it, so the file and its folder can be moved
together; the written file is loaded back and validated before the command succeeds.

Nothing is replaced unasked: an existing ``--out`` file is refused, and ``--overwrite`` replaces
only a scenario this command wrote (its first line is :data:`GENERATED_HEADER`). A texture copy
never replaces a file in the texture folder but one the replaced scenario names. Every check is
made before anything is written.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import yaml

from hapticnav.common.errors import ConfigError
from hapticnav.common.paths import entry_names, writable_folder, write_error
from hapticnav.common.yaml12 import yaml_dump, yaml_load
from hapticnav.config.scenario import load_scenario
from hapticnav.teleop.haptic import MasterParams
from hapticnav.world.generate import generate_room, photographs

#: Largest side of a copied texture, px.
MAX_TEXTURE_PX = 1024
#: The first line of a scenario file this command wrote starts so.
GENERATED_HEADER = "# hapticnav procedural room:"


def add_parser(sub) -> None:
    sc = sub.add_parser("scenario", help="scenario tools: generate a procedural room")
    actions = sc.add_subparsers(dest="action", required=True)
    gen = actions.add_parser("generate", help="write a random room with the paper's four periods")
    gen.add_argument("--seed", type=int, required=True, help="the generator's seed (>= 0)")
    gen.add_argument("--obstacles", type=int, default=3, help="K obstacles (0-5, default 3)")
    gen.add_argument(
        "--textures", help="folder of photographs (default: the ones shipped in scikit-image)"
    )
    gen.add_argument("--out", help="scenario file to write (default: room-seed<N>.yaml)")
    gen.add_argument(
        "--overwrite",
        action="store_true",
        help="replace --out if it is a scenario this command wrote (and the textures it names)",
    )


def copy_texture(source: Path, target: Path) -> None:
    """Copies ``source`` to ``target`` as an RGB PNG (downscaled to ``MAX_TEXTURE_PX``)."""
    image = cv2.imread(str(source), cv2.IMREAD_COLOR)
    if image is None or image.size == 0:
        raise ConfigError(f"--textures: {str(source)!r} is not a readable image")
    scale = MAX_TEXTURE_PX / max(image.shape[:2])
    if scale < 1.0:
        image = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    if not cv2.imwrite(str(target), image):
        raise ConfigError(f"--out: cannot write {str(target)!r}")


def generated_textures(out: Path, folder: Path) -> set[str] | None:
    """The file names in ``folder`` that the scenario ``out`` names, when ``out`` is a
    scenario this command wrote; else None."""
    try:
        text = out.read_text()
        if not text.startswith(GENERATED_HEADER):
            return None
        data = yaml_load(text)
    except (OSError, UnicodeDecodeError, ValueError, yaml.YAMLError):
        return None
    if not isinstance(data, dict):
        return None
    obstacles = data.get("obstacles") or []
    target = data.get("target") or {}
    paths = [ob.get("texture") for ob in obstacles if isinstance(ob, dict)]
    paths.append(target.get("image") if isinstance(target, dict) else None)
    return {
        Path(p).name for p in paths if isinstance(p, str) and Path(p).parent.name == folder.name
    }


def _check_out(out: Path, folder: Path, overwrite: bool) -> set[str]:
    """Refuses an ``--out`` that exists (unless ``overwrite`` and this command wrote it);
    returns the texture names the replaced scenario names (empty for a new file)."""
    if out.is_dir():
        raise ConfigError(f"--out: got {str(out)!r}; allowed: a .yaml file name (this is a folder)")
    if not out.exists():
        return set()
    if not overwrite:
        raise ConfigError(
            f"--out: got {str(out)!r}; allowed: a new file (this one exists; --overwrite "
            "replaces a scenario that 'hapticnav scenario generate' wrote)"
        )
    names = generated_textures(out, folder)
    if names is None:
        raise ConfigError(
            f"--out: got {str(out)!r}; allowed: a new file, or with --overwrite a scenario "
            f"that 'hapticnav scenario generate' wrote (its first line starts with "
            f"{GENERATED_HEADER!r}; this one's does not: nothing is replaced)"
        )
    return names


def write_generated(
    seed: int, obstacles: int, out: Path, textures: str | None = None, overwrite: bool = False
) -> dict:
    """Generates the room of ``seed`` into ``out`` (+ its texture folder); returns the
    summary. ``overwrite``: ``out`` may be a scenario this command wrote (replaced, with the
    textures it names). Raises ConfigError on bad input, before anything is written."""
    out = Path(out)
    folder = out.parent / f"{out.stem}_textures"
    replaceable = _check_out(out, folder, overwrite)
    images = photographs(textures)
    data, summary = generate_room(
        seed, obstacles=obstacles, images=images, master_gain_per_s=MasterParams().alpha
    )
    # The copies: one PNG per photograph, named after it (distinct names for equal stems).
    copies: dict[str, str] = {}
    for path in [ob["texture"] for ob in data["obstacles"]] + [data["target"]["image"]]:
        if path not in copies:
            stem, name, n = Path(path).stem, Path(path).stem + ".png", 1
            while name in copies.values():
                n += 1
                name = f"{stem}-{n}.png"
            copies[path] = name
    taken = [n for n in copies.values() if (folder / n).exists() and n not in replaceable]
    taken += [n + "/" for n in copies.values() if (folder / n).is_dir()]
    if folder.exists() and not folder.is_dir():
        raise ConfigError(
            f"--out: the texture folder {str(folder)!r} is a file; allowed: a folder (or none)"
        )
    if taken:
        raise ConfigError(
            f"--out: the texture folder {str(folder)!r} holds {entry_names(sorted(set(taken)))}, "
            "which no scenario at --out names; allowed: a texture folder without them (nothing "
            "is replaced)"
        )
    writable_folder(out.parent, given=out)
    writable_folder(folder, given=out)
    for path, name in copies.items():
        try:
            copy_texture(Path(path), folder / name)
        except OSError as e:
            raise write_error("--out", folder / name, e) from None
    for ob in data["obstacles"]:
        ob["texture"] = f"{folder.name}/{copies[ob['texture']]}"
    data["target"]["image"] = f"{folder.name}/{copies[data['target']['image']]}"
    header = (
        f"{GENERATED_HEADER} hapticnav scenario generate --seed {seed} "
        f"--obstacles {obstacles}\n# layout: {json.dumps(summary, default=float)}\n"
    )
    try:
        out.write_text(header + yaml_dump(data))
    except OSError as e:
        raise write_error("--out", out, e) from None
    load_scenario(out)  # the file must be a valid scenario
    return summary


def run_command(args) -> int:
    if args.action != "generate":
        raise ConfigError(f"scenario: got {args.action!r}; allowed: generate")
    if args.seed < 0:
        raise ConfigError(f"--seed: got {args.seed!r}; allowed: an integer >= 0")
    out = Path(args.out) if args.out else Path(f"room-seed{args.seed}.yaml")
    if out.suffix not in (".yaml", ".yml"):
        raise ConfigError(f"--out: got {str(out)!r}; allowed: a .yaml or .yml file name")
    try:
        summary = write_generated(args.seed, args.obstacles, out, args.textures, args.overwrite)
    except ValueError as e:
        if isinstance(e, ConfigError):
            raise
        raise ConfigError(f"--seed: got {args.seed!r}; {e}") from None
    print(f"wrote {out} (room {summary['room_m']}, {len(summary['obstacles'])} obstacles)")
    return 0
