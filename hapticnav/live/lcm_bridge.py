"""The ``device_bridge`` over LCM, Drake's own transport (``hapticnav teleop --input lcm``).

The device publishes :class:`~hapticnav.live.lcmtypes.device_state_t` on
:data:`DEVICE_CHANNEL`; the bridge answers each accepted or refused one with a
:class:`~hapticnav.live.lcmtypes.device_command_t` on :data:`COMMAND_CHANNEL`. The fields are
the UDP datagrams' (:mod:`hapticnav.live.protocol`), and so is everything after decoding:
:class:`~hapticnav.live.device_bridge.LinkBridge` and its
:class:`~hapticnav.live.protocol.DeviceLink` (validation, clamps, velocity, watchdog).

The LCM end is the ``lcm`` package's ``LCM`` (the extra ``hapticnav[lcm]``), handled without
blocking at the bridge's tick, not pydrake's ``DrakeLcm``: ``DrakeLcm`` gives each subscription
a queue of one message that keeps the oldest and drops the newer ones (Drake issue 15234), and
pydrake cannot enlarge it, so a device at the tick's rate would lose its latest states (a
quarter to half of them here). The bridge's subscription queues :data:`QUEUE_CAPACITY`.
"""

from __future__ import annotations

import collections
import ipaddress
import os
import re
import struct
import time
import uuid

from hapticnav.common.errors import ConfigError
from hapticnav.live.device_bridge import MAX_DATAGRAMS_PER_TICK, LinkBridge
from hapticnav.live.lcmtypes import device_command_t, device_state_t
from hapticnav.live.protocol import DEVICE_MAGIC, LinkParams, Packet

#: Device -> simulation: ``device_state_t``.
DEVICE_CHANNEL = "HAPTICNAV_DEVICE_STATE"
#: Simulation -> device: ``device_command_t``.
COMMAND_CHANNEL = "HAPTICNAV_DEVICE_COMMAND"
#: The URL when none is given: ``LCM_DEFAULT_URL`` if set, else LCM's own default.
DEFAULT_URL = "udpm://239.255.76.67:7667?ttl=0"
#: How long :func:`open_lcm` waits for its probe message to come back, s.
PROBE_TIMEOUT_S = 1.0
#: Messages the bridge's subscription holds between two ticks.
QUEUE_CAPACITY = 4 * MAX_DATAGRAMS_PER_TICK

_UDPM = re.compile(r"udpm://([0-9.]+):(\d{1,5})(\?[A-Za-z0-9_=&.]*)?")
URL_HELP = "udpm://GROUP:PORT[?ttl=N] (GROUP an IPv4 multicast address, PORT 1..65535) or memq://"


def default_url() -> str:
    """``LCM_DEFAULT_URL`` from the environment, else :data:`DEFAULT_URL`."""
    return os.environ.get("LCM_DEFAULT_URL") or DEFAULT_URL


def check_url(url: str) -> str:
    """``url`` if it is an LCM URL the bridge can use; ``ConfigError`` (one line) otherwise."""
    if url == "memq://":
        return url
    match = _UDPM.fullmatch(url or "")
    ok = match is not None and 1 <= int(match.group(2)) <= 65535
    if ok:
        try:
            ok = ipaddress.IPv4Address(match.group(1)).is_multicast
        except ValueError:
            ok = False
    if not ok:
        raise ConfigError(f"--input lcm: URL {url!r}; allowed: {URL_HELP}")
    return url


def _lcm_module():
    try:
        import lcm
    except ImportError:
        raise ConfigError(
            "--input lcm: needs the lcm package (pip install 'hapticnav[lcm]'); allowed: an "
            "installation with it, or --input udp:PORT"
        ) from None
    return lcm


def open_lcm(url: str | None = None, *, probe_timeout_s: float = PROBE_TIMEOUT_S):
    """An ``lcm.LCM`` on ``url`` (default: :func:`default_url`) that is known to work: a probe
    message published on it comes back within ``probe_timeout_s``.

    Raises ``ConfigError`` with one line naming the URL and the reason (no ``lcm`` package, a
    bad URL, nothing received: no multicast route, e.g. ``sudo ip route add 224.0.0.0/4 dev
    lo`` on a machine without a network, or a firewall)."""
    url = check_url(url if url else default_url())
    lcm = _lcm_module()
    try:
        lc = lcm.LCM(url)
    except (RuntimeError, OSError) as e:
        raise ConfigError(f"--input lcm: URL {url!r}: {e}; allowed: {URL_HELP}") from None
    channel = f"HAPTICNAV_PROBE_{os.getpid()}_{uuid.uuid4().hex[:8]}"
    received = []
    subscription = lc.subscribe(channel, lambda _, data: received.append(data))
    try:
        lc.publish(channel, b"probe")
        deadline = time.monotonic() + probe_timeout_s
        while not received and time.monotonic() < deadline:
            lc.handle_timeout(10)
    finally:
        lc.unsubscribe(subscription)
    if not received:
        raise ConfigError(
            f"--input lcm: URL {url!r}: a message published there did not come back within "
            f"{probe_timeout_s:g} s; allowed: a URL this machine can send and receive on (for "
            "multicast without a network: sudo ip route add 224.0.0.0/4 dev lo)"
        )
    return lc


class LcmDeviceBridge(LinkBridge):
    """A haptic device reached over LCM: the ports, state, tick and link logic of
    :class:`~hapticnav.live.device_bridge.DeviceBridge` (named ``device_bridge`` too), with
    ``device_state_t`` / ``device_command_t`` messages in place of the datagrams.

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

    At every tick it handles the LCM messages waiting (without blocking), decodes at most
    ``MAX_DATAGRAMS_PER_TICK`` messages (a message whose fingerprint is not ``device_state_t``'s
    counts as ``dropped_magic``, a short one as ``dropped_size``; when more wait than a tick
    can take, the oldest are dropped as ``dropped_stale``) and answers each accepted or
    refused one. LCM has no sender address: every device on the channel is one device (its
    sequence numbers must increase). One bridge serves one simulation.

    Args:
        rate_hz: tick rate, Hz (the ``master``'s event rate).
        lcm: the ``lcm.LCM`` to use (:func:`open_lcm`; the caller's); default:
            ``open_lcm(url)`` (the bridge's).
        url: the LCM URL (of ``lcm`` if given, else opened here; default: :func:`default_url`).
        params: workspace, force limit, watchdog, velocity filter.
        clock: wall clock in s (default ``time.monotonic``).
        device_channel, command_channel: the channels (default :data:`DEVICE_CHANNEL`,
            :data:`COMMAND_CHANNEL`).
    """

    def __init__(
        self,
        *,
        rate_hz: float,
        lcm=None,
        url: str | None = None,
        params: LinkParams | None = None,
        clock=time.monotonic,
        device_channel: str = DEVICE_CHANNEL,
        command_channel: str = COMMAND_CHANNEL,
    ):
        super().__init__(rate_hz=rate_hz, params=params, clock=clock)
        #: The LCM URL (``url``, or the default).
        self.url = check_url(url if url else default_url())
        self._lcm = lcm if lcm is not None else open_lcm(self.url)
        self.device_channel = device_channel
        self.command_channel = command_channel
        self._inbox: collections.deque[bytes] = collections.deque()
        self._subscription = self._lcm.subscribe(
            device_channel, lambda _, data: self._inbox.append(data)
        )
        self._subscription.set_queue_capacity(QUEUE_CAPACITY)
        self._command = device_command_t()
        self._closed = False

    def _receive(self, now: float, f_f, t_sim: float) -> None:
        link = self._link
        for _ in range(QUEUE_CAPACITY):  # every message waiting, a flood bounded
            if self._lcm.handle_timeout(0) <= 0:
                break
        inbox = self._inbox
        while len(inbox) > MAX_DATAGRAMS_PER_TICK:  # a flood: keep the newest
            inbox.popleft()
            link.count_dropped("dropped_stale")
        for _ in range(min(len(inbox), MAX_DATAGRAMS_PER_TICK)):
            data = inbox.popleft()
            try:
                message = device_state_t.decode(data)
            except ValueError:  # another type's fingerprint
                link.count_dropped("dropped_magic")
                continue
            except struct.error:  # too short
                link.count_dropped("dropped_size")
                continue
            packet = Packet(
                DEVICE_MAGIC,
                message.sequence,
                message.time_s,
                tuple(message.p_m),
                message.buttons & 0xFF,
            )
            outcome = link.receive_packet(packet, now, self.device_channel)
            if outcome == "ok" or outcome == "refused":
                self._reply(f_f, t_sim, self.device_channel)

    def _reply(self, f_f, t_sim: float, address, *, run_ended: bool = False) -> None:
        sequence, t, f, flags = self._link.reply_values(f_f, t_sim, run_ended=run_ended)
        command = self._command
        command.sequence = sequence
        command.time_s = t
        command.f_f = [float(f[0]), float(f[1]), float(f[2])]
        command.flags = flags
        self._lcm.publish(self.command_channel, command.encode())

    def _is_open(self) -> bool:
        return not self._closed

    def close(self) -> None:
        """Sends the run-ended message and unsubscribes (idempotent)."""
        if not self._closed:
            self.send_run_ended()
            self._lcm.unsubscribe(self._subscription)
            self._closed = True
