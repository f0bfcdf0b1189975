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


#: How close to its minimum the clearance must come for the vehicle to be "at its closest", m.
#: The minimum is often a plateau (the vehicle creeps to rest near a wall); its first
#: centimetre marks when the vehicle got there.
CLOSEST_TOLERANCE_M = 0.01
#: The span over which the closing speed is measured from the clearance log, s (ten samples at
#: the default 100 Hz: smooths the kinks where the nearest object changes).
CLOSING_SPAN_S = 0.1
#: Below this closing speed the vehicle is not approaching anything, m/s.
MIN_CLOSING_SPEED_M_PER_S = 0.05


def hard_moments(
    logs: dict,
    hand_on: list[tuple[float, float]],
    width_s: float,
) -> dict[str, tuple[float, float]]:
    """The fault windows of the matrix, derived from a fault-free run's clearance log.

    - ``closest``: ``width_s`` centred on the first instant the vehicle's clearance (to every
      obstacle and wall, SceneGraph's) comes within :data:`CLOSEST_TOLERANCE_M` of the run's
      minimum: the fault acts where the vehicle is nearest to something it could hit.
    - ``piloted``: the ``width_s`` ending at the instant of the shortest time to contact
      (clearance / closing speed, the closing speed over :data:`CLOSING_SPAN_S`) while the
      operator's hand is on (``hand_on``: the hands-on intervals ``[t0, t1)``, s): the fault
      acts while the operator drives the vehicle towards an obstacle, where it would reach it
      soonest. If the vehicle never closes on anything faster than
      :data:`MIN_CLOSING_SPEED_M_PER_S` with the hand on, the instant of the smallest
      hands-on clearance instead.

    A window is clipped to start at or after 0. Raises ``ValueError`` if the log is empty or no
    clearance sample falls in a hands-on interval.
    """
    if not width_s > 0:
        raise ValueError(f"width_s: got {width_s}; allowed: > 0")
    clearance = np.asarray(logs.get("clearance_monitor.clearance", np.empty((0, 3))))
    t = np.asarray(logs.get("clearance_monitor.clearance.time", np.empty(0)), dtype=float)
    if len(t) < 2:
        raise ValueError("clearance_monitor.clearance: fewer than 2 samples (no clearance log)")
    current = clearance[:, 0]
    t_closest = float(t[np.argmax(current <= current.min() + CLOSEST_TOLERANCE_M)])

    on = np.zeros(len(t), dtype=bool)
    for t0, t1 in hand_on:
        on |= (t >= t0) & (t < t1)
    if not on.any():
        raise ValueError(f"hand_on: no clearance sample in the hands-on intervals {hand_on}")
    # Closing speed: the clearance's decrease over the last CLOSING_SPAN_S.
    back = np.searchsorted(t, t - CLOSING_SPAN_S)
    dt = t - t[back]
    closing = np.divide(current[back] - current, dt, out=np.zeros_like(current), where=dt > 0)
    approaching = on & (closing > MIN_CLOSING_SPEED_M_PER_S)
    if approaching.any():
        ttc = np.where(approaching, current / np.maximum(closing, 1e-12), np.inf)
        t_piloted = float(t[np.argmin(ttc)])
    else:
        t_piloted = float(t[on][np.argmin(current[on])])

    def window(a: float, b: float) -> tuple[float, float]:
        a = max(a, 0.0)
        return round(a, 2), round(max(b, a + width_s), 2)

    return {
        "closest": window(t_closest - width_s / 2, t_closest + width_s / 2),
        "piloted": window(t_piloted - width_s, t_piloted),
    }
