"""examples/device_client.py, a client that knows only the wire format, against the bridge."""

import ast
import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from hapticnav.live import protocol as P
from hapticnav.live.device_bridge import DeviceBridge

CLIENT = Path(__file__).resolve().parents[2] / "examples" / "device_client.py"


def test_the_client_imports_nothing_of_hapticnav():
    tree = ast.parse(CLIENT.read_text())
    modules = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            modules |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            modules.add(node.module.split(".")[0])
    assert "hapticnav" not in modules
    assert modules <= set(sys.stdlib_module_names) | {"__future__"}


def test_the_scripted_client_flies_feels_the_force_and_sees_the_end(tmp_path):
    builder = DiagramBuilder()
    bridge = builder.AddSystem(DeviceBridge(rate_hz=2500.0, port=0))
    force = np.array([0.0, 0.0, -1.0])  # a steady push down on the handle
    source = builder.AddSystem(ConstantVectorSource(force))
    builder.Connect(source.get_output_port(), bridge.GetInputPort("f_f"))
    simulator = Simulator(builder.Build())
    simulator.set_target_realtime_rate(1.0)
    simulator.Initialize()
    log = tmp_path / "replies.csv"
    client = subprocess.Popen(
        [sys.executable, str(CLIENT), "--port", str(bridge.address[1]), "--duration", "20"]
        + ["--log", str(log), "--print-rate", "2"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        context = bridge.GetMyContextFromRoot(simulator.get_context())
        # Bounded wait for the client's first packet (its interpreter starts first).
        while simulator.get_context().get_time() < 10.0:
            simulator.AdvanceTo(simulator.get_context().get_time() + 0.05)
            if bridge.link.count("packets_ok") > 0:
                break
        assert bridge.link.count("packets_ok") > 0, "no packet from the client"
        # The script's take-off: hand on from 0.5 s, handle target 3 cm up.
        simulator.AdvanceTo(simulator.get_context().get_time() + 2.0)
        p_m = bridge.GetOutputPort("p_m").Eval(context).copy()
        clutch = bridge.GetOutputPort("clutch").Eval(context)[0]
    finally:
        bridge.close()  # sends the run-ended flag
        out, _ = client.communicate(timeout=10)
    assert client.returncode == 0, out
    assert clutch == 1.0
    # The hand's spring (200 N/m) against the 1 N push holds the handle 5 mm below 3 cm.
    assert 0.02 < p_m[2] < 0.03 and abs(p_m[0]) < 1e-3 and abs(p_m[1]) < 1e-3
    assert "the simulation ended the run" in out and "round trip median" in out
    status = dict(zip(P.LINK_STATUS_LABELS, bridge.link.status, strict=True))
    refused = [k for k in P.LINK_STATUS_LABELS[1:7] if status[k] > 0]
    assert not refused, status
    rows = list(csv.DictReader(log.open()))
    assert rows, out
    haptic = [r for r in rows if int(r["flags"]) & P.FLAG_HAPTIC_ON]
    assert haptic and all(float(r["fz"]) == -1.0 for r in haptic)
    assert int(rows[-1]["flags"]) & P.FLAG_RUN_ENDED
    sequences = [int(r["sequence"]) for r in rows]
    assert sequences == sorted(sequences)
