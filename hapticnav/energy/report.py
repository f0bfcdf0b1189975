"""The energy report of a run folder: ``energy.json``, ``energy_summary.txt`` and PNGs.

:func:`energy_report` is numpy-only given the vehicle's energies; :func:`write_energy_report`
adds the files (matplotlib, imported lazily). ``hapticnav energy RUN_DIR`` calls
:func:`hapticnav.energy.run_energy_report`, which also evaluates the vehicle's energy with Drake.
"""

import json
from pathlib import Path

import numpy as np

from hapticnav.energy.ledger import (
    ATOL_J,
    RTOL,
    BlockLedger,
    LedgerParams,
    build_ledgers,
    channel_balance,
    check_passivity,
)

#: Blocks in the order of the paper's Fig. 9 (report and plots follow it).
BLOCK_ORDER = (
    "haptic_device",
    "master_controller",
    "master_side",
    "channel",
    "virtual_slave",
    "passivity_supervisor",
    "supervised_slave",
    "coupling",
    "vehicle",
)
#: Points kept per time series in energy.json.
SERIES_POINTS = 400


def _downsample(t: np.ndarray, n: int = SERIES_POINTS) -> np.ndarray:
    if len(t) <= n:
        return np.arange(len(t))
    return np.unique(np.linspace(0, len(t) - 1, n).round().astype(int))


def energy_report(logs, params: LedgerParams, vehicle_energy=None) -> tuple[dict, dict]:
    """``(report dict, ledgers)`` of a run's logs (see :mod:`hapticnav.energy.ledger`)."""
    ledgers = build_ledgers(logs, params, vehicle_energy)
    blocks = {}
    for name in BLOCK_ORDER:
        if name not in ledgers:
            continue
        b = ledgers[name]
        check = check_passivity(b, params.rtol, params.atol_J)
        idx = _downsample(b.t)
        entry = {
            "description": b.description,
            "stored_J": {
                "initial": float(b.stored[0]),
                "final": float(b.stored[-1]),
                "min": float(b.stored.min()),
                "max": float(b.stored.max()),
            },
            "flows_J": {k: float(w[-1]) for k, w in b.flows.items()},
            "supply": list(b.flows) if b.supply is None else list(b.supply),
            "allowance_J": b.allowance_J,
            "balance_residual_J": float(np.max(np.abs(b.residual()))),
            "passivity": check.as_dict(),
            "series": {
                "t": b.t[idx].tolist(),
                "stored": b.stored[idx].tolist(),
                "margin": b.margin()[idx].tolist(),
                **{f"flow.{k}": w[idx].tolist() for k, w in b.flows.items()},
            },
        }
        if name == "vehicle":
            entry["kinetic_J_final"] = float(b.kinetic[-1])
            entry["potential_J_final"] = float(b.potential[-1])
        blocks[name] = entry
    report = {
        "tolerance": {"rtol": params.rtol, "atol_J": params.atol_J, "exact_blocks_rtol": 1e-9},
        "blocks": blocks,
        "channel_balance": channel_balance(logs, params),
        "all_passive": all(b["passivity"]["passive"] for b in blocks.values()),
        "non_passive_blocks": [n for n, b in blocks.items() if not b["passivity"]["passive"]],
    }
    return report, ledgers


#: Exit codes of ``hapticnav energy`` (:func:`exit_code`; 2 is a run folder that cannot be
#: analysed, :class:`hapticnav.energy.run_folder.RunFolderError`).
EXIT_PASSIVE = 0
EXIT_RUN_DID_NOT_COMPLETE = 1
EXIT_NOT_PASSIVE = 3


def exit_code(report: dict) -> int:
    """0: the run completed and every block is passive; 1: the run did not complete (its
    ``metrics.json`` status is not ``completed``), whatever the ledgers say; 3: the run
    completed and some block is not passive."""
    run = report.get("run")
    if run is not None and not run.get("completed", False):
        return EXIT_RUN_DID_NOT_COMPLETE
    return EXIT_PASSIVE if report["all_passive"] else EXIT_NOT_PASSIVE


def _run_lines(run: dict | None) -> list[str]:
    """The run's status, when it did not complete, and a live device (empty otherwise)."""
    device = []
    if run is not None and run.get("real_device"):
        device = [
            "a live session with a real device (UDP or LCM): the handle is outside the "
            "simulation, so haptic_device, master_controller and master_side have no ledger"
        ]
    if run is None or run.get("completed", False):
        return device
    where = ""
    if run.get("stopped_at_s") is not None:
        where = f", stopped at t = {float(run['stopped_at_s']):.3f} s"
    error = f": {run['error']}" if run.get("error") else ""
    lines = [f"RUN DID NOT COMPLETE (metrics.json status {run['status']!r}{where}){error}"]
    if run.get("invalid_data"):
        lines.append(
            f"{run['invalid_data']}: the ledgers cover the samples before it "
            f"(t < {float(run['analysed_until_s']):.4f} s)"
        )
    else:
        lines.append("the ledgers cover what was logged")
    return device + lines


def summary_text(report: dict) -> str:
    """A short human-readable summary of ``report``."""
    run_lines = _run_lines(report.get("run"))
    lines = (
        run_lines
        + ([""] if run_lines else [])
        + [
            "Energy report (J; margin = supplied - stored change, >= -tolerance means passive)",
            f"tolerance: rtol {report['tolerance']['rtol']} of the energies involved + "
            f"{report['tolerance']['atol_J']} J",
            "",
            f"{'block':<22}{'passive':>8}{'worst margin':>14}{'at t (s)':>10}{'tolerance':>12}"
            f"{'final margin':>14}{'stored end':>12}",
        ]
    )
    for name, b in report["blocks"].items():
        p = b["passivity"]
        lines.append(
            f"{name:<22}{'yes' if p['passive'] else 'NO':>8}{p['worst_margin_J']:>14.4g}"
            f"{p['worst_time_s']:>10.2f}{p['tolerance_J']:>12.3g}{p['final_margin_J']:>14.4g}"
            f"{b['stored_J']['final']:>12.4g}"
        )
    cb = report.get("channel_balance")
    if cb:
        lines += [
            "",
            f"channel (delay {cb['delay_s']:.3f} s): sent {cb['sent_J']:.4g} = delivered "
            f"{cb['delivered_J']:.4g} + in transit {cb['in_transit_J']:.4g} + lost "
            f"{cb['lost_J']:.4g} (closure error {cb['closure_error_J']:.2g} J); "
            f"max |delivered(t) - sent(t - d)| = {cb['delay_error_J']:.2g} J",
        ]
    bad = report["non_passive_blocks"]
    lines += ["", "all blocks passive" if not bad else "NOT passive: " + ", ".join(bad)]
    run = report.get("run")
    if run is not None and not run.get("completed", False):
        lines.append(f"the run did not complete ({run['status']}): not a valid run")
    return "\n".join(lines) + "\n"


def write_energy_report(out_dir, report: dict, ledgers: dict[str, BlockLedger], logs) -> list:
    """Writes energy.json, energy_summary.txt and the PNGs; returns the paths."""
    out = Path(out_dir)
    paths = [out / "energy.json", out / "energy_summary.txt"]
    paths[0].write_text(json.dumps(report, indent=1) + "\n")
    paths[1].write_text(summary_text(report))
    paths += write_energy_plots(out, ledgers, logs)
    return paths


# ------------------------------------------------------------------------------------------
# Plots (in the manner of the energy-tank papers: tank level, port powers, stacked flows).


def write_energy_plots(out: Path, ledgers: dict[str, BlockLedger], logs) -> list:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    if "passivity_supervisor.tank_energy" in logs:
        t = logs["passivity_supervisor.tank_energy.time"]
        fig, axes = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
        axes[0].plot(t, logs["passivity_supervisor.tank_energy"][:, 0], "k", label="T")
        axes[0].set_ylabel("tank energy (J)")
        axes[0].legend(loc="best")
        axes[0].grid(alpha=0.3)
        if "passivity_supervisor.scaling" in logs:
            s = logs["passivity_supervisor.scaling"]
            for j, name in enumerate(("master", "coupling", "vision")):
                axes[1].plot(logs["passivity_supervisor.scaling.time"], s[:, j], label=name)
        axes[1].set_ylabel("scaling")
        axes[1].set_xlabel("t (s)")
        axes[1].legend(loc="best")
        axes[1].grid(alpha=0.3)
        fig.tight_layout()
        path = out / "energy_tank.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)

    panels = []
    if "haptic_device.port_powers" in logs:
        panels.append(("haptic device", "haptic_device.port_powers", ["operator", "feedback"]))
    if "virtual_slave.port_powers" in logs:
        panels.append(
            ("virtual slave", "virtual_slave.port_powers", ["master (f_v^m)", "coupling", "vision"])
        )
    extra = [
        n
        for n in (
            "passivity_supervisor.dissipated_power",
            "passivity_supervisor.received_power",
            "passivity_supervisor.injected_power",
        )
        if n in logs
    ]
    if panels or extra:
        rows = len(panels) + (1 if extra else 0)
        fig, axes = plt.subplots(rows, 1, figsize=(9, 2.6 * rows), sharex=True, squeeze=False)
        for ax, (title, key, labels) in zip(axes[:, 0], panels, strict=False):
            for j, label in enumerate(labels):
                ax.plot(logs[key + ".time"], logs[key][:, j], lw=0.8, label=label)
            ax.set_ylabel(f"{title}\npower (W)")
            ax.legend(loc="best", fontsize=8)
            ax.grid(alpha=0.3)
        if extra:
            ax = axes[-1, 0]
            for key in extra:
                ax.plot(logs[key + ".time"], logs[key][:, 0], lw=0.8, label=key.split(".")[1])
            ax.set_ylabel("tank\npower (W)")
            ax.legend(loc="best", fontsize=8)
            ax.grid(alpha=0.3)
        axes[-1, 0].set_xlabel("t (s)")
        fig.tight_layout()
        path = out / "energy_port_powers.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)

    names = [n for n in BLOCK_ORDER if n in ledgers]
    if names:
        cols = 3
        rows = (len(names) + cols - 1) // cols
        fig, axes = plt.subplots(rows, cols, figsize=(15, 3.3 * rows), squeeze=False)
        for ax, name in zip(axes.flat, names, strict=False):
            b = ledgers[name]
            pos = {k: np.maximum(w, 0.0) for k, w in b.flows.items()}
            neg = {k: np.minimum(w, 0.0) for k, w in b.flows.items()}
            colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
            keys = list(b.flows)
            for part in (pos, neg):
                ax.stackplot(
                    b.t,
                    *[part[k] for k in keys],
                    colors=[colors[i % len(colors)] for i in range(len(keys))],
                    alpha=0.55,
                    labels=keys if part is pos else (),
                )
            ax.plot(b.t, b.stored - b.stored[0], "k", lw=1.2, label="stored - stored(0)")
            ax.plot(b.t, b.margin(), "r--", lw=1.0, label="passivity margin")
            ax.set_title(name, fontsize=10)
            ax.grid(alpha=0.3)
            ax.legend(loc="upper left", fontsize=7)
            ax.set_xlabel("t (s)")
            ax.set_ylabel("J")
        for ax in list(axes.flat)[len(names) :]:
            ax.axis("off")
        fig.suptitle("Cumulative energy flows per block (into the block > 0, out < 0)")
        fig.tight_layout()
        path = out / "energy_flows.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        written.append(path)
    return written


__all__ = [
    "ATOL_J",
    "BLOCK_ORDER",
    "EXIT_NOT_PASSIVE",
    "EXIT_PASSIVE",
    "EXIT_RUN_DID_NOT_COMPLETE",
    "RTOL",
    "energy_report",
    "exit_code",
    "summary_text",
    "write_energy_report",
    "write_energy_plots",
]
