"""What a run with injected faults shows: the safety figures of the fault matrix (no Drake).

:func:`fault_outcome` reads a run's ``metrics.json`` figures and logs and says whether the run
kept the promises of ``docs/faults.md``: no collision, the tank never under its floor, the run
completed or stopped with a named cause, nothing lost (every signal logged up to the time the
run stopped, the channel's energy ledger closed).
"""

from __future__ import annotations

import numpy as np

#: How far the last logged sample may be from the time the run stopped, s (the logging
#: period is 10 ms by default; two periods of slack).
LOG_SLACK_S = 0.021


def channel_ledger_residual_J(logs: dict) -> float | None:
    """``max |E_sent - E_delivered - E_in_transit - E_lost|`` over the run, J (None without a
    channel). ``E_sent``: the packets' cumulative energy entering the channel (the
    master-side supervisor's when present, else the master controller's)."""
    sent_key = next(
        (k for k in ("master_supervisor.energy_packet", "master_controller.energy_packet")
         if k in logs),
        None,
    )  # fmt: skip
    keys = ("channel.energy_packet_out", "channel.energy_in_transit", "channel.energy_lost")
    if sent_key is None or not all(k in logs for k in keys):
        return None
    n = min(len(logs[sent_key]), *(len(logs[k]) for k in keys))
    if n == 0:
        return None
    sent = logs[sent_key][:n, 0]
    rest = sum(logs[k][:n, 0] for k in keys)
    # Exact at the channel's ticks; a log sample between two ticks also sees the energy the
    # master metered since the last tick (one packet's worth, well under a millijoule).
    return float(np.max(np.abs(sent - rest)))


def fault_outcome(metrics: dict, logs: dict) -> dict:
    """The fault matrix's figures of one run (see the module docstring)."""
    stopped = metrics.get("stopped_at_s", metrics.get("duration_s", 0.0))
    ends = [float(logs[k][-1]) for k in logs if k.endswith(".time") and len(logs[k])]
    tank_min = metrics.get("tank_min_J")
    floor = metrics.get("tank_floor_J")
    out = {
        "status": metrics.get("status"),
        "stopped_at_s": metrics.get("stopped_at_s"),
        "cause": metrics.get("error", ""),
        "monitor": metrics.get("monitor", ""),
        "collisions": metrics.get("collisions"),
        "min_clearance_m": metrics.get("min_clearance_m"),
        "tank_min_J": tank_min,
        "tank_floor_J": floor,
        "tank_above_floor": None if tank_min is None else bool(tank_min >= floor - 1e-9),
        "tracking_max_m": metrics.get("tracking_max_m"),
        "logs_complete": bool(ends) and min(ends) >= stopped - LOG_SLACK_S,
        "channel_ledger_residual_J": channel_ledger_residual_J(logs),
        "faults": metrics.get("faults", []),
    }
    out["named_cause"] = out["status"] == "completed" or bool(out["cause"])
    return out
