"""The ``energy`` and ``sweep`` subcommands of ``hapticnav`` (wired in :mod:`hapticnav.cli`).

- ``hapticnav energy RUN_DIR [--no-plots]``: the energy report of a run folder
  (``energy.json``, ``energy_summary.txt``, ``energy_tank.png``, ``energy_port_powers.png``,
  ``energy_flows.png``); exit codes (:mod:`hapticnav.energy.command`): 0 every block passive,
  1 the run did not complete, 2 a folder that cannot be analysed, 3 some block not passive.
- ``hapticnav sweep [SCENARIO] --param FIELD=V1,V2,... [--param ...] [--seeds N]
  [--duration S] [--set FIELD=VALUE ...] [--out DIR] [--scheduler ADDRESS] [--workers N]
  [--retry-failed]``: a grid of full simulations on Dask (:mod:`hapticnav.sweep`).
"""

from __future__ import annotations

import time
from pathlib import Path

from hapticnav.errors import ConfigError

COMMANDS = ("energy", "sweep")


def add_commands(sub) -> None:
    """Adds the subcommands to ``argparse`` subparsers ``sub``."""
    en = sub.add_parser("energy", help="energy ledger and passivity checks of a run folder")
    en.add_argument("run_dir", help="a run folder written by 'hapticnav simulate'")
    en.add_argument("--no-plots", action="store_true", help="only energy.json and the summary")

    sw = sub.add_parser("sweep", help="a grid of simulations on Dask, tabulated and plotted")
    sw.add_argument("scenario", nargs="?", help="scenario YAML (default: scenarios/default.yaml)")
    sw.add_argument(
        "--param",
        action="append",
        default=[],
        required=True,
        metavar="FIELD=V1,V2,...",
        help="a swept scenario field and its values, e.g. channel.delay_s=0,0.1,0.5 (repeat)",
    )
    sw.add_argument("--seeds", type=int, help="run each grid point with seeds 0..N-1")
    sw.add_argument("--duration", type=float, help="override duration_s of every run, s")
    sw.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="a fixed override applied to every run")  # fmt: skip
    sw.add_argument("--out", help="sweep folder (default: runs/sweep-<scenario>-<date-time>)")
    sw.add_argument("--scheduler", help="address of an existing Dask scheduler (tcp://host:port)")
    sw.add_argument("--workers", type=int, help="LocalCluster worker processes (default: cores)")
    sw.add_argument("--retry-failed", action="store_true", help="re-run failed grid points")
    sw.add_argument("--energy-bound", type=float, help="stability bound on max KE, J (5)")
    sw.add_argument("--error-bound", type=float, help="stability bound on max error, m (1)")
    sw.add_argument("--haptic-power-bound", type=float,
                    help="stability bound on the RMS power at the hand, W (1)")  # fmt: skip


def run_command(args) -> int:
    if args.command == "energy":
        return _energy(args)
    return _sweep(args)


def _energy(args) -> int:
    from hapticnav.energy.command import energy_command

    return energy_command(args.run_dir, plots=not args.no_plots)


def _sweep(args) -> int:
    from hapticnav.sweep import (
        DEFAULT_BASE_OVERRIDES,
        SweepSpec,
        main_progress,
        parse_param,
        run_sweep,
    )

    params = [parse_param(p) for p in args.param]
    base = list(DEFAULT_BASE_OVERRIDES) + list(args.set)
    if args.duration is not None:
        if not args.duration > 0:
            raise ConfigError(f"--duration: got {args.duration!r}; allowed: a number > 0")
        base.append(f"duration_s={args.duration!r}")
    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"--workers: got {args.workers!r}; allowed: an integer >= 1")
    if args.out:
        out = Path(args.out)
    else:
        stem = Path(args.scenario).stem if args.scenario else "default"
        out = Path("runs") / f"sweep-{stem}-{time.strftime('%Y%m%d-%H%M%S')}"
    spec = SweepSpec(
        scenario=args.scenario,
        params=params,
        out_dir=out,
        seeds=args.seeds,
        base_overrides=base,
        retry_failed=args.retry_failed,
    )
    for name, attr, value in (
        ("--energy-bound", "energy_bound_J", args.energy_bound),
        ("--error-bound", "error_bound_m", args.error_bound),
        ("--haptic-power-bound", "haptic_power_bound_W", args.haptic_power_bound),
    ):
        if value is not None:
            if not value > 0:
                raise ConfigError(f"{name}: got {value!r}; allowed: a number > 0")
            setattr(spec, attr, value)
    rows = run_sweep(spec, scheduler=args.scheduler, workers=args.workers, progress=main_progress)
    failed = sum(1 for r in rows if r.get("status") != "completed")
    print(f"sweep folder: {out}  ({len(rows)} points, {failed} failed)")
    print(f"  {out / 'sweep.md'}\n  {out / 'sweep.csv'}\n  {out / 'sweep.png'}")
    return 0
