"""One grid point of a sweep, run on a Dask worker (arguments and result are plain data): a
complete :func:`hapticnav.simulation.run.run` in its own run folder and the row of what it
measured:

- stability: ``stable`` = the run completed, no collision, the largest kinetic energy of the
  virtual slave + vehicle stayed below ``energy_bound_J``, the largest vehicle-to-slave
  position error below ``error_bound_m``, and the RMS power through the haptic feedback port
  (haptic-on samples) below ``haptic_power_bound_W`` (``max_energy_J``,
  ``max_position_error_m``, ``collisions``, ``haptic_power_rms_W``). The last one catches the
  typical instability of a delayed haptic loop: a saturated limit cycle ("buzz") at the hand,
  which the force limit and the workspace keep bounded but which pumps watts through the
  handle (a stable run exchanges tens of mW);
- passivity: the worst margin of the supervised slave (virtual slave + supervisor, the element
  the supervisor makes passive; :mod:`hapticnav.energy.ledger`) and the blocks that failed
  their check;
- transparency: RMS over the haptic-on samples of ``|f_f - (F_c + F_V)|``, the feedback force
  the operator feels (scaled by the master-side tank when there is one) against the
  environment force on the virtual slave
  (``transparency_rms_N``, and relative to the RMS environment force);
- the supervisor's activity: ``tank_min_J``, ``supervisor_active_fraction`` (samples with a
  scale factor below 1).
"""

from __future__ import annotations

import json
import math
import time
import traceback
from pathlib import Path

import numpy as np

from hapticnav.common.errors import one_line
from hapticnav.common.labels import ANGULAR_VELOCITY, STATE_LABELS, VELOCITY, XYZ, columns
from hapticnav.config.scenario import load_scenario
from hapticnav.energy import run_energy_report
from hapticnav.simulation.run import RunFailed, run
from hapticnav.simulation.sweep_spec import ENERGY_BOUND_J, ERROR_BOUND_M, HAPTIC_POWER_BOUND_W


def run_point(
    scenario: str | None,
    overrides: list[str],
    out_dir: str,
    key: str,
    base_overrides: list[str],
    energy_bound_J: float = ENERGY_BOUND_J,
    error_bound_m: float = ERROR_BOUND_M,
    haptic_power_bound_W: float = HAPTIC_POWER_BOUND_W,
    scenario_sha: str = "",
) -> dict:
    """Simulates one grid point into ``out_dir`` and returns (and writes) its result row.

    Never raises: a bad override, a failed simulation or a failed analysis is a row with
    ``status`` "failed" and the ``error``.
    """
    start = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    row = {"key": key, "overrides": overrides, "base_overrides": base_overrides,
           "scenario_sha": scenario_sha, "scenario": scenario}  # fmt: skip
    try:
        sc = load_scenario(scenario, overrides=list(base_overrides) + list(overrides))
        try:
            result = run(sc, out_dir=out, progress=False, overwrite=True)
            metrics, status, error = result.metrics, "completed", ""
        except RunFailed as e:
            metrics = json.loads((out / "metrics.json").read_text())
            status, error = e.status, str(e)
        row.update(status=status, error=error)
        bounds = (energy_bound_J, error_bound_m, haptic_power_bound_W)
        row.update(_point_metrics(out, sc, metrics, bounds, status))
        report = run_energy_report(out, plots=False, scenario=sc)
        row.update(_passivity_metrics(report))
    except Exception as e:  # noqa: BLE001 - any failure becomes a row
        row["status"] = "failed"
        row["error"] = one_line(e)
        row["traceback"] = traceback.format_exc(limit=5)
        row.setdefault("stable", False)
    row["wall_time_s"] = time.perf_counter() - start
    (out / "result.json").write_text(json.dumps(jsonable(row), indent=1) + "\n")
    return jsonable(row)


def jsonable(obj):
    if isinstance(obj, dict):
        return {k: jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        return float(obj) if math.isfinite(obj) else str(float(obj))
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def _point_metrics(out: Path, scenario, metrics: dict, bounds, status) -> dict:
    energy_bound, error_bound, haptic_bound = bounds
    with np.load(out / "logs.npz") as data:
        logs = {k: data[k] for k in data.files}
    row = {
        "duration_s": metrics.get("duration_s", 0.0),
        "collisions": int(metrics.get("collisions", 0)),
        "tank_min_J": metrics.get("tank_min_J", float("nan")),
    }
    ke = np.zeros(0)
    if "virtual_slave.kinetic_energy" in logs and "plant.vehicle_state" in logs:
        x = logs["plant.vehicle_state"]
        m = float(scenario.vehicle.mass_kg)
        J = np.asarray(scenario.vehicle.inertia_kg_m2, float)
        # Vehicle KE here only bounds the run (translational + body-rate approximation); the
        # energy report takes it from Drake.
        v, w = columns(x, STATE_LABELS, *VELOCITY), columns(x, STATE_LABELS, *ANGULAR_VELOCITY)
        ke_vehicle = 0.5 * m * np.sum(v**2, axis=1) + 0.5 * np.max(J) * np.sum(w**2, axis=1)
        n = min(len(ke_vehicle), len(logs["virtual_slave.kinetic_energy"]))
        ke = ke_vehicle[:n] + logs["virtual_slave.kinetic_energy"][:n, 0]
    row["max_energy_J"] = float(np.max(ke)) if len(ke) and np.all(np.isfinite(ke)) else math.inf
    err = math.inf
    if "virtual_slave.x_v" in logs and "plant.vehicle_state" in logs:
        n = min(len(logs["virtual_slave.x_v"]), len(logs["plant.vehicle_state"]))
        p = columns(logs["plant.vehicle_state"][:n], STATE_LABELS, *XYZ)
        e = np.linalg.norm(p - logs["virtual_slave.x_v"][:n], axis=1)
        err = float(np.max(e)) if n and np.all(np.isfinite(e)) else math.inf
    row["max_position_error_m"] = err
    haptic = 0.0
    if "haptic_device.port_powers" in logs and len(logs["haptic_device.port_powers"]):
        p_fb = logs["haptic_device.port_powers"][:, 1]
        on = np.ones(len(p_fb), bool)
        if "operator.haptic_on" in logs and len(logs["operator.haptic_on"]) == len(p_fb):
            on = logs["operator.haptic_on"][:, 0] >= 0.5
        haptic = float(np.sqrt(np.mean(p_fb[on] ** 2))) if on.any() else 0.0
        haptic = haptic if math.isfinite(haptic) else math.inf
    row["haptic_power_rms_W"] = haptic
    row["stable"] = bool(
        status == "completed"
        and row["collisions"] == 0
        and row["max_energy_J"] < energy_bound
        and err < error_bound
        and haptic < haptic_bound
    )
    keys = ("master_controller.f_f", "low_level_controller.F_c", "vision_force.F_V")
    if all(k in logs for k in keys):
        n = min(len(logs[k]) for k in keys)
        f_f = logs["master_controller.f_f"][:n]
        if "master_supervisor.scaling" in logs:
            f_f = f_f * logs["master_supervisor.scaling"][:n]
        F_env = logs["low_level_controller.F_c"][:n] + logs["vision_force.F_V"][:n]
        on = np.ones(n, bool)
        if "operator.haptic_on" in logs:
            on = logs["operator.haptic_on"][:n, 0] >= 0.5
        if on.any():
            rms = float(np.sqrt(np.mean(np.sum((f_f[on] - F_env[on]) ** 2, axis=1))))
            ref = float(np.sqrt(np.mean(np.sum(F_env[on] ** 2, axis=1))))
            row["transparency_rms_N"] = rms
            row["transparency_rel"] = rms / ref if ref > 0 else math.inf
    if "passivity_supervisor.scaling" in logs and len(logs["passivity_supervisor.scaling"]):
        s = logs["passivity_supervisor.scaling"]
        row["supervisor_active_fraction"] = float(np.mean(np.any(s < 1.0 - 1e-12, axis=1)))
    return row


def _passivity_metrics(report: dict) -> dict:
    row = {"non_passive_blocks": " ".join(report["non_passive_blocks"])}
    b = report["blocks"].get("supervised_slave")
    if b is not None:
        p = b["passivity"]
        row["passivity_margin_J"] = p["worst_margin_J"]
        row["passivity_margin_rel"] = p["worst_margin_J"] / p["scale_J"] if p["scale_J"] else 0.0
    return row
