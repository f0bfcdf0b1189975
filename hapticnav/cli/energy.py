"""``hapticnav energy RUN_DIR [--no-plots]``: the energy report of a run folder
(``energy.json``, ``energy_summary.txt``, ``energy_tank.png``, ``energy_port_powers.png``,
``energy_flows.png``); exit codes (:mod:`hapticnav.energy.command`): 0 every block passive,
1 the run did not complete, 2 a folder that cannot be analysed, 3 some block not passive."""

from __future__ import annotations

from hapticnav.energy.command import energy_command


def add_parser(sub) -> None:
    en = sub.add_parser("energy", help="energy ledger and passivity checks of a run folder")
    en.add_argument("run_dir", help="a run folder written by 'hapticnav simulate'")
    en.add_argument("--no-plots", action="store_true", help="only energy.json and the summary")


def run_command(args) -> int:
    return energy_command(args.run_dir, plots=not args.no_plots)
