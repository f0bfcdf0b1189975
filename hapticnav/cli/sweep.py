"""``hapticnav sweep [SCENARIO] --param FIELD=V1,V2,... [--param ...] [--seeds N]
[--duration S] [--set FIELD=VALUE ...] [--out DIR] [--scheduler ADDRESS] [--workers N]
[--retry-failed]``: a grid of full simulations on Dask (:mod:`hapticnav.simulation.sweep`)."""

from __future__ import annotations

from pathlib import Path

from hapticnav.cli._common import add_scenario_argument, check_duration, default_out
from hapticnav.common.errors import ConfigError
from hapticnav.simulation.sweep import main_progress, run_sweep
from hapticnav.simulation.sweep_spec import DEFAULT_BASE_OVERRIDES, SweepSpec, parse_param


def add_parser(sub) -> None:
    sw = sub.add_parser("sweep", help="a grid of simulations on Dask, tabulated and plotted")
    add_scenario_argument(sw)
    sw.add_argument(
        "--param",
        action="append",
        default=[],
        required=True,
        metavar="FIELD=V1,V2,...",
        help="a swept scenario field and its values, e.g. channel.delay_s=0,0.1,0.5 (repeat); "
        "scenario=A.yaml,B.yaml sweeps scenario files",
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
    params = [parse_param(p) for p in args.param]
    base = list(DEFAULT_BASE_OVERRIDES) + list(args.set)
    check_duration(args.duration)
    if args.duration is not None:
        base.append(f"duration_s={args.duration!r}")
    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"--workers: got {args.workers!r}; allowed: an integer >= 1")
    out = Path(args.out) if args.out else default_out(args, "sweep-")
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
