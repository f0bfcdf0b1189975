"""The master-slave communication channel: delay, jitter, loss (no Drake import).

Two directions, sampled together at the channel's rate (period h):

- master -> slave: one packet per tick carrying ``v*`` (3) and an *energy packet* (1, J);
- slave -> master: one packet per tick carrying ``v_v`` (3).

Timing. At tick ``n`` (time ``n h``) the channel samples its inputs into packet ``n`` of each
direction. Packet ``n`` arrives at tick ``n + k + j_n`` where ``k = round(delay_s / h)`` (the
constant delay is rounded to the nearest multiple of the period) and ``j_n`` is a jitter drawn
uniformly from ``{0, ..., J}``, ``J = round(jitter_s / h)`` (jitter only ever adds latency); the
packet is lost with probability ``loss_probability``. Injected faults (scenario ``faults``) act
on the packets too: every packet sent inside an *outage* ``[t0, t1)`` is lost, each direction
(``channel_blackout``), and a packet sent inside a *delay spike* ``[t0, t1)`` arrives
``round(extra_s / h)`` ticks later (``delay_spike``). With ``k = J = 0`` and no loss the output
after tick ``n`` is the input sampled at tick ``n`` (a zero-order hold). The draws are a
stateless hash of ``(seed, direction, n)``: runs are reproducible and independent of how the
simulation is stepped.

Signals (``v*``, ``v_v``) are held: the output is the newest packet (by send index) that has
arrived; a late packet older than the one shown is dropped; a lost packet leaves the last value
in place, but not for ever: when the newest packet shown is older than the link's latency
(``delay_s + jitter_s``) plus ``watchdog_s``, the output drops to zero (the slave side then
commands ``v* = 0``: the virtual slave brakes; the master side shows ``v_v = 0``: the operator
feels the handle pulled to the centre) until a packet arrives again. A packet with a
non-finite value counts as lost, so the output is never NaN. Before the first packet arrives,
the output is the first sample (tick 0), sent with the connection handshake (no jump from zero
when the signal does not start at zero; signals that start at zero are unaffected).

Energy is never held and never duplicated. The master's ``energy_packet`` input is its
*cumulative* metered energy ``E_sent(t)`` (J, non-decreasing); the payload of packet ``n`` is the
increment since the previous tick's sample. The output is the cumulative energy delivered,
``E_delivered``, the sum of the payloads of the packets that have arrived (in any order): a held
output re-delivers nothing (its increment is zero), a lost packet's payload is lost (added to
``E_lost``) and a packet in flight is in ``E_in_transit``. The ledger closes exactly::

    E_sent(last sample) = E_delivered + E_in_transit + E_lost
"""

import math
from dataclasses import dataclass

import numpy as np

from hapticnav.common.errors import (
    ConfigError,
    check_nonnegative,
    check_positive,
    check_range,
)
from hapticnav.teleop import dotted, xyz

#: The most latency the link buffers, in periods of ``rate_hz``: the constant delay, the jitter
#: and the longest delay spike together (the state holds one slot per period of latency, about
#: 9 floats each: 1e5 periods are 7 MB, 100 s at the default 1 kHz).
MAX_LATENCY_PERIODS = 100_000


@dataclass
class ChannelParams:
    """The master <-> slave link (block ``channel``)."""

    # Sampling rate of the link, Hz (default 1 kHz).
    rate_hz: float = 1000.0
    # Constant one-way delay, s, each direction (rounded to a multiple of 1 / rate_hz; 0 = none).
    delay_s: float = 0.0
    # Extra random latency, uniform in [0, jitter_s], s (rounded to a multiple of the period).
    jitter_s: float = 0.0
    # Probability that a packet is lost, each direction, in [0, 1).
    loss_probability: float = 0.0
    # Seed of the jitter and loss draws.
    seed: int = 0
    # Link watchdog, s: a signal whose newest packet is older than the latency plus this drops
    # to zero (0: hold the last value for ever). At 1 kHz, 0.1 s is 100 packets in a row.
    watchdog_s: float = 0.1

    def validate(self, prefix: str = "channel") -> None:
        """Raises ConfigError naming ``prefix.<field>`` for the first bad field."""
        check_positive(dotted(prefix, "rate_hz"), self.rate_hz)
        check_nonnegative(dotted(prefix, "delay_s"), self.delay_s)
        check_nonnegative(dotted(prefix, "jitter_s"), self.jitter_s)
        check_range(dotted(prefix, "loss_probability"), self.loss_probability, 0.0, 0.999)
        check_nonnegative(dotted(prefix, "watchdog_s"), self.watchdog_s)
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise ConfigError(
                f"{dotted(prefix, 'seed')}: got {self.seed!r}; allowed: an integer >= 0"
            )
        if (self.delay_s + self.jitter_s) * self.rate_hz > MAX_LATENCY_PERIODS:
            raise ConfigError(
                f"{dotted(prefix, 'delay_s')}: got {self.delay_s!r} (+ jitter {self.jitter_s!r});"
                f" allowed: at most MAX_LATENCY_PERIODS = {MAX_LATENCY_PERIODS} periods of "
                "latency"
            )

    def max_extra_delay_s(self) -> float:
        """The longest delay spike the link can buffer on top of its delay and jitter, s
        (:data:`MAX_LATENCY_PERIODS` periods of latency in all)."""
        return MAX_LATENCY_PERIODS / self.rate_hz - (self.delay_s + self.jitter_s)


_MASK = (1 << 64) - 1


def _unit_draw(seed: int, direction: int, index: int, salt: int) -> float:
    """A uniform number in [0, 1) from a splitmix64 hash of the arguments (stateless)."""
    z = (
        seed * 0x9E3779B97F4A7C15
        + direction * 0xD1B54A32D192ED03
        + index * 0x94D049BB133111EB
        + salt * 0xBF58476D1CE4E5B9
    ) & _MASK
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
    z ^= z >> 31
    return (z >> 11) * (1.0 / (1 << 53))


MASTER_TO_SLAVE = 0
SLAVE_TO_MASTER = 1


class ChannelModel:
    """The link's maths on a flat float64 state vector (the LeafSystem's discrete state).

    Layout, for each direction d (width w_d = 4 master->slave: v* and energy; 3 slave->master):
    ``payload`` (N x w_d), ``arrival`` (N, the tick the slot's packet arrives; -1 none / lost /
    delivered), ``latest`` (1, send index of the signal on the output), ``out`` (3); then the
    scalars ``tick``, ``E_sampled`` (last sampled cumulative input), ``E_delivered``,
    ``E_lost``. N = k + J + 1 slots (a packet sent at tick n lives in slot n mod N).

    Args:
        params: :class:`ChannelParams`.
        outages_s: ``(t0, t1)`` spans, s, in which every packet sent is lost.
        delay_spikes_s: ``(t0, t1, extra_s)``: packets sent in ``[t0, t1)`` arrive ``extra_s``
            later.
    """

    def __init__(self, params: ChannelParams, outages_s=(), delay_spikes_s=()):
        self.params = params
        self.h = 1.0 / params.rate_hz
        self.k = int(round(params.delay_s * params.rate_hz))
        self.J = int(round(params.jitter_s * params.rate_hz))
        self.p_loss = float(params.loss_probability)
        self.seed = int(params.seed)
        # Faults as tick spans: [first, last) tick of each, and a spike's extra ticks.
        rate = params.rate_hz
        self.outages = [
            (math.ceil(a * rate - 1e-9), math.ceil(b * rate - 1e-9)) for a, b in outages_s
        ]
        self.spikes = [
            (math.ceil(a * rate - 1e-9), math.ceil(b * rate - 1e-9), int(round(e * rate)))
            for a, b, e in delay_spikes_s
        ]
        extra = max((e for _, _, e in self.spikes), default=0)
        if self.k + self.J + extra > MAX_LATENCY_PERIODS:
            raise ConfigError(
                f"delay spike: got {extra} periods of extra latency (+ {self.k + self.J} of "
                f"delay and jitter); allowed: at most MAX_LATENCY_PERIODS = "
                f"{MAX_LATENCY_PERIODS} periods in all"
            )
        # Watchdog: the oldest a shown packet may be, ticks (None: off).
        w = params.watchdog_s
        self.max_age = self.k + self.J + int(round(w * rate)) if w > 0 else None
        self.random = self.J > 0 or self.p_loss > 0.0 or bool(self.outages or self.spikes)
        N = self.N = self.k + self.J + extra + 1
        offset = 0
        self._views = []
        for width in (4, 3):
            block = {}
            block["payload"] = (offset, offset + N * width, (N, width))
            offset += N * width
            block["arrival"] = (offset, offset + N, (N,))
            offset += N
            block["latest"] = (offset, offset + 1, (1,))
            offset += 1
            block["out"] = (offset, offset + 3, (3,))
            offset += 3
            self._views.append(block)
        self._scalars = offset  # tick, E_sampled, E_delivered, E_lost
        # Per direction: the flat offsets of payload, arrival, latest and out, and the width.
        self._offsets = [
            (b["payload"][0], b["arrival"][0], b["latest"][0], b["out"][0], width)
            for b, width in zip(self._views, (4, 3), strict=True)
        ]
        self.size = offset + 4

    @property
    def delay_ticks(self) -> int:
        """The constant delay in periods, ``round(delay_s * rate_hz)``."""
        return self.k

    def initial_state(self) -> np.ndarray:
        """The state before tick 0: empty buffers, no output yet, zero energy."""
        x = np.zeros(self.size)
        for d in range(2):
            self._get(x, d, "arrival")[:] = -1.0
            self._get(x, d, "latest")[0] = -1.0
        return x

    def _get(self, x: np.ndarray, direction: int, name: str) -> np.ndarray:
        start, stop, shape = self._views[direction][name]
        return x[start:stop].reshape(shape)

    def views(self, x: np.ndarray):
        """Named views into a state vector ``x`` (see the class docstring)."""
        return {
            (d, name): self._get(x, d, name)
            for d in range(2)
            for name in ("payload", "arrival", "latest", "out")
        }

    def fate(self, direction: int, index: int) -> int:
        """Arrival tick of packet ``index`` of ``direction``, or -1 if it is lost."""
        if not self.random:
            return index + self.k
        for first, last in self.outages:
            if first <= index < last:
                return -1
        extra = 0
        for first, last, ticks in self.spikes:
            if first <= index < last:
                extra = ticks
        if self.p_loss > 0.0 and _unit_draw(self.seed, direction, index, 1) < self.p_loss:
            return -1
        jitter = 0
        if self.J > 0:
            jitter = min(int(_unit_draw(self.seed, direction, index, 2) * (self.J + 1)), self.J)
        return index + self.k + jitter + extra

    def step(self, x: np.ndarray, v_star, v_v, energy_cumulative: float) -> None:
        """One tick, in place on ``x``: sample the inputs, deliver what arrives now."""
        if self.random:
            self._step_any(x, v_star, v_v, energy_cumulative)
        else:
            self._step_fixed(x, v_star, v_v, energy_cumulative)

    def _step_fixed(self, x: np.ndarray, v_star, v_v, energy_cumulative: float) -> None:
        """:meth:`_step_any` for a constant delay without loss (no jitter, no faults): packet
        ``n`` arrives at tick ``n + k``, in slot ``(n - k) mod N``; scalar maths on the flat
        state, read once into a list and written back once (the link runs at 1 kHz)."""
        state, x = x, x.tolist()
        s = self._scalars
        n = int(x[s])
        e_in = float(energy_cumulative)
        increment = 0.0
        if math.isfinite(e_in):
            increment = max(e_in - x[s + 1], 0.0)
            x[s + 1] = e_in
        N, k = self.N, self.k
        slot = n % N
        hit = (slot - k) % N
        for d, sample in ((MASTER_TO_SLAVE, v_star), (SLAVE_TO_MASTER, v_v)):
            payload, arrival, latest, out, width = self._offsets[d]
            a, b, c = xyz(sample)
            row = payload + slot * width
            x[row : row + 3] = (a, b, c)
            finite = math.isfinite(a) and math.isfinite(b) and math.isfinite(c)
            if d == MASTER_TO_SLAVE:
                x[row + 3] = increment
                if not finite:
                    x[s + 3] += increment  # a lost packet's energy is lost
            x[arrival + slot] = n + k if finite else -1.0
            if n == 0 and finite:
                x[out : out + 3] = (a, b, c)  # the handshake (see _step_any)
            newest = -1
            if x[arrival + hit] == n:
                newest = n - k
                arrived = payload + hit * width
                if d == MASTER_TO_SLAVE:
                    x[s + 2] += x[arrived + 3]
                x[arrival + hit] = -1.0
            shown = x[latest]
            if newest > shown:
                x[latest] = newest
                x[out : out + 3] = x[arrived : arrived + 3]
            elif self.max_age is not None and shown >= 0 and n - shown > self.max_age:
                x[out : out + 3] = (0.0, 0.0, 0.0)  # the watchdog: no fresh packet for too long
        x[s] = n + 1
        state[:] = x

    def _step_any(self, x: np.ndarray, v_star, v_v, energy_cumulative: float) -> None:
        """:meth:`step` for any link: jitter, loss, outages and delay spikes."""
        s = self._scalars
        n = int(x[s])
        first = n == 0
        # Energy increment since the previous sample (a decreasing input re-baselines).
        e_in = float(energy_cumulative)
        increment = 0.0
        if math.isfinite(e_in):
            increment = max(e_in - x[s + 1], 0.0)
            x[s + 1] = e_in
        for d, sample in ((MASTER_TO_SLAVE, v_star), (SLAVE_TO_MASTER, v_v)):
            payload = self._get(x, d, "payload")
            arrival = self._get(x, d, "arrival")
            latest = self._get(x, d, "latest")
            out = self._get(x, d, "out")
            slot = n % self.N
            # The packet in this slot was sent N ticks ago: it has arrived or is lost.
            row = payload[slot]
            row[:3] = sample
            finite = bool(np.isfinite(row[:3]).all())
            if d == MASTER_TO_SLAVE:
                row[3] = increment
            arrive = self.fate(d, n) if finite else -1
            arrival[slot] = arrive
            if arrive < 0 and d == MASTER_TO_SLAVE:
                x[s + 3] += increment  # a lost packet's energy is lost
            if first and finite:
                out[:] = row[:3]  # the handshake: the first sample before any packet arrives
            # Deliver every packet that arrives at this tick.
            if self.random:
                hits = np.flatnonzero(arrival == n)
            else:
                hits = (slot - self.k) % self.N
                hits = [hits] if arrival[hits] == n else []
            newest = -1
            for i in hits:
                index = n - int(round((n - i) % self.N))
                if d == MASTER_TO_SLAVE:
                    x[s + 2] += payload[i, 3]
                arrival[i] = -1.0
                if index > newest:
                    newest, newest_slot = index, i
            if newest > latest[0]:
                latest[0] = newest
                out[:] = payload[newest_slot, :3]
            elif self.max_age is not None and latest[0] >= 0 and n - latest[0] > self.max_age:
                out[:] = 0.0  # the watchdog: no fresh packet for too long
        x[s] = n + 1

    # ------------------------------------------------------------------ read-outs
    def v_star_out(self, x: np.ndarray) -> np.ndarray:
        """``v*`` shown on the slave side (3)."""
        return self._get(x, MASTER_TO_SLAVE, "out")

    def v_v_out(self, x: np.ndarray) -> np.ndarray:
        """``v_v`` shown on the master side (3)."""
        return self._get(x, SLAVE_TO_MASTER, "out")

    def energy_delivered(self, x: np.ndarray) -> float:
        """Cumulative energy delivered to the slave side, J."""
        return float(x[self._scalars + 2])

    def energy_lost(self, x: np.ndarray) -> float:
        """Cumulative energy in lost packets, J."""
        return float(x[self._scalars + 3])

    def energy_sent(self, x: np.ndarray) -> float:
        """The cumulative input at the last sample, J."""
        return float(x[self._scalars + 1])

    def energy_in_transit(self, x: np.ndarray) -> float:
        """Energy in packets sent but not yet arrived, J."""
        if self.N == 1:  # the one slot (no delay, no jitter): its payload or nothing
            payload, arrival = self._offsets[MASTER_TO_SLAVE][0:2]
            return float(x[payload + 3]) * (1.0 if x[arrival] >= 0.0 else 0.0)
        arrival = self._get(x, MASTER_TO_SLAVE, "arrival")
        payload = self._get(x, MASTER_TO_SLAVE, "payload")
        return float(np.dot(payload[:, 3], arrival >= 0.0))
