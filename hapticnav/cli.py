"""The ``hapticnav`` command line.

- ``hapticnav simulate [SCENARIO] [--out DIR] [--duration S] [--set dotted.field=VALUE ...]
  [--meshcat] [--realtime] [--no-record]``
- ``hapticnav diagram [SCENARIO] [--out DIR] [--max-depth N]``
- ``hapticnav energy RUN_DIR`` and ``hapticnav sweep [SCENARIO] --param FIELD=V1,V2 ...``
  (:mod:`hapticnav.energy_cli`)

Bad input (scenario file, ``--set``, arguments) prints one line naming the field, the value and
what is allowed, and exits with code 2; a simulation that fails midway exits with code 1 after
writing what it logged.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

from hapticnav.errors import ConfigError


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own errors: exit 2, one line
        self.exit(2, f"hapticnav: error: {message}\n")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="hapticnav", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    sim = sub.add_parser("simulate", help="run a scenario and write a run folder")
    sim.add_argument("scenario", nargs="?", help="scenario YAML (default: scenarios/default.yaml)")
    sim.add_argument("--out", help="run folder (default: runs/<scenario>-<date-time>)")
    sim.add_argument("--duration", type=float, help="override duration_s, s")
    sim.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override any scenario field, e.g. --set low_level_controller.rate_hz=250",
    )
    sim.add_argument("--quiet", action="store_true", help="no progress bar")
    sim.add_argument(
        "--meshcat", action="store_true", help="serve the Meshcat scene live (URL printed)"
    )
    sim.add_argument("--realtime", action="store_true", help="pace the simulation to real time")
    sim.add_argument(
        "--no-record",
        action="store_true",
        help="do not record meshcat.html (same as --set viewer.record=false)",
    )

    dia = sub.add_parser("diagram", help="write the graphviz drawing of the built Diagram")
    dia.add_argument("scenario", nargs="?", help="scenario YAML (default: scenarios/default.yaml)")
    dia.add_argument("--out", default="diagrams", help="output folder (default: diagrams)")
    dia.add_argument("--max-depth", type=int, default=1, help="graphviz nesting depth")
    dia.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE")

    from hapticnav.energy_cli import add_commands

    add_commands(sub)  # energy, sweep
    return p


def _load(args):
    from hapticnav.scenario import load_scenario

    overrides = list(args.set)
    if getattr(args, "no_record", False):
        overrides.append("viewer.record=false")
    if getattr(args, "duration", None) is not None:
        if not args.duration > 0:
            raise ConfigError(f"--duration: got {args.duration!r}; allowed: a number > 0")
        overrides.append(f"duration_s={args.duration!r}")
    return load_scenario(args.scenario, overrides=overrides)


def _simulate(args) -> int:
    from hapticnav.run import RunFailed, run

    scenario = _load(args)
    if args.out:
        out = Path(args.out)
    else:
        stem = Path(args.scenario).stem if args.scenario else "default"
        out = Path("runs") / f"{stem}-{time.strftime('%Y%m%d-%H%M%S')}"
    meshcat = None
    if args.meshcat:
        from hapticnav.viz.recording import new_meshcat

        meshcat = new_meshcat()
        print(f"meshcat: {meshcat.web_url()}", flush=True)
    try:
        result = run(
            scenario,
            out_dir=out,
            progress=not args.quiet,
            meshcat=meshcat,
            realtime_rate=1.0 if args.realtime else 0.0,
        )
    except RunFailed as e:
        print(f"hapticnav: {e}", file=sys.stderr)
        return 1
    m = result.metrics
    print(f"run folder: {result.out_dir}")
    for key in ("duration_s", "real_time_factor", "min_clearance_m", "collisions"):
        if key in m:
            print(f"  {key}: {m[key]:.4g}" if isinstance(m[key], float) else f"  {key}: {m[key]}")
    if meshcat is not None and sys.stdin.isatty():
        input(f"meshcat: {meshcat.web_url()} holds the scene (and its replay); Enter to exit ")
    return 0


def write_diagram(scenario, out_dir: Path, max_depth: int = 1) -> list[Path]:
    """Writes ``hapticnav.dot`` (always) and ``hapticnav.svg`` (when graphviz ``dot`` exists)."""
    from hapticnav.builder import build_diagram

    built = build_diagram(scenario)
    out_dir.mkdir(parents=True, exist_ok=True)
    dot = built.diagram.GetGraphvizString(max_depth=max_depth)
    written = [out_dir / "hapticnav.dot"]
    written[0].write_text(dot)
    if shutil.which("dot"):
        import pydot

        (graph,) = pydot.graph_from_dot_data(dot)
        svg = out_dir / "hapticnav.svg"
        graph.write_svg(str(svg))
        written.append(svg)
    return written


def _diagram(args) -> int:
    scenario = _load(args)
    written = write_diagram(scenario, Path(args.out), args.max_depth)
    for path in written:
        print(f"wrote {path}")
    if len(written) == 1:
        print("(no 'dot' program: install graphviz, e.g. apt-get install graphviz, for the SVG)")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``hapticnav`` console script."""
    args = _parser().parse_args(argv)
    try:
        if args.command == "simulate":
            return _simulate(args)
        if args.command in ("energy", "sweep"):
            from hapticnav.energy_cli import run_command

            return run_command(args)
        return _diagram(args)
    except ConfigError as e:
        print(f"hapticnav: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
