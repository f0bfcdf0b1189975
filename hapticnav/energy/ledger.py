"""Per-block energy ledgers of a run and their passivity checks (numpy only).

A run folder's ``logs.npz`` holds every block's stored energy and port powers (sampled at
``logging.rate_hz``); :func:`build_ledgers` turns them into one :class:`BlockLedger` per block of
the paper's Fig. 9 — ``haptic_device``, ``master_controller``, ``channel``, ``virtual_slave``,
``passivity_supervisor`` (the tank), ``coupling``, ``vehicle`` (low-level controller + plant) —
and two composites, ``master_side`` (device + master controller) and ``supervised_slave``
(virtual slave + supervisor, the element the supervisor makes passive).

Conventions (``docs/design.md`` section 2): a flow is the cumulative energy *into* the block
through one
port, J (negative when the port gives energy out); dissipation flows are negative (energy turned
into heat). Each block has a stored energy ``E(t)`` and a set of *supply* flows; it is passive
over the run when, for every sample time t::

    E(t) - E(0) <= allowance + sum_{supply flows} W_f(t)                (1)

``margin(t)`` is the right side minus the left side; for a block whose supply flows are all its
ports, the margin is the energy it dissipated. ``allowance`` is a bounded initial budget (the
tank's ``T(0) - epsilon`` for ``supervised_slave``, 0 otherwise).

Tolerance. The logs sample every power once per logging period (default 100 Hz, the blocks run
at 1-2.5 kHz), and integrals of sampled powers are trapezoidal, so (1) is checked with::

    margin(t) >= -(rtol * scale + atol_J),   scale = max_t |E(t) - E(0)| + sum_f sum |dW_f|

i.e. relative to the energies involved (the stored energy's excursion plus the total energy
through every port, in either direction). Defaults ``rtol = 0.02``, ``atol_J = 2e-5``: the
integration residual of lossless balances on default runs is a small fraction of the
throughput (``virtual_slave``; docs/energy.md). Flows taken from the blocks' own cumulative
counters (energy packets sent, delivered, lost; the tank's ``energy_counters``: credited,
received, injected, spilled) are exact, and blocks made only of those are checked with
``rtol = 1e-9``; the tank's balance residual is then rounding at any log rate. A block that
creates energy beyond the tolerance fails.
"""

from dataclasses import dataclass, field

import numpy as np

from hapticnav.energy.powers import coupling_powers, cumulative, rotor_power

#: The slave-side tank's cumulative counters (credited, received, injected, spilled; J).
TANK_COUNTERS = "passivity_supervisor.energy_counters"
#: Relative and absolute tolerance of the passivity checks (module docstring).
RTOL = 0.02
ATOL_J = 2e-5
EXACT_RTOL = 1e-9


@dataclass
class LedgerParams:
    """The few scenario numbers the ledgers need (see :meth:`from_scenario`)."""

    # Coupling K_c (N/m) and B_c (N s/m) of F_c = K_c (x_r - x_v) + B_c (v_r - v_v).
    coupling_stiffness_N_per_m: float = 5.0
    coupling_damping_N_s_per_m: float = 2.0
    # Tank floor epsilon and initial energy T(0), J (the supervised slave's allowance).
    tank_floor_J: float = 0.01
    tank_initial_J: float = 1.0
    # Channel delay (s) and rate (Hz): the delayed energy balance.
    channel_delay_s: float = 0.0
    channel_rate_hz: float = 1000.0
    # Rotor positions in the body frame (4 x 3, m) and signed drag-moment ratios (4, m); None:
    # no rotor power (the vehicle ledger is skipped).
    rotor_positions_B: np.ndarray | None = None
    moment_ratios_m: np.ndarray | None = None
    # Tolerances of the passivity check.
    rtol: float = RTOL
    atol_J: float = ATOL_J

    @classmethod
    def from_scenario(cls, scenario, rotor_positions_B=None, moment_ratios_m=None):
        """From a :class:`hapticnav.config.scenario.Scenario` (duck-typed; no Drake needed)."""
        llc = scenario.low_level_controller
        return cls(
            coupling_stiffness_N_per_m=float(llc.coupling_stiffness_N_per_m),
            coupling_damping_N_s_per_m=float(llc.coupling_damping_N_s_per_m),
            tank_floor_J=float(scenario.passivity.min_energy_J),
            tank_initial_J=float(scenario.passivity.initial_energy_J),
            channel_delay_s=float(scenario.channel.delay_s),
            channel_rate_hz=float(scenario.channel.rate_hz),
            rotor_positions_B=rotor_positions_B,
            moment_ratios_m=moment_ratios_m,
        )


@dataclass
class BlockLedger:
    """Stored energy and cumulative flows of one block on the time grid ``t``."""

    name: str
    # What the block is and how its flows are read (one line).
    description: str
    t: np.ndarray
    # Stored energy E(t), J.
    stored: np.ndarray
    # Cumulative energy into the block through each port (dissipation negative), J.
    flows: dict[str, np.ndarray] = field(default_factory=dict)
    # Names of the flows counted in the passivity inequality (default: all).
    supply: list[str] | None = None
    # Initial budget counted as supplied, J.
    allowance_J: float = 0.0
    # True when every flow comes from an exact cumulative counter.
    exact: bool = False

    def supplied(self) -> np.ndarray:
        names = self.flows if self.supply is None else self.supply
        total = np.full(len(self.t), self.allowance_J)
        for name in names:
            total = total + self.flows[name]
        return total

    def margin(self) -> np.ndarray:
        """Right side minus left side of inequality (1), J."""
        return self.supplied() - (self.stored - self.stored[0])

    def residual(self) -> np.ndarray:
        """Energy balance residual over *all* flows: ``sum_f W_f - (E - E(0))``, J."""
        total = np.zeros(len(self.t))
        for w in self.flows.values():
            total = total + w
        return total - (self.stored - self.stored[0])

    def scale(self) -> float:
        """The energies involved: stored excursion plus the throughput of every flow, J."""
        excursion = float(np.max(np.abs(self.stored - self.stored[0]))) if len(self.t) else 0.0
        through = sum(float(np.abs(np.diff(w)).sum()) for w in self.flows.values())
        return excursion + through


@dataclass
class PassivityCheck:
    """The outcome of inequality (1) for one block."""

    block: str
    passive: bool
    # Worst (smallest) margin, J, and when it occurred, s.
    worst_margin_J: float
    worst_time_s: float
    # The tolerance used and the scale it was computed from, J.
    tolerance_J: float
    scale_J: float
    # Margin at the end of the run, J (the energy dissipated, for an all-ports supply).
    final_margin_J: float

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def check_passivity(ledger: BlockLedger, rtol: float = RTOL, atol_J: float = ATOL_J):
    """Checks inequality (1) at every sample; see the module docstring for the tolerance."""
    margin = ledger.margin()
    scale = ledger.scale()
    tol = (EXACT_RTOL if ledger.exact else rtol) * scale + atol_J
    k = int(np.argmin(margin)) if len(margin) else 0
    worst = float(margin[k]) if len(margin) else 0.0
    return PassivityCheck(
        block=ledger.name,
        passive=bool(worst >= -tol),
        worst_margin_J=worst,
        worst_time_s=float(ledger.t[k]) if len(margin) else 0.0,
        tolerance_J=float(tol),
        scale_J=float(scale),
        final_margin_J=float(margin[-1]) if len(margin) else 0.0,
    )


# ------------------------------------------------------------------------------------------
# From logs.


class _Logs:
    """Signals of a ``logs.npz`` resampled on one time grid (linear interpolation if needed)."""

    def __init__(self, logs):
        self.logs = logs
        ref = None
        for key in ("virtual_slave.kinetic_energy", "plant.vehicle_state"):
            if key in logs:
                ref = key
                break
        if ref is None:
            names = [k for k in logs if not k.endswith(".time")]
            if not names:
                raise ValueError("logs: no signal to build a ledger from")
            ref = names[0]
        self.t = np.asarray(logs[ref + ".time"], float)

    def has(self, *names) -> bool:
        return all(n in self.logs and len(self.logs[n]) > 0 for n in names)

    def get(self, name: str) -> np.ndarray:
        data = np.asarray(self.logs[name], float)
        if data.ndim == 1:
            data = data[:, None]
        t = np.asarray(self.logs[name + ".time"], float)
        if len(t) == len(self.t) and np.array_equal(t, self.t):
            return data
        return np.column_stack([np.interp(self.t, t, data[:, j]) for j in range(data.shape[1])])


def build_ledgers(
    logs, params: LedgerParams, vehicle_energy: tuple[np.ndarray, np.ndarray] | None = None
) -> dict[str, BlockLedger]:
    """Ledgers of every block whose signals are in ``logs`` (a dict or an ``NpzFile``).

    One builder per block (:data:`LEDGER_BUILDERS`, in this order: a later one may combine the
    ledgers of earlier ones); each adds its ledger when the run logged the block's signals.

    Args:
        logs: ``{name: (N, size), name + '.time': (N,)}`` as in a run folder's ``logs.npz``.
        params: :class:`LedgerParams`.
        vehicle_energy: ``(kinetic, potential)`` of the vehicle (J, on the time grid of
            ``plant.vehicle_state``), from Drake's ``MultibodyPlant`` (see
            :mod:`hapticnav.analysis.vehicle_energy`); None skips the vehicle.
    """
    L = _Logs(logs)
    out: dict[str, BlockLedger] = {}
    for add_ledger in LEDGER_BUILDERS:
        add_ledger(L, params, vehicle_energy, out)
    return out


def _sent_key(L: _Logs) -> str:
    """The master side's cumulative sent energy: the master-side tank's when it ran."""
    if L.has("master_supervisor.energy_packet", "master_supervisor.tank_energy"):
        return "master_supervisor.energy_packet"
    return "master_controller.energy_packet"


def _add_haptic_device(L: _Logs, params, vehicle_energy, out) -> None:
    """Handle mass with damper; ports operator and feedback."""
    if not L.has("haptic_device.kinetic_energy", "haptic_device.port_powers"):
        return
    t = L.t
    pp = L.get("haptic_device.port_powers")
    flows = {"operator": cumulative(t, pp[:, 0]), "feedback": cumulative(t, pp[:, 1])}
    if L.has("haptic_device.dissipated_power"):
        flows["damping"] = -cumulative(t, L.get("haptic_device.dissipated_power")[:, 0])
    out["haptic_device"] = BlockLedger(
        "haptic_device",
        "handle mass m_h: KE; ports f_h . v_m (operator), f_f . v_m (feedback); damper b_h",
        t,
        L.get("haptic_device.kinetic_energy")[:, 0],
        flows,
        supply=["operator", "feedback"],
    )


def _add_master_controller(L: _Logs, params, vehicle_energy, out) -> None:
    """Memoryless law; takes -f_f . v_m from the device, sends packets. With the master-side
    tank (passivity.master_side) the block includes that tank: stored T_m, packets = what the
    tank forwards to the channel. With the device's ledger, also ``master_side``: both."""
    sent_key = _sent_key(L)
    if not L.has("haptic_device.port_powers", sent_key):
        return
    t = L.t
    pp = L.get("haptic_device.port_powers")
    sent = L.get(sent_key)[:, 0]
    stored = np.zeros(len(t))
    description = "memoryless law; ports -f_f . v_m (device) and the packets sent (channel)"
    if sent_key.startswith("master_supervisor"):
        stored = L.get("master_supervisor.tank_energy")[:, 0]
        description = "master law + master-side tank T_m; ports -f_f . v_m and packets"
    out["master_controller"] = BlockLedger(
        "master_controller",
        description,
        t,
        stored,
        {"device": cumulative(t, -pp[:, 1]), "channel": -(sent - sent[0])},
    )
    if "haptic_device" in out:
        # Device + master controller: the feedback port is internal, so the stored energy is
        # everything the two hold (the handle's KE and, with the tank, T_m).
        dev = out["haptic_device"]
        flows = {"operator": dev.flows["operator"], "channel": -(sent - sent[0])}
        if "damping" in dev.flows:
            flows["damping"] = dev.flows["damping"]
        out["master_side"] = BlockLedger(
            "master_side",
            "haptic device + master controller: KE of the handle (+ T_m); operator in, packets out",
            t,
            dev.stored + stored,
            flows,
            supply=["operator", "channel"],
        )


def _add_channel(L: _Logs, params, vehicle_energy, out) -> None:
    """Energy packets in transit."""
    sent_key = _sent_key(L)
    if not L.has(sent_key, "channel.energy_in_transit"):
        return
    sent = L.get(sent_key)[:, 0]
    flows = {"sent": sent - sent[0]}
    if L.has("channel.energy_packet_out"):
        delivered = L.get("channel.energy_packet_out")[:, 0]
        flows["delivered"] = -(delivered - delivered[0])
    if L.has("channel.energy_lost"):
        lost = L.get("channel.energy_lost")[:, 0]
        flows["lost"] = -(lost - lost[0])
    out["channel"] = BlockLedger(
        "channel",
        "energy packets: stored = in transit; sent in, delivered out, lost dissipated",
        L.t,
        L.get("channel.energy_in_transit")[:, 0],
        flows,
        supply=["sent", "delivered"] if "delivered" in flows else ["sent"],
        exact=True,
    )


def _has_tank(L: _Logs) -> bool:
    return L.has("passivity_supervisor.tank_energy", "passivity_supervisor.dissipated_power")


def _add_virtual_slave(L: _Logs, params, vehicle_energy, out) -> None:
    """Point mass; active ports and the damper b_v. With the supervisor, also
    ``supervised_slave``: only the energy delivered by the channel (and the tank's initial
    budget above its floor) may leave it or stay in it."""
    if not L.has("virtual_slave.kinetic_energy", "virtual_slave.port_powers"):
        return
    t = L.t
    have_tank = _has_tank(L)
    ke = L.get("virtual_slave.kinetic_energy")[:, 0]
    pp = L.get("virtual_slave.port_powers")
    D = L.get("passivity_supervisor.dissipated_power")[:, 0] if have_tank else None
    master_active = pp[:, 0] + (D if D is not None else 0.0)
    flows = {
        "master": cumulative(t, master_active),
        "coupling": cumulative(t, pp[:, 1]),
        "vision": cumulative(t, pp[:, 2]),
    }
    if D is not None:
        flows["damping"] = -cumulative(t, D)
    out["virtual_slave"] = BlockLedger(
        "virtual_slave",
        "point mass m_v: KE; ports s_m b_v v*, s_c F_c, s_V F_V (. v_v); damper b_v",
        t,
        ke,
        flows,
        supply=["master", "coupling", "vision"],
    )
    if have_tank:
        active = np.stack([master_active, pp[:, 1], pp[:, 2]], axis=1)
        given = cumulative(t, np.minimum(active, 0.0).sum(axis=1))
        out["supervised_slave"] = BlockLedger(
            "supervised_slave",
            "virtual slave + supervisor: KE; supply = channel energy (+ T(0) - epsilon); "
            "out = energy the active ports take from the slave",
            t,
            ke,
            {"channel": _received(L, t), "given_out": given},
            allowance_J=float(params.tank_initial_J - params.tank_floor_J),
        )


def _add_passivity_supervisor(L: _Logs, params, vehicle_energy, out) -> None:
    """The tank (or the TDPA observer, same ports): from its own cumulative counters when
    logged (exact: the residual is rounding at any log rate), else from its sampled rates."""
    if not _has_tank(L):
        return
    t = L.t
    T = L.get("passivity_supervisor.tank_energy")[:, 0]
    if L.has(TANK_COUNTERS):
        c = L.get(TANK_COUNTERS)
        flows = {
            "dissipation_credit": c[:, 0] - c[0, 0],
            "received": c[:, 1] - c[0, 1],
            "injected": -(c[:, 2] - c[0, 2]),
            "spilled": -(c[:, 3] - c[0, 3]),
        }
        out["passivity_supervisor"] = BlockLedger(
            "passivity_supervisor",
            "tank T (or TDPA observer): credits dissipation and packets, pays injected power "
            "(its exact counters)",
            t,
            T,
            flows,
            supply=["dissipation_credit", "received", "injected"],
            exact=True,
        )
        return
    flows = {
        "dissipation_credit": cumulative(t, L.get("passivity_supervisor.dissipated_power")[:, 0]),
        "received": _received(L, t),
    }
    if L.has("passivity_supervisor.injected_power"):
        flows["injected"] = -cumulative(t, L.get("passivity_supervisor.injected_power")[:, 0])
    if L.has("passivity_supervisor.spilled_power"):
        flows["spilled"] = -cumulative(t, L.get("passivity_supervisor.spilled_power")[:, 0])
    supply = [n for n in ("dissipation_credit", "received", "injected") if n in flows]
    out["passivity_supervisor"] = BlockLedger(
        "passivity_supervisor",
        "tank T (or TDPA observer): credits dissipation and packets, pays injected power",
        t,
        T,
        flows,
        supply=supply,
    )


def _add_coupling(L: _Logs, params, vehicle_energy, out) -> None:
    """Spring-damper between vehicle and virtual slave."""
    if not L.has("low_level_controller.F_c", "plant.vehicle_state", "virtual_slave.x_v"):
        return
    t = L.t
    x = L.get("plant.vehicle_state")
    p_slave, p_vehicle, stored, dissipation = coupling_powers(
        L.get("low_level_controller.F_c"),
        x[:, 4:7],
        x[:, 10:13],
        L.get("virtual_slave.x_v"),
        L.get("virtual_slave.v_v"),
        params.coupling_stiffness_N_per_m,
        params.coupling_damping_N_s_per_m,
    )
    out["coupling"] = BlockLedger(
        "coupling",
        "K_c |x_r - x_v|^2 / 2; ports -F_c . v_v (slave side), F_c . v_r (vehicle side); "
        "damper B_c",
        t,
        stored,
        {
            "slave_side": cumulative(t, p_slave),
            "vehicle_side": cumulative(t, p_vehicle),
            "damping": -cumulative(t, dissipation),
        },
        supply=["slave_side", "vehicle_side"],
    )


def _add_vehicle(L: _Logs, params, vehicle_energy, out) -> None:
    """The vehicle with its low-level controller: KE + PE from Drake; the rotors supply."""
    if (
        vehicle_energy is None
        or params.rotor_positions_B is None
        or not L.has("plant.vehicle_state", "low_level_controller.rotor_thrusts")
    ):
        return
    t = L.t
    ke, pe = (np.asarray(a, float) for a in vehicle_energy)
    tx = np.asarray(L.logs["plant.vehicle_state.time"], float)
    ke = np.interp(t, tx, ke) if len(tx) != len(t) else ke
    pe = np.interp(t, tx, pe) if len(tx) != len(t) else pe
    P = rotor_power(
        L.get("plant.vehicle_state"),
        L.get("low_level_controller.rotor_thrusts"),
        params.rotor_positions_B,
        params.moment_ratios_m,
    )
    rotors = cumulative(t, P)
    stored = ke + pe
    out["vehicle"] = BlockLedger(
        "vehicle",
        "low-level controller + vehicle: KE + PE (Drake MultibodyPlant); supply = rotors",
        t,
        stored,
        {"rotors": rotors, "losses": (stored - stored[0]) - rotors},
        supply=["rotors"],
    )
    out["vehicle"].kinetic = ke
    out["vehicle"].potential = pe


#: The ledger builders of :func:`build_ledgers`, one per block, in order (the master side's
#: ledger combines the device's; each is ``(logs, params, vehicle_energy, out) -> None``).
LEDGER_BUILDERS = (
    _add_haptic_device,
    _add_master_controller,
    _add_channel,
    _add_virtual_slave,
    _add_passivity_supervisor,
    _add_coupling,
    _add_vehicle,
)


def _received(L: _Logs, t) -> np.ndarray:
    """Cumulative energy delivered to the slave side, J (exact counter when logged)."""
    if L.has("channel.energy_packet_out"):
        e = L.get("channel.energy_packet_out")[:, 0]
        return e - e[0]
    if L.has("passivity_supervisor.received_power"):
        return cumulative(t, L.get("passivity_supervisor.received_power")[:, 0])
    return np.zeros(len(t))


def channel_balance(logs, params: LedgerParams) -> dict | None:
    """The channel's energy balance under delay (None without the channel's signals).

    - ``closure_error_J``: ``max |sent - delivered - in_transit - lost|`` over the run (the
      master's counter is read at the log instants; the channel samples it once per tick, so
      up to one master step of metered energy may be on neither side yet);
    - ``delay_error_J``: ``max |delivered(t) - sent(t - d)|`` for the configured delay ``d``
      (exact for a constant delay without jitter or loss, up to the same sampling offset);
    - ``sent_J``, ``delivered_J``, ``in_transit_J``, ``lost_J`` at the end.
    """
    L = _Logs(logs)
    sent_key = "master_controller.energy_packet"
    if L.has("master_supervisor.energy_packet"):
        sent_key = "master_supervisor.energy_packet"
    if not L.has(sent_key, "channel.energy_packet_out", "channel.energy_in_transit"):
        return None
    t = L.t
    sent = L.get(sent_key)[:, 0]
    delivered = L.get("channel.energy_packet_out")[:, 0]
    transit = L.get("channel.energy_in_transit")[:, 0]
    lost = L.get("channel.energy_lost")[:, 0] if L.has("channel.energy_lost") else 0.0 * t
    closure = sent - delivered - transit - lost
    d = params.channel_delay_s
    ticks = round(d * params.channel_rate_hz)
    d_eff = ticks / params.channel_rate_hz
    sent_delayed = np.interp(t - d_eff, t, sent, left=0.0)
    # One channel tick of sampling offset is allowed: compare against the step around it.
    step = np.max(np.diff(sent)) if len(sent) > 1 else 0.0
    delay_error = np.abs(delivered - sent_delayed)
    return {
        "delay_s": float(d_eff),
        "closure_error_J": float(np.max(np.abs(closure))) if len(t) else 0.0,
        "delay_error_J": float(np.max(delay_error)) if len(t) else 0.0,
        "largest_log_step_J": float(step),
        "sent_J": float(sent[-1]) if len(t) else 0.0,
        "delivered_J": float(delivered[-1]) if len(t) else 0.0,
        "in_transit_J": float(transit[-1]) if len(t) else 0.0,
        "lost_J": float(lost[-1]) if len(t) else 0.0,
    }
