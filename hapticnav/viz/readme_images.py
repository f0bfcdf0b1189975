"""The README's pictures of a run: small copies of a run folder's PNGs and a Meshcat screenshot.

Usage (from the repository root)::

    hapticnav simulate --out runs/readme
    python -m hapticnav.viz.readme_images runs/readme docs/images

writes ``docs/images/run_<name>.png`` for every ``<name>.png`` of the run folder (at most
``--width`` px wide) and ``docs/images/run_meshcat.png``, a headless-Chromium screenshot of the
run's ``meshcat.html`` at the end of its recording (skipped, with a message, when no Chromium is
installed). No Drake import.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from hapticnav.viz.browser import find_chromium, screenshot
from hapticnav.viz.recording import HTML_NAME

#: Prefix of the written pictures.
PREFIX = "run_"


def shrink(src: Path, dst: Path, width: int, colours: int = 96) -> Path:
    """Writes ``src`` scaled down (Lanczos) to at most ``width`` px wide as ``dst``, reduced to
    a palette of ``colours`` (a plot needs few; the file stays small). Pillow comes with
    matplotlib."""
    from PIL import Image

    with Image.open(src) as image:
        image = image.convert("RGB")
        if image.width > width:
            height = round(image.height * width / image.width)
            image = image.resize((width, height), Image.Resampling.LANCZOS)
        image.quantize(colors=colours, dither=Image.Dither.NONE).save(dst, optimize=True)
    return dst


def write_readme_images(run_dir: Path, out_dir: Path, width: int = 640) -> list[Path]:
    """The pictures of ``run_dir`` in ``out_dir``; returns the written paths."""
    run_dir, out_dir = Path(run_dir), Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = [
        shrink(p, out_dir / f"{PREFIX}{p.name}", width) for p in sorted(run_dir.glob("*.png"))
    ]
    page = run_dir / HTML_NAME
    if page.is_file() and find_chromium() is not None:
        # Let the recording play to its end (its animation starts at t = 0 when the page opens).
        metrics = run_dir / "metrics.json"
        duration = json.loads(metrics.read_text())["duration_s"] if metrics.is_file() else 0.0
        shot = screenshot(
            page,
            out_dir / f"{PREFIX}meshcat_full.png",
            window_px=(1000, 700),
            virtual_time_ms=int(1000 * duration) + 4000,
            timeout_s=120.0 + 10.0 * duration,
        )
        written.append(shrink(shot, out_dir / f"{PREFIX}meshcat.png", width, colours=256))
        shot.unlink()
    elif page.is_file():
        print("no chromium: run_meshcat.png not written (apt-get install chromium)")
    return written


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("out_dir", type=Path, nargs="?", default=Path("docs/images"))
    parser.add_argument("--width", type=int, default=640, help="largest width, px")
    args = parser.parse_args(argv)
    for path in write_readme_images(args.run_dir, args.out_dir, args.width):
        print(f"wrote {path} ({path.stat().st_size // 1024} kB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
