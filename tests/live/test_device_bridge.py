"""The device bridge in a small diagram, with a real UDP client on 127.0.0.1."""

import math
import socket
import time

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from hapticnav.common.errors import ConfigError
from hapticnav.live import protocol as P
from hapticnav.live.device_bridge import DeviceBridge

RATE_HZ = 2500.0


class Rig:
    """The bridge fed a constant ``f_f``, simulated in real time, and a UDP client."""

    def __init__(self, f_f, **bridge_kwargs):
        builder = DiagramBuilder()
        self.bridge = builder.AddSystem(DeviceBridge(rate_hz=RATE_HZ, port=0, **bridge_kwargs))
        source = builder.AddSystem(ConstantVectorSource(np.asarray(f_f, float)))
        builder.Connect(source.get_output_port(), self.bridge.GetInputPort("f_f"))
        self.diagram = builder.Build()
        self.simulator = Simulator(self.diagram)
        self.simulator.set_target_realtime_rate(1.0)
        self.simulator.Initialize()
        self.address = self.bridge.address
        self.client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.client.bind(("127.0.0.1", 0))
        self.client.settimeout(0.0)

    def advance(self, dt: float) -> None:
        self.simulator.AdvanceTo(self.simulator.get_context().get_time() + dt)

    def output(self, name: str) -> np.ndarray:
        context = self.bridge.GetMyContextFromRoot(self.simulator.get_context())
        return self.bridge.GetOutputPort(name).Eval(context).copy()

    def status(self) -> dict:
        return dict(zip(P.LINK_STATUS_LABELS, self.output("link_status"), strict=True))

    def send(self, data: bytes) -> None:
        self.client.sendto(data, self.address)

    def replies(self) -> list[P.Packet]:
        out = []
        while True:
            try:
                data = self.client.recv(256)
            except BlockingIOError:
                return out
            out.append(P.unpack_sim(data))

    def close(self) -> None:
        self.client.close()
        self.bridge.close()


@pytest.fixture
def rig_factory():
    rigs = []

    def make(f_f, **kwargs):
        rigs.append(Rig(f_f, **kwargs))
        return rigs[-1]

    yield make
    for rig in rigs:
        rig.close()


def fly(rig: Rig, n: int, velocity, *, first_seq: int = 1, buttons=P.BUTTON_HAND_ON):
    """Sends ``n`` packets of a handle moving at ``velocity`` (m/s), one per 2 ms of
    simulated (= wall) time; returns the replies."""
    replies = []
    dt = 0.002
    velocity = np.asarray(velocity, float)
    for k in range(n):
        p = velocity * (k * dt)
        rig.send(P.pack_device(first_seq + k, k * dt, p, buttons))
        rig.advance(dt)
        replies += rig.replies()
    rig.advance(0.004)
    return replies + rig.replies()


def test_a_client_drives_the_outputs_and_gets_the_force_back(rig_factory):
    rig = rig_factory([3.0, 0.0, 4.0])
    velocity = [0.05, -0.02, 0.01]
    replies = fly(rig, 100, velocity)
    # One answer per packet, in order, each echoing the sequence number it answers.
    assert [r.sequence for r in replies] == list(range(1, 101))
    for r in replies:
        assert r.magic == P.SIM_MAGIC
        assert r.bits == P.FLAG_HAPTIC_ON
        assert r.vector == (3.0, 0.0, 4.0)
        assert r.time_s >= 0.0
    assert all(b.time_s >= a.time_s for a, b in zip(replies, replies[1:], strict=False))
    np.testing.assert_allclose(rig.output("p_m"), np.asarray(velocity) * 99 * 0.002, atol=1e-12)
    # The velocity estimate from positions alone (device clock: exact 2 ms steps).
    np.testing.assert_allclose(rig.output("v_m"), velocity, rtol=1e-6)
    for port in ("clutch", "clutch_engaged", "haptic_on"):
        assert rig.output(port)[0] == 1.0
    status = rig.status()
    assert status["packets_ok"] == 100 and status["replies_sent"] == 100
    assert status["connected"] == 1.0 and status["watchdog_trips"] == 0


def test_force_is_clamped_and_zero_hands_off(rig_factory):
    rig = rig_factory([0.0, 30.0, 0.0])
    replies = fly(rig, 5, [0.0, 0.0, 0.0])
    assert replies[-1].vector == (0.0, 12.0, 0.0)
    assert rig.status()["forces_clamped"] == 5
    replies = fly(rig, 5, [0.0, 0.0, 0.0], first_seq=6, buttons=0)
    assert replies[-1].vector == (0.0, 0.0, 0.0) and replies[-1].bits == 0
    assert rig.output("clutch")[0] == 0.0


def test_garbage_is_dropped_counted_and_never_propagated(rig_factory):
    rig = rig_factory([1.0, 0.0, 0.0])
    fly(rig, 5, [0.0, 0.0, 0.0])
    p_before = rig.output("p_m")
    rig.send(b"HNDV" + bytes(10))  # wrong size
    rig.send(P.pack_sim(6, 0.0, [0, 0, 0], 0))  # wrong magic
    rig.send(P.pack_device(6, math.nan, [0.0, 0.0, 0.0], 1))  # NaN time
    rig.send(P.pack_device(7, 0.02, [0.0, math.nan, 0.0], 1))  # NaN position
    rig.send(P.pack_device(8, 0.02, [0.5, 0.0, 0.0], 1))  # far outside the workspace
    rig.send(P.pack_device(3, 0.02, [0.01, 0.0, 0.0], 1))  # stale
    rig.advance(0.01)
    replies = rig.replies()
    # Only the well-formed refusals are answered, with the last sequence accepted (5).
    assert [r.sequence for r in replies] == [5, 5, 5]
    status = rig.status()
    assert status["dropped_size"] == 1
    assert status["dropped_magic"] == 1
    assert status["refused_nonfinite"] == 2
    assert status["refused_workspace"] == 1
    assert status["dropped_stale"] == 1
    assert status["packets_ok"] == 5
    np.testing.assert_array_equal(rig.output("p_m"), p_before)
    assert np.all(np.isfinite(rig.output("v_m")))


def test_watchdog_trips_within_its_timeout_of_silence_and_resumes(rig_factory):
    rig = rig_factory([1.0, 0.0, 0.0])
    fly(rig, 20, [0.1, 0.0, 0.0])
    assert rig.output("clutch")[0] == 1.0 and rig.output("v_m")[0] > 0.05
    silent_since = time.monotonic()  # the last packet left before this
    trip_wall = None
    while time.monotonic() - silent_since < 1.5:
        rig.advance(0.005)
        if rig.status()["watchdog_tripped"] == 1.0:
            trip_wall = time.monotonic() - silent_since
            break
    assert trip_wall is not None, "the watchdog never tripped"
    # Not before 0.5 s of silence (the last packet left earlier still), and promptly after
    # (loose bound: a loaded machine may pause the process).
    assert 0.5 - 0.02 <= trip_wall <= 0.5 + 0.25
    assert rig.output("clutch")[0] == 0.0 and rig.output("haptic_on")[0] == 0.0
    np.testing.assert_array_equal(rig.output("v_m"), 0.0)
    notice = rig.replies()
    assert notice and notice[-1].bits & P.FLAG_WATCHDOG and notice[-1].vector == (0.0, 0.0, 0.0)
    # Staying silent does not count again; a restarted client (sequence from 1) resumes.
    rig.advance(0.3)
    assert rig.status()["watchdog_trips"] == 1
    replies = fly(rig, 5, [0.0, 0.0, 0.0], first_seq=1)
    assert replies[-1].sequence == 5 and replies[-1].bits == P.FLAG_HAPTIC_ON
    status = rig.status()
    assert status["connected"] == 1.0 and status["watchdog_tripped"] == 0.0
    assert status["watchdog_trips"] == 1
    assert rig.output("clutch")[0] == 1.0


def test_run_ended_is_sent_on_close(rig_factory):
    rig = rig_factory([1.0, 0.0, 0.0])
    fly(rig, 3, [0.0, 0.0, 0.0])
    rig.bridge.close()
    deadline = time.monotonic() + 1.0
    replies = []
    while not replies and time.monotonic() < deadline:
        replies = rig.replies()
        time.sleep(0.01)
    assert replies and replies[-1].bits & P.FLAG_RUN_ENDED
    assert replies[-1].vector == (0.0, 0.0, 0.0) and replies[-1].sequence == 3


def test_a_port_in_use_gives_one_clear_line():
    holder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    holder.bind(("127.0.0.1", 0))
    port = holder.getsockname()[1]
    try:
        with pytest.raises(ConfigError) as error:
            DeviceBridge(rate_hz=RATE_HZ, port=port)
    finally:
        holder.close()
    message = str(error.value)
    assert "\n" not in message
    assert f"127.0.0.1:{port}" in message and "already in use" in message


@pytest.mark.parametrize(
    "kwargs, pattern",
    [
        ({"port": 70000}, r"port: got 70000; allowed: an integer 0\.\.65535"),
        ({"port": 0, "bind": "not an address!"}, r"bind address: got 'not an address!'"),
        ({"port": 0, "rate_hz": 0.0}, r"rate_hz: got 0\.0"),
    ],
)
def test_bad_bridge_arguments(kwargs, pattern):
    kwargs.setdefault("rate_hz", RATE_HZ)
    with pytest.raises(ConfigError, match=pattern):
        DeviceBridge(**kwargs)
