"""``hapticnav scenario generate --seed N [--obstacles K] [--textures DIR] [--out FILE]``: a
procedural room written as a scenario file (:mod:`hapticnav.world.generate`).

The chosen photographs are copied next to the scenario (``<out stem>_textures/``, as RGB PNG at
most 1024 px on a side) and named relative to it, so the file and its folder can be moved
together; the written file is loaded back and validated before the command succeeds.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2

from hapticnav.common.errors import ConfigError
from hapticnav.config.scenario import load_scenario, scenario_yaml
from hapticnav.teleop.haptic import MasterParams
from hapticnav.world.generate import generate_room, photographs

#: Largest side of a copied texture, px.
MAX_TEXTURE_PX = 1024


def add_parser(sub) -> None:
    sc = sub.add_parser("scenario", help="scenario tools: generate a procedural room")
    actions = sc.add_subparsers(dest="action", required=True)
    gen = actions.add_parser("generate", help="write a random room with the paper's four periods")
    gen.add_argument("--seed", type=int, required=True, help="the generator's seed (>= 0)")
    gen.add_argument("--obstacles", type=int, default=3, help="K obstacles (0-8, default 3)")
    gen.add_argument(
        "--textures", help="folder of photographs (default: the ones shipped in scikit-image)"
    )
    gen.add_argument("--out", help="scenario file to write (default: room-seed<N>.yaml)")


def copy_texture(source: Path, folder: Path) -> str:
    """Copies ``source`` into ``folder`` as an RGB PNG (downscaled to ``MAX_TEXTURE_PX``);
    returns the copy's file name."""
    image = cv2.imread(str(source), cv2.IMREAD_COLOR)
    if image is None or image.size == 0:
        raise ConfigError(f"--textures: {str(source)!r} is not a readable image")
    scale = MAX_TEXTURE_PX / max(image.shape[:2])
    if scale < 1.0:
        image = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    name = source.stem + ".png"
    folder.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(folder / name), image):
        raise ConfigError(f"--out: cannot write {str(folder / name)!r}")
    return name


def write_generated(seed: int, obstacles: int, out: Path, textures: str | None = None) -> dict:
    """Generates the room of ``seed`` into ``out`` (+ its texture folder); returns the
    summary. Raises ConfigError on bad input."""
    images = photographs(textures)
    data, summary = generate_room(
        seed, obstacles=obstacles, images=images, master_gain_per_s=MasterParams().alpha
    )
    folder = out.parent / f"{out.stem}_textures"
    copied: dict[str, str] = {}

    def local(path: str) -> str:
        if path not in copied:
            copied[path] = f"{folder.name}/{copy_texture(Path(path), folder)}"
        return copied[path]

    for ob in data["obstacles"]:
        ob["texture"] = local(ob["texture"])
    data["target"]["image"] = local(data["target"]["image"])
    header = (
        f"# hapticnav procedural room: hapticnav scenario generate --seed {seed} "
        f"--obstacles {obstacles}\n# layout: {json.dumps(summary, default=float)}\n"
    )
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(header + scenario_yaml(data))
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
        summary = write_generated(args.seed, args.obstacles, out, args.textures)
    except ValueError as e:
        if isinstance(e, ConfigError):
            raise
        raise ConfigError(f"--seed: got {args.seed!r}; {e}") from None
    print(f"wrote {out} (room {summary['room_m']}, {len(summary['obstacles'])} obstacles)")
    return 0
