"""The device bridge's wire format and link logic (pure Python + numpy, no Drake import).

Two little-endian UDP datagrams of 41 bytes each, ``struct`` format ``'<4sId3dB'``:

====================  ===============================  ==================================
field                 device -> sim (``b"HNDV"``)      sim -> device (``b"HNSM"``)
====================  ===============================  ==================================
``4s`` magic          ``b"HNDV"``                      ``b"HNSM"``
``I``  uint32         sequence number (increasing)     last device sequence number accepted
``d``  float64        device time, s                   simulation time, s
``3d`` float64[3]     handle position ``p_m``, m       force ``f_f`` to render, N
``B``  uint8          buttons: bit 0 hand on           flags: bit 0 haptic on, bit 1
                                                       watchdog tripped, bit 2 run ended
====================  ===============================  ==================================

Positions and forces are in the master frame: the workspace centre is the origin, axes are
the world's (x forward, y left, z up). Unused bits are reserved (sent as 0, ignored on receipt).

:class:`DeviceLink` is the sim side's state machine: it validates each datagram (size, magic,
finite fields, a device time that follows the bridge's clock, workspace),
drops stale or out-of-order sequence numbers, estimates the handle
velocity by a filtered finite difference, runs the watchdog and builds the replies with the
force clamped. Every refusal is counted. It is driven by the caller's clock (wall time in s),
so it can be tested without sockets or sleeping.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import numpy as np

from hapticnav.common.errors import check_fields, check_nonnegative, check_positive, dotted

#: The datagram layout (both directions).
PACKET = struct.Struct("<4sId3dB")
#: Size of one datagram, bytes (41).
PACKET_SIZE = PACKET.size
#: Magic of a device -> sim datagram.
DEVICE_MAGIC = b"HNDV"
#: Magic of a sim -> device datagram.
SIM_MAGIC = b"HNSM"
#: Device buttons: bit 0, the hand is on the handle (dead-man switch held).
BUTTON_HAND_ON = 0x01
#: Sim flags: bit 0, the force is meant to be rendered (haptic feedback on).
FLAG_HAPTIC_ON = 0x01
#: Sim flags: bit 1, the watchdog has tripped (no device packet for the timeout): hands off.
FLAG_WATCHDOG = 0x02
#: Sim flags: bit 2, the run has ended (the last datagram of a session).
FLAG_RUN_ENDED = 0x04

_SEQ_MOD = 1 << 32
_SEQ_HALF = 1 << 31


class ProtocolError(ValueError):
    """A datagram that does not follow the wire format; ``reason`` is one of
    ``"size"``, ``"magic"``, ``"nonfinite"``."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


@dataclass
class Packet:
    """One decoded datagram (either direction)."""

    magic: bytes
    #: Device -> sim: the sequence number; sim -> device: the last device sequence accepted.
    sequence: int
    #: Device -> sim: device time; sim -> device: simulation time, s.
    time_s: float
    #: Device -> sim: handle position p_m, m; sim -> device: force f_f, N.
    vector: tuple[float, float, float]
    #: Device -> sim: buttons; sim -> device: flags.
    bits: int


def pack(magic: bytes, sequence: int, time_s: float, vector, bits: int) -> bytes:
    """Encodes one datagram; ``sequence`` is taken modulo 2**32."""
    return PACKET.pack(
        magic,
        int(sequence) % _SEQ_MOD,
        float(time_s),
        float(vector[0]),
        float(vector[1]),
        float(vector[2]),
        int(bits) & 0xFF,
    )


def pack_device(sequence: int, time_s: float, p_m, buttons: int) -> bytes:
    """A device -> sim datagram (handle position ``p_m`` in m, ``buttons`` bit 0: hand on)."""
    return pack(DEVICE_MAGIC, sequence, time_s, p_m, buttons)


def pack_sim(sequence: int, time_s: float, f_f, flags: int) -> bytes:
    """A sim -> device datagram (force ``f_f`` in N, ``flags`` bits as documented)."""
    return pack(SIM_MAGIC, sequence, time_s, f_f, flags)


def packet_is_finite(packet: Packet) -> bool:
    """True when the packet's time and vector are finite numbers."""
    t, (x, y, z) = packet.time_s, packet.vector
    return math.isfinite(t) and math.isfinite(x) and math.isfinite(y) and math.isfinite(z)


def unpack(data, expected_magic: bytes, *, check_finite: bool = True) -> Packet:
    """Decodes one datagram; raises :class:`ProtocolError` for a wrong size, a wrong magic or
    (``check_finite``) a non-finite float field."""
    size = len(data)
    if size != PACKET_SIZE:
        raise ProtocolError("size", f"datagram of {size} bytes; expected {PACKET_SIZE}")
    magic, sequence, t, x, y, z, bits = PACKET.unpack(data)
    if magic != expected_magic:
        raise ProtocolError("magic", f"magic {magic!r}; expected {expected_magic!r}")
    packet = Packet(magic, sequence, t, (x, y, z), bits)
    if check_finite and not packet_is_finite(packet):
        raise ProtocolError("nonfinite", f"non-finite field (time {t!r}, vector {(x, y, z)!r})")
    return packet


def unpack_device(data) -> Packet:
    """Decodes a device -> sim datagram (see :func:`unpack`)."""
    return unpack(data, DEVICE_MAGIC)


def unpack_sim(data) -> Packet:
    """Decodes a sim -> device datagram (see :func:`unpack`)."""
    return unpack(data, SIM_MAGIC)


def sequence_is_newer(sequence: int, last: int) -> bool:
    """True when ``sequence`` follows ``last`` in serial-number arithmetic modulo 2**32 (a
    wrap from 4294967295 to 0 is newer; a repeat or anything up to 2**31 behind is not)."""
    diff = (int(sequence) - int(last)) % _SEQ_MOD
    return 0 < diff < _SEQ_HALF


#: Column labels of :attr:`DeviceLink.status` (the bridge's ``link_status`` port).
LINK_STATUS_LABELS = [
    "packets_ok",
    "dropped_size",
    "dropped_magic",
    "refused_nonfinite",
    "refused_workspace",
    "refused_time",
    "dropped_stale",
    "dropped_foreign",
    "positions_clamped",
    "forces_clamped",
    "watchdog_trips",
    "watchdog_tripped",
    "connected",
    "replies_sent",
    "age_s",
    "delay_excess_s",
    "delay_excess_max_s",
]
_INDEX = {name: i for i, name in enumerate(LINK_STATUS_LABELS)}

#: The largest device time accepted, s: a clock in seconds, from any epoch up to Unix time
#: (1.7e9 s) with margin; beyond it the field is not a time in s (a clock in ms, garbage).
MAX_DEVICE_TIME_S = 1e10


@dataclass
class LinkParams:
    """Limits and timing of the device link (sim side)."""

    # Radius of the master workspace about its centre, m (the simulated device's
    # ``workspace_radius_m``; the client maps its device into this ball).
    workspace_radius_m: float = 0.08
    # Positions up to this far outside the workspace are clamped onto it (and counted);
    # farther ones are refused as nonsense, m.
    workspace_tolerance_m: float = 0.01
    # Largest force sent to the device, N (norm clamp; the simulated device's limit).
    max_force_N: float = 12.0
    # Without an accepted device packet for this long, the link trips: hands off, s.
    watchdog_s: float = 0.5
    # Cut-off of the first-order low-pass on the finite-difference velocity, Hz.
    velocity_cutoff_hz: float = 30.0
    # A gap between two packets longer than this restarts the velocity estimate at zero, s.
    velocity_max_gap_s: float = 0.1
    # Window of the device time about the bridge's clock, s: in a session, a device time whose
    # offset to the bridge's clock (arrival - device time) differs from the session's smallest
    # by more than this, either way, is refused (a clock that jumps, or runs at another rate,
    # or in other units); a device time equal to the last accepted one (a device without a
    # clock) is accepted.
    device_time_window_s: float = 1.0

    def validate(self, prefix: str = "link") -> None:
        """Raises ``ConfigError`` naming ``prefix.<field>`` for the first bad field."""
        names = ("workspace_radius_m", "max_force_N", "watchdog_s", "velocity_cutoff_hz")
        names = (*names, "velocity_max_gap_s", "device_time_window_s")
        check_fields(check_positive, prefix, self, names)
        check_nonnegative(dotted(prefix, "workspace_tolerance_m"), self.workspace_tolerance_m)


def _host(address):
    """The host part of a socket address ``(host, port, ...)``; other addresses as they are."""
    return address[0] if isinstance(address, tuple) else address


class DeviceLink:
    """The sim side of one device link: validation, sequence, velocity, watchdog, replies.

    Call :meth:`receive` for every datagram, :meth:`poll_watchdog` once per tick and
    :meth:`reply` to build the answer. Until the first accepted packet, and while the watchdog
    is tripped, the link is hands off (:attr:`hand_on` False, :attr:`velocity` zero, the last
    position held). After a trip, the next valid packet from any sender starts a new session
    (any sequence number is accepted, so a restarted client reconnects).

    Timing: ``t_wall`` arguments are the caller's clock in s (monotonic). The device time in
    the packets is used only for the velocity's time step (the arrival time when the device's
    clock does not advance) and for the delay estimate: ``delay_excess_s`` is the packet's
    ``arrival - device time`` above the smallest seen in the session — the extra one-way delay
    (queueing, jitter), free of the unknown offset between the two clocks. The round trip
    proper is measured by the device from the sequence number echoed in the reply (see
    :class:`RoundTripMeter`).

    Args:
        params: limits and timing (validated).
    """

    def __init__(self, params: LinkParams | None = None):
        params = params if params is not None else LinkParams()
        self.params = params
        self._R = float(params.workspace_radius_m)
        self._R_refuse = self._R + float(params.workspace_tolerance_m)
        self._fmax = float(params.max_force_N)
        self._omega = 2.0 * math.pi * float(params.velocity_cutoff_hz)
        self.status = np.zeros(len(LINK_STATUS_LABELS))
        self.position = np.zeros(3)
        self.velocity = np.zeros(3)
        self.hand_on = False
        self.peer = None
        self.last_sequence = 0
        self._t_last_wall = -math.inf
        self._t_last_device = -math.inf
        self._offset_min = math.inf
        self._p_new = np.zeros(3)
        self._force = np.zeros(3)
        self._buffer = bytearray(PACKET_SIZE)

    # ------------------------------------------------------------------ state
    @property
    def connected(self) -> bool:
        """True between an accepted packet and the next watchdog trip."""
        return self.status[_INDEX["connected"]] > 0.5

    @property
    def tripped(self) -> bool:
        """True while the watchdog is tripped (a session was lost, none started since)."""
        return self.status[_INDEX["watchdog_tripped"]] > 0.5

    def count(self, name: str) -> int:
        """The counter ``name`` of :data:`LINK_STATUS_LABELS`."""
        return int(self.status[_INDEX[name]])

    def _bump(self, name: str) -> None:
        self.status[_INDEX[name]] += 1.0

    def count_dropped(self, name: str) -> None:
        """Counts one message that a transport dropped before the link saw it (``name``: one
        of ``dropped_size``, ``dropped_magic``, ``dropped_stale``)."""
        if name not in ("dropped_size", "dropped_magic", "dropped_stale"):
            raise ValueError(
                f"count_dropped: got {name!r}; allowed: dropped_size, dropped_magic, dropped_stale"
            )
        self._bump(name)

    # ------------------------------------------------------------------ receive
    def receive(self, data, t_wall: float, sender=None) -> str:
        """Processes one datagram received at ``t_wall`` from ``sender`` (any hashable address).

        Returns what happened: ``"ok"`` (accepted: position, buttons and velocity updated),
        ``"refused"`` (well formed but non-finite, outside the workspace or with a device time
        that is not a sane clock, see :meth:`_time_is_sane`: nothing used, to be answered),
        ``"stale"``, ``"foreign"`` (another host while a session is live; the
        peer is its host, so a client that changes its port, e.g. a new socket per datagram,
        stays the same device and is answered at its latest address),
        ``"size"`` or ``"magic"`` (dropped, not answered). Each non-ok outcome is counted.
        """
        try:
            packet = unpack(data, DEVICE_MAGIC, check_finite=False)
        except ProtocolError as error:
            self._bump("dropped_size" if error.reason == "size" else "dropped_magic")
            return error.reason
        return self.receive_packet(packet, t_wall, sender)

    def receive_packet(self, packet: Packet, t_wall: float, sender=None) -> str:
        """Processes one device packet already decoded from its transport (the datagram of
        :meth:`receive`, an LCM message): the checks after the wire format, the same for
        every transport (finite fields, peer, sequence, workspace). Returns what
        :meth:`receive` returns (but never ``"size"`` or ``"magic"``)."""
        if not packet_is_finite(packet):
            self._bump("refused_nonfinite")
            return "refused" if self._is_peer(sender) else "foreign"
        live = self.connected
        if live and _host(sender) != _host(self.peer):
            self._bump("dropped_foreign")
            return "foreign"
        if live and not sequence_is_newer(packet.sequence, self.last_sequence):
            self._bump("dropped_stale")
            return "stale"
        if not self._time_is_sane(packet.time_s, t_wall, live):
            self._bump("refused_time")
            return "refused"
        x, y, z = packet.vector
        norm = math.sqrt(x * x + y * y + z * z)
        if norm > self._R_refuse:
            self._bump("refused_workspace")
            return "refused"
        p = self._p_new
        p[0], p[1], p[2] = x, y, z
        if norm > self._R:
            p *= self._R / norm
            self._bump("positions_clamped")
        self._accept(packet, p, t_wall, sender, new_session=not live)
        return "ok"

    def _time_is_sane(self, t_device: float, t_wall: float, live: bool) -> bool:
        """The device time is a clock in s (``|t| <= MAX_DEVICE_TIME_S``) and, in a live
        session, follows the bridge's clock: its offset ``t_wall - t_device`` is within
        ``device_time_window_s`` of the session's smallest, or it repeats the last accepted
        time (a device without a clock)."""
        if not abs(t_device) <= MAX_DEVICE_TIME_S:
            return False
        if not live or t_device == self._t_last_device:
            return True
        excess = (t_wall - t_device) - self._offset_min
        return abs(excess) <= self.params.device_time_window_s

    def _is_peer(self, sender) -> bool:
        return not self.connected or _host(sender) == _host(self.peer)

    def _accept(self, packet: Packet, p: np.ndarray, t_wall: float, sender, new_session: bool):
        status = self.status
        if new_session:
            self.velocity[:] = 0.0
            self._offset_min = math.inf
            status[_INDEX["delay_excess_max_s"]] = 0.0
        else:
            dt = packet.time_s - self._t_last_device
            if not dt > 0.0:
                dt = t_wall - self._t_last_wall
            if 0.0 < dt <= self.params.velocity_max_gap_s:
                a = 1.0 - math.exp(-self._omega * dt)
                # v += a ((p - p_prev) / dt - v), in place.
                self.velocity *= 1.0 - a
                self.velocity += (a / dt) * (p - self.position)
            else:
                self.velocity[:] = 0.0
        self.position[:] = p
        self.hand_on = bool(packet.bits & BUTTON_HAND_ON)
        self.peer = sender
        self.last_sequence = packet.sequence
        self._t_last_wall = t_wall
        if new_session or packet.time_s != self._t_last_device:
            # The delay figures need a clock that advances (a repeated time says nothing).
            offset = t_wall - packet.time_s
            if offset < self._offset_min:
                self._offset_min = offset
            excess = offset - self._offset_min
            status[_INDEX["delay_excess_s"]] = excess
            if excess > status[_INDEX["delay_excess_max_s"]]:
                status[_INDEX["delay_excess_max_s"]] = excess
        self._t_last_device = packet.time_s
        status[_INDEX["packets_ok"]] += 1.0
        status[_INDEX["connected"]] = 1.0
        status[_INDEX["watchdog_tripped"]] = 0.0
        status[_INDEX["age_s"]] = 0.0

    # ------------------------------------------------------------------ watchdog
    def poll_watchdog(self, t_wall: float) -> bool:
        """Updates the packet age; trips (hands off, counted once) when a live session has had
        no accepted packet for ``watchdog_s``. Returns True on the tick it trips."""
        status = self.status
        if not self.connected:
            return False
        age = t_wall - self._t_last_wall
        status[_INDEX["age_s"]] = age
        if age < self.params.watchdog_s:
            return False
        status[_INDEX["connected"]] = 0.0
        status[_INDEX["watchdog_tripped"]] = 1.0
        status[_INDEX["watchdog_trips"]] += 1.0
        self.hand_on = False
        self.velocity[:] = 0.0
        return True

    # ------------------------------------------------------------------ reply
    @property
    def haptic_on(self) -> bool:
        """The feedback is rendered while the hand is on and the session is live."""
        return self.hand_on and self.connected

    def reply_values(
        self, f_f, sim_time_s: float, *, run_ended: bool = False
    ) -> tuple[int, float, np.ndarray, int]:
        """The answer to the peer as ``(sequence, sim_time_s, force, flags)``: ``f_f`` (N)
        clamped to ``max_force_N`` and zeroed unless :attr:`haptic_on` (a non-finite force is
        sent as zero and counted as clamped), the last accepted sequence number, the flags.
        Counted as a reply sent; the force array is reused by the next call."""
        f = self._force
        flags = 0
        if self.haptic_on:
            f[:] = f_f
            norm = math.sqrt(float(f @ f))
            if not math.isfinite(norm):
                f[:] = 0.0
                self._bump("forces_clamped")
            elif norm > self._fmax:
                f *= self._fmax / norm
                self._bump("forces_clamped")
            flags |= FLAG_HAPTIC_ON
        else:
            f[:] = 0.0
        if self.tripped:
            flags |= FLAG_WATCHDOG
        if run_ended:
            flags |= FLAG_RUN_ENDED
        self._bump("replies_sent")
        return self.last_sequence % _SEQ_MOD, float(sim_time_s), f, flags

    def reply(self, f_f, sim_time_s: float, *, run_ended: bool = False) -> bytearray:
        """The answer to the peer as a datagram (:meth:`reply_values`). The returned buffer
        is reused by the next call."""
        sequence, t, f, flags = self.reply_values(f_f, sim_time_s, run_ended=run_ended)
        PACKET.pack_into(
            self._buffer, 0, SIM_MAGIC, sequence, t, float(f[0]), float(f[1]), float(f[2]), flags
        )
        return self._buffer


class RoundTripMeter:
    """The device side's round-trip time: the time from sending sequence ``k`` to receiving a
    reply that acknowledges ``k``. Keeps the send times of the last ``window`` packets.

    Args:
        window: how many outstanding send times are remembered.
    """

    def __init__(self, window: int = 4096):
        self._window = int(window)
        self._sent = np.full(self._window, np.nan)
        self._seq = np.full(self._window, -1, dtype=np.int64)
        self.samples: list[float] = []

    def sent(self, sequence: int, t: float) -> None:
        """Records that ``sequence`` left at time ``t`` s."""
        i = sequence % self._window
        self._seq[i] = sequence
        self._sent[i] = t

    def acknowledged(self, sequence: int, t: float) -> float | None:
        """A reply acknowledging ``sequence`` arrived at ``t``: returns the round trip (s), or
        None when that send time is unknown (too old, or already measured)."""
        i = sequence % self._window
        if self._seq[i] != sequence:
            return None
        rtt = t - float(self._sent[i])
        self._seq[i] = -1
        self.samples.append(rtt)
        return rtt
