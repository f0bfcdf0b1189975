"""The device bridge's wire format and link logic (no Drake, no sockets)."""

import math
import struct

import numpy as np
import pytest

from hapticnav.common.errors import ConfigError
from hapticnav.live import protocol as P

R = 0.08


def make_link(**kwargs) -> P.DeviceLink:
    return P.DeviceLink(P.LinkParams(workspace_radius_m=R, **kwargs))


def device(seq, t=0.0, p=(0.0, 0.0, 0.0), buttons=P.BUTTON_HAND_ON) -> bytes:
    return P.pack_device(seq, t, p, buttons)


def test_layout_is_the_documented_one():
    assert P.PACKET.format == "<4sId3dB"
    assert P.PACKET_SIZE == 41
    data = P.pack_device(7, 1.25, [0.01, -0.02, 0.03], 1)
    # Field by field, little-endian, no padding.
    assert data[:4] == b"HNDV"
    assert int.from_bytes(data[4:8], "little") == 7
    assert struct.unpack("<d", data[8:16])[0] == 1.25
    assert struct.unpack("<3d", data[16:40]) == (0.01, -0.02, 0.03)
    assert data[40] == 1


def test_round_trips_both_directions():
    d = P.unpack_device(P.pack_device(2**32 - 1, -3.5, [0.07, 0.0, -0.01], 0xFF))
    assert (d.magic, d.sequence, d.time_s, d.vector, d.bits) == (
        b"HNDV",
        2**32 - 1,
        -3.5,
        (0.07, 0.0, -0.01),
        0xFF,
    )
    s = P.unpack_sim(P.pack_sim(2**32 + 5, 12.0, [1.5, -2.0, 0.25], P.FLAG_WATCHDOG))
    assert (s.magic, s.sequence, s.time_s, s.vector, s.bits) == (
        b"HNSM",
        5,
        12.0,
        (1.5, -2.0, 0.25),
        P.FLAG_WATCHDOG,
    )


@pytest.mark.parametrize(
    "data, reason",
    [
        (device(1)[:-1], "size"),
        (device(1) + b"\0", "size"),
        (b"", "size"),
        (P.pack_sim(1, 0.0, [0, 0, 0], 0), "magic"),
        (b"XXXX" + device(1)[4:], "magic"),
        (device(1, t=math.nan), "nonfinite"),
        (device(1, p=(0.0, math.inf, 0.0)), "nonfinite"),
        (device(1, p=(math.nan, 0.0, 0.0)), "nonfinite"),
    ],
)
def test_unpack_refuses_malformed(data, reason):
    with pytest.raises(P.ProtocolError) as error:
        P.unpack_device(data)
    assert error.value.reason == reason


def test_sequence_serial_arithmetic():
    assert P.sequence_is_newer(2, 1)
    assert not P.sequence_is_newer(1, 1)  # a repeat
    assert not P.sequence_is_newer(1, 2)  # out of order
    assert P.sequence_is_newer(0, 2**32 - 1)  # the wrap
    assert P.sequence_is_newer(3, 2**32 - 2)
    assert not P.sequence_is_newer(2**32 - 1, 0)


def test_every_rejection_is_counted_and_nothing_propagates():
    link = make_link()
    sender = ("127.0.0.1", 5000)
    assert link.receive(device(10, 0.0, (0.01, 0.02, 0.03)), 0.0, sender) == "ok"
    good = link.position.copy()
    outcomes = [
        link.receive(device(11)[:40], 0.001, sender),
        link.receive(b"HNSM" + device(11)[4:], 0.002, sender),
        link.receive(device(11, t=math.nan), 0.003, sender),
        link.receive(device(11, p=(math.inf, 0, 0)), 0.004, sender),
        link.receive(device(11, p=(0.2, 0, 0)), 0.005, sender),  # far outside the workspace
        link.receive(device(10, 0.006, (0.0, 0.0, 0.0)), 0.006, sender),  # repeat
        link.receive(device(9, 0.007, (0.0, 0.0, 0.0)), 0.007, sender),  # out of order
        link.receive(device(12, 0.008), 0.008, ("10.0.0.7", 5000)),  # another host
    ]
    assert outcomes == [
        "size",
        "magic",
        "refused",
        "refused",
        "refused",
        "stale",
        "stale",
        "foreign",
    ]
    assert link.count("dropped_size") == 1
    assert link.count("dropped_magic") == 1
    assert link.count("refused_nonfinite") == 2
    assert link.count("refused_workspace") == 1
    assert link.count("dropped_stale") == 2
    assert link.count("dropped_foreign") == 1
    assert link.count("packets_ok") == 1
    np.testing.assert_array_equal(link.position, good)
    assert np.all(np.isfinite(link.velocity))
    assert link.last_sequence == 10


def test_slightly_outside_the_workspace_is_clamped_onto_it():
    link = make_link(workspace_tolerance_m=0.01)
    assert link.receive(device(1, 0.0, (0.085, 0.0, 0.0)), 0.0, "a") == "ok"
    assert link.count("positions_clamped") == 1
    np.testing.assert_allclose(link.position, [R, 0.0, 0.0], atol=1e-15)
    assert link.receive(device(2, 0.001, (0.0, 0.0, -0.0905)), 0.001, "a") == "refused"
    np.testing.assert_allclose(link.position, [R, 0.0, 0.0], atol=1e-15)


def test_velocity_is_the_filtered_finite_difference():
    link = make_link(velocity_cutoff_hz=30.0)
    v_true = np.array([0.02, -0.01, 0.005])
    dt = 0.001
    for k in range(200):  # 200 ms = 38 time constants of the 30 Hz filter
        t = k * dt
        assert link.receive(device(k + 1, t, tuple(v_true * t)), 10.0 + t, "a") == "ok"
    np.testing.assert_allclose(link.velocity, v_true, rtol=1e-9)
    # A step in position: the first-order response after one sample is a = 1 - exp(-w dt).
    link = make_link(velocity_cutoff_hz=30.0)
    link.receive(device(1, 0.0, (0.0, 0.0, 0.0)), 0.0, "a")
    link.receive(device(2, dt, (0.001, 0.0, 0.0)), dt, "a")
    a = 1.0 - math.exp(-2.0 * math.pi * 30.0 * dt)
    assert link.velocity[0] == pytest.approx(a * 0.001 / dt, rel=1e-12)


def test_velocity_restarts_after_a_gap_and_uses_arrival_time_without_device_clock():
    link = make_link(velocity_max_gap_s=0.1)
    link.receive(device(1, 0.0, (0.0, 0.0, 0.0)), 0.0, "a")
    link.receive(device(2, 0.001, (0.001, 0.0, 0.0)), 0.001, "a")
    assert link.velocity[0] > 0
    link.receive(device(3, 0.3, (0.002, 0.0, 0.0)), 0.3, "a")  # 0.3 s gap (below the watchdog)
    assert link.velocity[0] == 0.0
    # A device whose clock does not advance: the arrival times give the step.
    link = make_link()
    link.receive(device(1, 5.0, (0.0, 0.0, 0.0)), 0.0, "a")
    link.receive(device(2, 5.0, (0.001, 0.0, 0.0)), 0.002, "a")
    assert link.velocity[0] > 0


def test_watchdog_trips_after_the_timeout_counts_once_and_resumes():
    link = make_link(watchdog_s=0.5)
    link.receive(device(1000, 0.0, (0.0, 0.0, 0.04)), 1.0, "a")
    link.receive(device(1001, 0.001, (0.0, 0.0, 0.041)), 1.001, "a")
    assert link.hand_on and link.haptic_on
    assert not link.poll_watchdog(1.001 + 0.499)
    assert link.poll_watchdog(1.001 + 0.5)
    assert not link.poll_watchdog(1.001 + 0.9)  # once per silence
    assert link.count("watchdog_trips") == 1
    assert link.tripped and not link.connected and not link.hand_on
    np.testing.assert_array_equal(link.velocity, 0.0)
    flags = P.unpack_sim(link.reply([1.0, 0.0, 0.0], 3.0)).bits
    assert flags & P.FLAG_WATCHDOG and not flags & P.FLAG_HAPTIC_ON
    # A restarted client (sequence from 1, another port) takes over.
    assert link.receive(device(1, 0.0, (0.0, 0.0, 0.02)), 2.0, "b") == "ok"
    assert link.connected and not link.tripped and link.peer == "b"
    reply = P.unpack_sim(link.reply([1.0, 0.0, 0.0], 3.0))
    assert reply.bits == P.FLAG_HAPTIC_ON and reply.sequence == 1
    assert link.count("watchdog_trips") == 1


def test_no_trip_before_the_first_packet():
    link = make_link()
    assert not link.poll_watchdog(100.0)
    assert link.count("watchdog_trips") == 0 and not link.hand_on


def test_reply_clamps_the_force_and_zeroes_it_hands_off():
    link = make_link(max_force_N=12.0)
    link.receive(device(5, 0.0, (0.0, 0.0, 0.0), buttons=P.BUTTON_HAND_ON), 0.0, "a")
    reply = P.unpack_sim(bytes(link.reply([30.0, 0.0, 40.0], 1.5)))
    assert reply.magic == b"HNSM" and reply.sequence == 5 and reply.time_s == 1.5
    np.testing.assert_allclose(reply.vector, [12.0 * 0.6, 0.0, 12.0 * 0.8], rtol=1e-12)
    assert reply.bits == P.FLAG_HAPTIC_ON
    assert link.count("forces_clamped") == 1
    reply = P.unpack_sim(bytes(link.reply([math.nan, 0.0, 0.0], 1.5)))
    assert reply.vector == (0.0, 0.0, 0.0)
    # Hand released (button bit 0 clear): no force, haptic flag off.
    link.receive(device(6, 0.001, (0.0, 0.0, 0.0), buttons=0), 0.001, "a")
    reply = P.unpack_sim(bytes(link.reply([3.0, 0.0, 0.0], 1.6)))
    assert reply.vector == (0.0, 0.0, 0.0) and reply.bits == 0
    ended = P.unpack_sim(bytes(link.reply([3.0, 0.0, 0.0], 1.7, run_ended=True)))
    assert ended.bits & P.FLAG_RUN_ENDED


def test_delay_excess_is_free_of_the_clock_offset():
    link = make_link()
    offset = 12345.0  # the device's clock is far from the sim's
    delays = [0.002, 0.001, 0.004, 0.001]
    for k, d in enumerate(delays):
        t_dev = k * 0.001
        link.receive(device(k + 1, t_dev, (0.0, 0.0, 0.0)), offset + t_dev + d, "a")
    status = dict(zip(P.LINK_STATUS_LABELS, link.status, strict=True))
    assert status["delay_excess_s"] == pytest.approx(0.0, abs=1e-9)
    # 0.004 above the smallest delay seen so far (0.001).
    assert status["delay_excess_max_s"] == pytest.approx(0.003, abs=1e-9)


def test_round_trip_meter():
    meter = P.RoundTripMeter(window=8)
    meter.sent(3, 1.0)
    meter.sent(4, 1.001)
    assert meter.acknowledged(3, 1.0025) == pytest.approx(0.0025)
    assert meter.acknowledged(3, 1.003) is None  # measured already
    meter.sent(12, 2.0)  # overwrites slot of 4
    assert meter.acknowledged(4, 2.0) is None


def test_bad_link_params_name_the_field():
    with pytest.raises(ConfigError, match=r"link.watchdog_s: got 0.0"):
        P.LinkParams(watchdog_s=0.0).validate()
    with pytest.raises(ConfigError, match=r"link.max_force_N: got nan"):
        P.LinkParams(max_force_N=math.nan).validate()


def test_the_peer_is_a_host_and_its_latest_port_is_answered():
    link = make_link()
    assert link.receive(device(1), 0.0, ("127.0.0.1", 5000)) == "ok"
    # A client that opens a new socket (a new port) for each datagram is the same device.
    assert link.receive(device(2, 0.001), 0.001, ("127.0.0.1", 5002)) == "ok"
    assert link.peer == ("127.0.0.1", 5002)
    assert link.receive(device(3, 0.002), 0.002, ("192.168.1.9", 5002)) == "foreign"


def _status(link) -> dict:
    return dict(zip(P.LINK_STATUS_LABELS, link.status, strict=True))


@pytest.mark.parametrize("t_bad", [1e300, -1e300, 12345.0 + 5.0, 12345.0 - 3.0])
def test_a_device_time_off_the_bridges_clock_is_refused_and_counted(t_bad):
    """A device time far from the bridge's clock (1e300, or a jump of seconds) is refused like
    other bad datagrams: answered, counted, nothing used, and kept out of the delay figures."""
    link = make_link()
    offset = 100.0  # the bridge's clock minus the device's: any, fixed per session
    for k in range(5):
        t_dev = 12345.0 + k * 0.002
        assert link.receive(device(k + 1, t_dev, (0.01, 0.0, 0.0)), offset + t_dev, "a") == "ok"
    before = link.position.copy()
    t_wall = offset + 12345.0 + 0.012
    assert link.receive(device(6, t_bad, (0.02, 0.0, 0.0)), t_wall, "a") == "refused"
    status = _status(link)
    assert status["refused_time"] == 1 and status["packets_ok"] == 5
    assert status["delay_excess_s"] == 0.0 and status["delay_excess_max_s"] == 0.0
    np.testing.assert_array_equal(link.position, before)
    assert link.last_sequence == 5
    # The next sane datagram is accepted; a delay within the window (0.3 s late) is kept.
    assert link.receive(device(7, 12345.012, (0.02, 0.0, 0.0)), t_wall + 0.3, "a") == "ok"
    assert _status(link)["delay_excess_max_s"] == pytest.approx(0.3)


def test_a_session_does_not_start_on_an_insane_device_time():
    link = make_link()
    assert link.receive(device(1, 1e300), 0.0, "a") == "refused"
    assert link.receive(device(2, -2e10), 0.0, "a") == "refused"
    assert not link.connected and link.count("refused_time") == 2
    # Any clock in seconds up to MAX_DEVICE_TIME_S starts one (Unix time, say).
    assert link.receive(device(3, 1.7e9), 0.0, "a") == "ok"
    assert P.MAX_DEVICE_TIME_S == 1e10


def test_a_device_without_a_clock_is_accepted_and_adds_no_delay():
    """A device time that never advances (a device without a clock) is not off the bridge's
    clock by the session's length: it is accepted, and its delay figures stay at zero."""
    link = make_link()
    for k in range(40):  # 4 s of datagrams, all at device time 0
        assert link.receive(device(k + 1, 0.0, (0.0, 0.0, 0.001 * k)), 0.1 * k, "a") == "ok"
    status = _status(link)
    assert status["refused_time"] == 0 and status["delay_excess_max_s"] == 0.0


def test_the_device_time_window_is_a_checked_link_param():
    with pytest.raises(ConfigError, match=r"link.device_time_window_s: got 0.0"):
        P.LinkParams(device_time_window_s=0.0).validate()
    link = make_link(device_time_window_s=10.0)
    link.receive(device(1, 0.0), 0.0, "a")
    assert link.receive(device(2, 0.0 + 5.0), 0.01, "a") == "ok"  # inside a 10 s window
