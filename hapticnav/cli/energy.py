"""``hapticnav energy RUN_DIR [--no-plots]``: the energy report of a run folder
(``energy.json``, ``energy_summary.txt``, ``energy_tank.png``, ``energy_port_powers.png``,
``energy_flows.png``); exit code 0 when every block passes its passivity check, 3 otherwise."""

from __future__ import annotations

from pathlib import Path

from hapticnav.common.errors import ConfigError
from hapticnav.energy import run_energy_report, summary_text


def add_parser(sub) -> None:
    en = sub.add_parser("energy", help="energy ledger and passivity checks of a run folder")
    en.add_argument("run_dir", help="a run folder written by 'hapticnav simulate'")
    en.add_argument("--no-plots", action="store_true", help="only energy.json and the summary")


def run_command(args) -> int:
    run_dir = Path(args.run_dir)
    if not (run_dir / "logs.npz").is_file() or not (run_dir / "scenario.yaml").is_file():
        raise ConfigError(
            f"RUN_DIR: got {str(run_dir)!r}; allowed: a run folder with logs.npz and scenario.yaml"
        )
    report = run_energy_report(run_dir, plots=not args.no_plots)
    print(summary_text(report), end="")
    print(f"wrote {run_dir / 'energy.json'}")
    return 0 if report["all_passive"] else 3
