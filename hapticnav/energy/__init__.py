"""Energy analysis of a run: per-block ledgers, passivity checks, the energy report.

The ledger and the checks (:mod:`hapticnav.energy.ledger`, :mod:`hapticnav.energy.powers`) are
plain numpy and work on any ``logs.npz``-like dict. :func:`run_energy_report` is what
``hapticnav energy RUN_DIR`` does: it also rebuilds the run's plant to evaluate the vehicle's
kinetic and potential energy with Drake (:mod:`hapticnav.analysis.vehicle_energy`).
"""

from pathlib import Path

import numpy as np

from hapticnav.energy.ledger import (
    BlockLedger,
    LedgerParams,
    PassivityCheck,
    build_ledgers,
    channel_balance,
    check_passivity,
)
from hapticnav.energy.report import energy_report, summary_text, write_energy_report


def load_logs(run_dir) -> dict[str, np.ndarray]:
    """The run folder's ``logs.npz`` as a dict."""
    path = Path(run_dir) / "logs.npz"
    if not path.is_file():
        from hapticnav.common.errors import ConfigError

        raise ConfigError(f"RUN_DIR: got {str(run_dir)!r}; allowed: a run folder with logs.npz")
    with np.load(path) as data:
        return {k: data[k] for k in data.files}


def run_energy_report(run_dir, *, plots: bool = True, scenario=None) -> dict:
    """Builds the energy report of ``run_dir`` and writes it there; returns the report.

    The vehicle's energies come from Drake (the plant rebuilt from ``scenario.yaml``, or from
    ``scenario`` when given).
    """
    from hapticnav.analysis.vehicle_energy import vehicle_energies
    from hapticnav.config.scenario import load_scenario

    run_dir = Path(run_dir)
    logs = load_logs(run_dir)
    if scenario is None:
        scenario = load_scenario(run_dir / "scenario.yaml")
    vehicle = None
    rotors = ratios = None
    if "plant.vehicle_state" in logs and len(logs["plant.vehicle_state"]):
        ke, pe, rotors, ratios = vehicle_energies(scenario, logs["plant.vehicle_state"])
        vehicle = (ke, pe)
    params = LedgerParams.from_scenario(scenario, rotors, ratios)
    report, ledgers = energy_report(logs, params, vehicle)
    report["run_dir"] = str(run_dir)
    if plots:
        write_energy_report(run_dir, report, ledgers, logs)
    else:
        import json

        (run_dir / "energy.json").write_text(json.dumps(report, indent=1) + "\n")
        (run_dir / "energy_summary.txt").write_text(summary_text(report))
    return report


__all__ = [
    "BlockLedger",
    "LedgerParams",
    "PassivityCheck",
    "build_ledgers",
    "channel_balance",
    "check_passivity",
    "energy_report",
    "load_logs",
    "run_energy_report",
    "summary_text",
    "write_energy_report",
]
