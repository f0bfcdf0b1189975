"""Cost of the device bridge against the simulated hand and device it replaces in ``master``.

Three small diagrams, each simulated unpaced for ``--duration`` s at the default rates (the
``master``'s 500 Hz events of 5 substeps of 2.5 kHz; the bridge ticks at the master's event
rate), the slave's velocity from a constant source:

1. ``operator`` + ``master`` (the scripted hand on a 4 cm target, the simulated device);
2. ``device_bridge`` + ``master`` (device input) with no client (every tick reads an empty
   socket);
3. the same with a client sending 1 kHz of packets (pre-queued in the socket so the client
   costs nothing during the timing: ``--packets`` datagrams, one per ms of simulated time,
   each answered).

Usage: ``python benchmarks/bench_device_bridge.py [--duration 2] [--runs 5] [--write-docs]``.
Prints the median wall time per simulated second and per tick, side by side, with the machine's
load (``--write-docs``: also into this benchmark's section of docs/benchmarks.md).
"""

from __future__ import annotations

import argparse
import os
import socket
import statistics
import time

import _report
import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from hapticnav.live import protocol as P
from hapticnav.live.device_bridge import DeviceBridge
from hapticnav.systems.master import Master
from hapticnav.systems.operator import Operator
from hapticnav.teleop.haptic import HapticDeviceParams, MasterParams
from hapticnav.teleop.operator_model import OperatorParams, OperatorSegment

MASTER = MasterParams()
RATE_HZ = MASTER.event_rate_hz


def _master(builder, *, device_input: bool):
    master = builder.AddSystem(
        Master(
            operator=OperatorParams(),
            device=HapticDeviceParams(),
            master=MASTER,
            device_input=device_input,
        )
    )
    v_v = builder.AddSystem(ConstantVectorSource(np.array([0.1, 0.0, 0.0])))
    builder.Connect(v_v.get_output_port(), master.GetInputPort("v_v"))
    return master


def scripted_pair(duration: float) -> float:
    builder = DiagramBuilder()
    segment = OperatorSegment(
        t_start_s=0.0, t_end_s=1e6, p_des_start_m=[0.04, 0, 0], p_des_end_m=[0.04, 0, 0]
    )
    op = builder.AddSystem(Operator(params=OperatorParams(segments=[segment])))
    master = _master(builder, device_input=False)
    for port in ("p_des", "hand_on", "haptic_on"):
        builder.Connect(op.GetOutputPort(port), master.GetInputPort(port))
    return _time(Simulator(builder.Build()), duration)


def bridge(duration: float, packets: int) -> tuple[float, int]:
    builder = DiagramBuilder()
    br = builder.AddSystem(DeviceBridge(rate_hz=RATE_HZ, port=0))
    master = _master(builder, device_input=True)
    builder.Connect(master.GetOutputPort("f_f_out"), br.GetInputPort("f_f"))
    builder.Connect(br.GetOutputPort("clutch_engaged"), master.GetInputPort("hand_on"))
    for port in ("p_m", "v_m", "haptic_on"):
        builder.Connect(br.GetOutputPort(port), master.GetInputPort(port))
    simulator = Simulator(builder.Build())
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    br._socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    for k in range(packets):
        client.sendto(P.pack_device(k + 1, k * 1e-3, [0.01, 0.0, 0.0], 1), br.address)
    try:
        wall = _time(simulator, duration)
        return wall, br.link.count("packets_ok")
    finally:
        br.close()
        client.close()


def _time(simulator: Simulator, duration: float) -> float:
    simulator.Initialize()
    start = time.perf_counter()
    simulator.AdvanceTo(duration)
    return time.perf_counter() - start


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=2.0)
    parser.add_argument("--runs", type=int, default=5)
    args, report = _report.parse(parser, __file__, argv)
    packets = int(args.duration * 1000)
    rows = {
        "operator + master": [],
        "device_bridge + master, no client": [],
        "device_bridge + master, 1 kHz client": [],
    }
    accepted = 0
    for _ in range(args.runs):  # interleaved, so the load drifts alike for all three
        rows["operator + master"].append(scripted_pair(args.duration))
        rows["device_bridge + master, no client"].append(bridge(args.duration, 0)[0])
        wall, accepted = bridge(args.duration, packets)
        rows["device_bridge + master, 1 kHz client"].append(wall)
    ticks = args.duration * RATE_HZ
    print(f"load average {os.getloadavg()[0]:.2f} (1 min)")
    table = report.table(
        [("configuration", 38), "wall s per sim s", ("us per tick", 12)],
        title=f"{args.runs} runs of {args.duration:g} s at {RATE_HZ:g} Hz, interleaved (medians)",
    )
    for name, walls in rows.items():
        w = statistics.median(walls)
        table.add(name, f"{w / args.duration:.3f}", f"{1e6 * w / ticks:.1f}")
    report.note(f"(client run: {accepted} of {packets} packets accepted and answered)")
    report.finish()


if __name__ == "__main__":
    main()
