"""The ``device_bridge``: a real haptic device over UDP in place of the operator and device,
and :class:`LinkBridge`, what every transport's bridge shares."""

from __future__ import annotations

import errno
import math
import socket
import time

import numpy as np
from pydrake.systems.framework import LeafSystem

from hapticnav.common.errors import ConfigError
from hapticnav.live.protocol import (
    LINK_STATUS_LABELS,
    PACKET_SIZE,
    DeviceLink,
    LinkParams,
)

#: Datagrams read per tick at most (the rest wait for the next tick), so a flood cannot stall
#: the simulation.
MAX_DATAGRAMS_PER_TICK = 64


def open_udp_socket(host: str, port: int) -> socket.socket:
    """A non-blocking UDP socket bound to ``(host, port)`` (``port`` 0: any free port).

    Raises ``ConfigError`` with one line naming the address and the reason when it cannot be
    bound (in use, not an address of this machine, no permission).
    """
    if not isinstance(port, int) or isinstance(port, bool) or not 0 <= port <= 65535:
        raise ConfigError(f"device bridge port: got {port!r}; allowed: an integer 0..65535")
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)
    except (socket.gaierror, UnicodeError) as error:
        raise ConfigError(
            f"device bridge bind address: got {host!r}; allowed: an address of this machine "
            f"(e.g. 127.0.0.1 or 0.0.0.0) ({error})"
        ) from None
    family, _, _, _, address = infos[0]
    sock = socket.socket(family, socket.SOCK_DGRAM)
    try:
        sock.bind(address)
    except OSError as error:
        sock.close()
        why = "already in use" if error.errno == errno.EADDRINUSE else error.strerror
        raise ConfigError(
            f"device bridge: cannot bind UDP {host}:{port}: {why}; allowed: a free UDP port "
            "(or 0 for any free port)"
        ) from None
    sock.setblocking(False)
    return sock


class LinkBridge(LeafSystem):
    """A haptic device reached through a transport (UDP: :class:`DeviceBridge`; LCM:
    :class:`hapticnav.live.lcm_bridge.LcmDeviceBridge`), in place of the ``operator`` and of
    the ``master``'s simulated hand and device. The ports, the state, the tick, the watchdog
    and the link logic (:class:`~hapticnav.live.protocol.DeviceLink`: validation, clamps,
    velocity) are the same for every transport; a subclass only receives (:meth:`_receive`)
    and replies (:meth:`_reply`). Its ports are documented in :class:`DeviceBridge`.

    Args:
        rate_hz: tick rate, Hz (the ``master``'s event rate).
        params: workspace, force limit, watchdog, velocity filter.
        clock: wall clock in s (default ``time.monotonic``).
    """

    def __init__(self, *, rate_hz: float, params: LinkParams | None = None, clock=time.monotonic):
        super().__init__()
        self.set_name("device_bridge")
        if not (isinstance(rate_hz, (int, float)) and math.isfinite(rate_hz) and rate_hz > 0):
            raise ConfigError(f"device bridge rate_hz: got {rate_hz!r}; allowed: a number > 0")
        self._link = DeviceLink(params)
        self._clock = clock
        self._f_f = self.DeclareVectorInputPort("f_f", 3)
        self._p = self.DeclareDiscreteState(3)
        self._v = self.DeclareDiscreteState(3)
        self._hand = self.DeclareDiscreteState(1)
        self._status = self.DeclareDiscreteState(len(LINK_STATUS_LABELS))
        self.DeclareStateOutputPort("p_m", self._p)
        self.DeclareStateOutputPort("v_m", self._v)
        self.DeclareStateOutputPort("clutch_engaged", self._hand)
        self.DeclareStateOutputPort("clutch", self._hand)
        self.DeclareStateOutputPort("haptic_on", self._hand)
        self.DeclareStateOutputPort("link_status", self._status)
        self.DeclarePeriodicDiscreteUpdateEvent(
            period_sec=1.0 / rate_hz, offset_sec=0.0, update=self._update
        )
        self.DeclareForcedDiscreteUpdateEvent(self._update)
        self._last_sim_time = 0.0

    @property
    def link(self) -> DeviceLink:
        """The link state machine (counters, peer, last packet)."""
        return self._link

    def _receive(self, now: float, f_f, t_sim: float) -> None:
        """Feeds the messages waiting (at most ``MAX_DATAGRAMS_PER_TICK``) to the link and
        answers each accepted or refused one (:meth:`_reply`)."""
        raise NotImplementedError

    def _reply(self, f_f, t_sim: float, address, *, run_ended: bool = False) -> None:
        """Sends the link's answer (:meth:`DeviceLink.reply_values`) to ``address``."""
        raise NotImplementedError

    def _is_open(self) -> bool:
        return True

    def _update(self, context, discrete_state):
        link = self._link
        now = self._clock()
        t_sim = context.get_time()
        self._last_sim_time = t_sim
        f_f = self._f_f.Eval(context)
        self._receive(now, f_f, t_sim)
        if link.poll_watchdog(now) and link.peer is not None:
            self._reply(f_f, t_sim, link.peer)  # tell the device, in case it hears
        discrete_state.get_mutable_vector(self._p).set_value(link.position)
        discrete_state.get_mutable_vector(self._v).set_value(link.velocity)
        discrete_state.get_mutable_vector(self._hand)[0] = 1.0 if link.haptic_on else 0.0
        discrete_state.get_mutable_vector(self._status).set_value(link.status)

    def send_run_ended(self, sim_time_s: float | None = None) -> None:
        """Sends the peer (if any) a last message with the run-ended flag and zero force."""
        link = self._link
        if link.peer is None or not self._is_open():
            return
        t = self._last_sim_time if sim_time_s is None else float(sim_time_s)
        link.hand_on = False
        self._reply(np.zeros(3), t, link.peer, run_ended=True)


class DeviceBridge(LinkBridge):
    """A haptic device on another program (or computer), reached over UDP: it stands for the
    ``operator`` and the ``master``'s simulated hand and device, so the master law (and tank)
    and the rest of the diagram are unchanged; the bridge is only the transport.

    .. pydrake_system::

        name: device_bridge
        input_ports:
        - f_f
        output_ports:
        - p_m
        - v_m
        - clutch_engaged
        - clutch
        - haptic_on
        - link_status

    At every tick (period ``1 / rate_hz``, the ``master``'s event rate) it reads the datagrams
    waiting on its socket (at most ``MAX_DATAGRAMS_PER_TICK``), validates them with
    :class:`~hapticnav.live.protocol.DeviceLink` (size, magic, finite, workspace, sequence),
    answers every accepted or refused one to its sender with the force ``f_f`` (clamped,
    zero unless the feedback is on) and runs the watchdog on the wall clock. The wire format
    is in :mod:`hapticnav.live.protocol` and ``docs/device-bridge.md``.

    - ``f_f`` (3): the feedback force to render on the handle, N (master frame = W).
    - ``p_m``, ``v_m`` (3 each): the device's handle position (m, the last accepted packet)
      and velocity (m/s, low-passed finite difference of the positions), master frame = W.
    - ``clutch_engaged``, ``clutch`` (1 each): 1 while the hand is on (button bit 0) and the
      link is live; 0 before the first packet and after a watchdog trip (hands off: the
      master commands no velocity and the vehicle holds, the field alone acts).
    - ``haptic_on`` (1): the feedback is displayed: the same as ``clutch`` (the force is
      rendered only while a hand holds the handle).
    - ``link_status`` (17): counters and timing, see
      :data:`~hapticnav.live.protocol.LINK_STATUS_LABELS` (counts, 0/1 flags, s).

    All outputs are state (updated at the tick), so ``f_f`` may depend on them with no
    algebraic loop. There is no ``f_h``: a real device does not measure the hand's force (so
    the master-side tank, which meters it, is not available with a device). The socket is I/O
    outside the Context: one bridge serves one simulation.

    Args:
        rate_hz: tick rate, Hz (the ``master``'s event rate).
        port: UDP port to bind (0: any free port; read it back from :attr:`address`).
        bind: address to bind, default ``127.0.0.1`` (this machine only).
        params: workspace, force limit, watchdog, velocity filter
            (:class:`~hapticnav.live.protocol.LinkParams`).
        clock: wall clock in s (default ``time.monotonic``).
        udp_socket: an already bound socket (:func:`open_udp_socket`) to use instead of
            binding ``bind:port`` here (so a command can refuse a busy port before anything
            else starts); the bridge owns it from then on.
    """

    def __init__(
        self,
        *,
        rate_hz: float,
        port: int,
        bind: str = "127.0.0.1",
        params: LinkParams | None = None,
        clock=time.monotonic,
        udp_socket: socket.socket | None = None,
    ):
        super().__init__(rate_hz=rate_hz, params=params, clock=clock)
        if udp_socket is None:
            udp_socket = open_udp_socket(bind, port)
        udp_socket.setblocking(False)
        self._socket = udp_socket
        self._buffer = bytearray(PACKET_SIZE + 1)  # one more: a too long datagram is seen
        self._view = memoryview(self._buffer)

    @property
    def address(self) -> tuple[str, int]:
        """The bound ``(host, port)``."""
        return self._socket.getsockname()[:2]

    def _send(self, data, address) -> None:
        try:
            self._socket.sendto(data, address)
        except OSError:
            pass  # the peer's port is closed (ICMP) or the buffer is full: the next reply

    def _reply(self, f_f, t_sim: float, address, *, run_ended: bool = False) -> None:
        self._send(self._link.reply(f_f, t_sim, run_ended=run_ended), address)

    def _is_open(self) -> bool:
        return self._socket.fileno() >= 0

    def _receive(self, now: float, f_f, t_sim: float) -> None:
        link = self._link
        sock = self._socket
        for _ in range(MAX_DATAGRAMS_PER_TICK):
            try:
                n, sender = sock.recvfrom_into(self._buffer)
            except BlockingIOError:
                break
            except OSError:
                continue  # e.g. ICMP port unreachable reported on the next read
            outcome = link.receive(self._view[:n], now, sender)
            if outcome == "ok" or outcome == "refused":
                self._reply(f_f, t_sim, sender)

    def close(self) -> None:
        """Sends the run-ended datagram and closes the socket (idempotent)."""
        if self._socket.fileno() >= 0:
            self.send_run_ended()
            self._socket.close()
