"""A sweep's tables and plot, made from its result rows (one per grid point,
:mod:`hapticnav.simulation.sweep_point`): ``sweep.csv`` (every column), ``sweep.md`` (short
headers), ``sweep.png`` (each metric against the first swept field), and :func:`pivot_table`
with :func:`stability_cell` for a script's own table (``examples/delay_sweep.py``).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import yaml

from hapticnav.common.yaml12 import yaml_load
from hapticnav.simulation.sweep_point import jsonable
from hapticnav.simulation.sweep_spec import SCENARIO_FIELD, SweepSpec, value_text

#: The columns of ``sweep.csv`` after the swept fields (the keys of a result row).
COLUMNS = [
    "status",
    "stable",
    "max_energy_J",
    "max_position_error_m",
    "collisions",
    "haptic_power_rms_W",
    "passivity_margin_J",
    "passivity_margin_rel",
    "non_passive_blocks",
    "transparency_rms_N",
    "transparency_rel",
    "tank_min_J",
    "supervisor_active_fraction",
    "duration_s",
    "wall_time_s",
    "error",
]


def _row_values(row: dict, spec: SweepSpec) -> dict:
    point = {}
    if row.get("scenario") is not None:
        point[SCENARIO_FIELD] = str(row["scenario"])
    for item in row.get("overrides", []):
        k, v = item.split("=", 1)
        point[k] = v
    return point


def _fmt(value) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if not math.isfinite(value):
            return str(value)
        return f"{value:.4g}"
    return "" if value is None else str(value)


def write_tables(out: Path, spec: SweepSpec, points, rows: list[dict], plots: bool = True):
    """Writes ``sweep.csv``, ``sweep.md`` (and ``sweep.png``) from the rows so far."""
    fields = [f for p in spec.params for f in p.fields] + (["seed"] if spec.seeds else [])
    with open(out / "sweep.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(fields + COLUMNS)
        for row in rows:
            values = _row_values(row, spec)
            cells = [values.get(k, "") for k in fields if k != "seed"]
            if spec.seeds:
                cells.append(values.get("random_seed", ""))
            w.writerow(cells + [jsonable(row.get(c, "")) for c in COLUMNS])
    (out / "sweep.md").write_text(markdown_table(spec, rows))
    if plots and rows:
        write_sweep_plot(out / "sweep.png", spec, rows)


#: Columns of the Markdown table (short headers).
MD_COLUMNS = [
    ("status", "status"),
    ("stable", "stable"),
    ("max_energy_J", "max KE (J)"),
    ("max_position_error_m", "max error (m)"),
    ("collisions", "collisions"),
    ("haptic_power_rms_W", "hand power RMS (W)"),
    ("passivity_margin_J", "worst margin (J)"),
    ("transparency_rms_N", "transparency RMS (N)"),
    ("tank_min_J", "tank min (J)"),
    ("supervisor_active_fraction", "scaled (%)"),
]


def markdown_table(spec: SweepSpec, rows: list[dict]) -> str:
    fields = [f for p in spec.params for f in p.fields] + (["random_seed"] if spec.seeds else [])
    head = fields + [h for _, h in MD_COLUMNS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        values = _row_values(row, spec)
        cells = [f"`{values.get(k, '')}`" for k in fields]
        for key, _ in MD_COLUMNS:
            v = row.get(key, "")
            if key == "supervisor_active_fraction" and isinstance(v, float):
                v = f"{100 * v:.1f}"
            cells.append(_fmt(v))
        if row.get("status") == "failed" and row.get("error"):
            cells[len(fields)] = "failed: " + row["error"][:80].replace("|", "/")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _as_number(text):
    try:
        return float(yaml_load(text))
    except (TypeError, ValueError, yaml.YAMLError):
        return None


def write_sweep_plot(path: Path, spec: SweepSpec, rows: list[dict]) -> None:
    """Each metric against the first swept field, one line per combination of the others."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x_field = spec.params[0].field
    others = [f for p in spec.params[1:] for f in p.fields]
    metrics = [
        ("haptic_power_rms_W", "RMS power at the hand (W)", True),
        ("max_position_error_m", "max |x_r - x_v| (m)", True),
        ("max_energy_J", "max KE of slave + vehicle (J)", True),
        ("passivity_margin_J", "worst passivity margin,\nsupervised slave (J)", False),
        ("transparency_rms_N", "transparency: RMS |f_f - F_env| (N)", False),
        ("supervisor_active_fraction", "slave supervisor scaling (fraction)", False),
    ]
    groups: dict[tuple, list] = {}
    for row in rows:
        values = _row_values(row, spec)
        groups.setdefault(tuple(values.get(k, "") for k in others), []).append((values, row))
    x_values = [str(value_text(v)) for v in spec.params[0].values]
    numeric = all(_as_number(v) is not None for v in x_values)
    fig, axes = plt.subplots(2, 3, figsize=(15, 7.5))
    for ax, (key, label, log) in zip(axes.flat, metrics, strict=True):
        for group, items in groups.items():
            by_x: dict[str, list] = {}
            for values, row in items:
                v = row.get(key)
                if isinstance(v, (int, float)) and not isinstance(v, bool):
                    by_x.setdefault(values.get(x_field, ""), []).append((float(v), row))
            xs, ys, bad = [], [], []
            for i, xv in enumerate(x_values):
                if xv not in by_x:
                    continue
                finite = [y for y, _ in by_x[xv] if math.isfinite(y)]
                if not finite:
                    continue
                x = _as_number(xv) if numeric else i
                xs.append(x)
                ys.append(float(np.mean(finite)))
                bad.append(not all(r.get("stable") for _, r in by_x[xv]))
            if not xs:
                continue
            name = ", ".join(f"{k.split('.')[-1]}={v}" for k, v in zip(others, group, strict=True))
            name = name or "all"
            (line,) = ax.plot(xs, ys, "-o", label=name)
            bx = [x for x, b in zip(xs, bad, strict=True) if b]
            by = [y for y, b in zip(ys, bad, strict=True) if b]
            if bx:
                ax.plot(bx, by, "x", color="red", ms=11, mew=2.5)
        if key == "max_energy_J":
            ax.axhline(spec.energy_bound_J, color="red", lw=0.8, ls=":")
        if key == "max_position_error_m":
            ax.axhline(spec.error_bound_m, color="red", lw=0.8, ls=":")
        if key == "haptic_power_rms_W":
            ax.axhline(spec.haptic_power_bound_W, color="red", lw=0.8, ls=":")
        if key == "passivity_margin_J":
            ax.axhline(0.0, color="k", lw=0.8)
            ax.set_yscale("symlog", linthresh=1e-2)
        elif log:
            ax.set_yscale("log")
        ax.set_ylabel(label)
        ax.set_xlabel(x_field)
        if not numeric:
            ax.set_xticks(range(len(x_values)), x_values)
        ax.grid(alpha=0.3)
    for ax in axes.flat:
        handles, labels = ax.get_legend_handles_labels()
        if handles:
            fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 3), fontsize=9)
            break
    fig.suptitle("Sweep (red x: unstable or failed; dotted: stability bound)")
    rows_of_legend = (len(groups) + 2) // 3
    fig.tight_layout(rect=(0, 0.04 * rows_of_legend + 0.01, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def pivot_table(
    rows: list[dict], row_field: str, col_fields: list[str], cells, title: str = ""
) -> str:
    """A Markdown table with one row per value of ``row_field`` and one column per combination
    of ``col_fields``; ``cells(row) -> str`` formats a grid point (seeds: the first one)."""
    table: dict[str, dict[str, str]] = {}
    columns: list[str] = []
    for row in rows:
        values = {}
        for item in row.get("overrides", []):
            k, v = item.split("=", 1)
            values[k] = v
        col = ", ".join(f"{f.split('.')[-1]}={values.get(f, '')}" for f in col_fields)
        if col not in columns:
            columns.append(col)
        table.setdefault(values.get(row_field, ""), {}).setdefault(col, cells(row))
    head = [title or row_field] + columns
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for key, by_col in table.items():
        lines.append("| " + " | ".join([key] + [by_col.get(c, "") for c in columns]) + " |")
    return "\n".join(lines) + "\n"


def stability_cell(row: dict) -> str:
    """``stable`` / ``UNSTABLE`` with the figures behind it (for :func:`pivot_table`)."""
    if row.get("status") != "completed" and not row.get("max_energy_J"):
        return "failed"
    verdict = "stable" if row.get("stable") else "**UNSTABLE**"
    return (
        f"{verdict}: hand {_fmt(row.get('haptic_power_rms_W'))} W, err "
        f"{_fmt(row.get('max_position_error_m'))} m, transp. "
        f"{_fmt(row.get('transparency_rms_N'))} N"
    )
