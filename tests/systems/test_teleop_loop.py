"""End to end: operator -> master (hand, device, law) -> channel -> virtual slave (+ tank) ->
channel -> master, with a stand-in vehicle that tracks the virtual slave and yields the coupling
force F_c.

``build_teleop_loop`` is also used by ``benchmarks/bench_teleop.py``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantValueSource, LogVectorOutput

from hapticnav.systems.channel import Channel
from hapticnav.systems.master import Master
from hapticnav.systems.operator import Operator
from hapticnav.systems.passivity import PassivitySupervisor
from hapticnav.systems.virtual_slave import VirtualSlave
from hapticnav.systems.vision_force import VisionForce
from hapticnav.teleop.channel import ChannelParams
from hapticnav.teleop.forcefield import VisionForceParams
from hapticnav.teleop.haptic import HapticDeviceParams, MasterParams
from hapticnav.teleop.operator_model import OperatorParams, segments_from_waypoints
from hapticnav.teleop.tank import PassivityParams
from hapticnav.teleop.virtual_slave import VirtualSlaveParams


class StandInVehicle(LeafSystem):
    """A vehicle that tracks the virtual slave as a critically damped second-order system::

        a_r = w^2 (x_v - x_r) + 2 w (v_v - v_r)       (semi-implicit Euler at rate_hz)
        F_c = K_c (x_r - x_v) + B_c (v_r - v_v),   coupling_dissipation = max(B_c, 0) |v_r - v_v|^2

    A negative ``B_c`` makes the coupling an active element (negative damping).
    """

    def __init__(self, *, wn=4.0, K_c=5.0, B_c=2.0, rate_hz=500.0):
        super().__init__()
        self.set_name("vehicle")
        self._x_v = self.DeclareVectorInputPort("x_v", 3)
        self._v_v = self.DeclareVectorInputPort("v_v", 3)
        self._xr = self.DeclareDiscreteState(3)
        self._vr = self.DeclareDiscreteState(3)
        self._F = self.DeclareDiscreteState(3)
        self._Dc = self.DeclareDiscreteState(1)
        self.DeclareStateOutputPort("x_r", self._xr)
        self.DeclareStateOutputPort("v_r", self._vr)
        self.DeclareStateOutputPort("F_c", self._F)
        self.DeclareStateOutputPort("coupling_dissipation", self._Dc)
        self.DeclarePeriodicDiscreteUpdateEvent(1.0 / rate_hz, 0.0, self._update)
        self._wn, self._K, self._B, self._h = wn, K_c, B_c, 1.0 / rate_hz

    def _update(self, context, ds):
        x_v, v_v = self._x_v.Eval(context), self._v_v.Eval(context)
        x = context.get_discrete_state(self._xr).get_value()
        v = context.get_discrete_state(self._vr).get_value()
        w = self._wn
        v_next = v + self._h * (w * w * (x_v - x) + 2.0 * w * (v_v - v))
        x_next = x + self._h * v_next
        dv = v_next - v_v
        ds.get_mutable_vector(self._xr).set_value(x_next)
        ds.get_mutable_vector(self._vr).set_value(v_next)
        ds.get_mutable_vector(self._F).set_value(self._K * (x_next - x_v) + self._B * dv)
        ds.get_mutable_vector(self._Dc)[0] = max(self._B, 0.0) * float(dv @ dv)


@dataclass
class LoopParams:
    operator: OperatorParams = field(default_factory=OperatorParams)
    haptic_device: HapticDeviceParams = field(default_factory=HapticDeviceParams)
    master: MasterParams = field(default_factory=MasterParams)
    channel: ChannelParams = field(default_factory=ChannelParams)
    virtual_slave: VirtualSlaveParams = field(default_factory=VirtualSlaveParams)
    passivity: PassivityParams = field(default_factory=PassivityParams)
    vehicle_wn: float = 4.0
    K_c: float = 5.0
    B_c: float = 2.0
    connect_coupling_dissipation: bool = False


def build_teleop_loop(params: LoopParams, *, log_period: float = 1e-3, occupancy_map=None):
    """Returns ``(diagram, systems, logs)``; the logs are VectorLogSinks by signal name.

    With ``occupancy_map`` (an OccupancyMap), a ``vision_force`` block at the stand-in vehicle's
    position feeds ``F_V`` to the slave and the supervisor.
    """
    b = DiagramBuilder()
    op = b.AddSystem(Operator(params=params.operator))
    master = b.AddSystem(
        Master(operator=params.operator, device=params.haptic_device, master=params.master)
    )
    channel = b.AddSystem(Channel(params=params.channel))
    slave = b.AddSystem(VirtualSlave(params=params.virtual_slave))
    tank = b.AddSystem(
        PassivitySupervisor(params=params.passivity, slave_params=params.virtual_slave)
    )
    vehicle = b.AddSystem(StandInVehicle(wn=params.vehicle_wn, K_c=params.K_c, B_c=params.B_c))
    c = b.Connect
    for port in ("p_des", "hand_on", "haptic_on"):
        c(op.GetOutputPort(port), master.GetInputPort(port))
    c(master.GetOutputPort("v_star"), channel.GetInputPort("v_star_in"))
    c(master.GetOutputPort("energy_packet"), channel.GetInputPort("energy_packet_in"))
    c(channel.GetOutputPort("v_star_out"), slave.GetInputPort("v_star"))
    c(channel.GetOutputPort("v_star_out"), tank.GetInputPort("v_star"))
    c(channel.GetOutputPort("energy_packet_out"), tank.GetInputPort("energy_packet"))
    c(slave.GetOutputPort("v_v"), channel.GetInputPort("v_v_in"))
    c(slave.GetOutputPort("v_v"), tank.GetInputPort("v_v"))
    c(channel.GetOutputPort("v_v_out"), master.GetInputPort("v_v"))
    c(tank.GetOutputPort("scaling"), slave.GetInputPort("scaling"))
    c(vehicle.GetOutputPort("F_c"), slave.GetInputPort("F_c"))
    c(vehicle.GetOutputPort("F_c"), tank.GetInputPort("F_c"))
    if params.connect_coupling_dissipation:
        c(
            vehicle.GetOutputPort("coupling_dissipation"),
            tank.GetInputPort("coupling_dissipation"),
        )
    c(slave.GetOutputPort("x_v"), vehicle.GetInputPort("x_v"))
    c(slave.GetOutputPort("v_v"), vehicle.GetInputPort("v_v"))
    vision = None
    if occupancy_map is not None:
        vision = b.AddSystem(VisionForce(params=VisionForceParams()))
        source = b.AddSystem(ConstantValueSource(AbstractValue.Make(occupancy_map)))
        c(source.get_output_port(), vision.GetInputPort("map"))
        c(vehicle.GetOutputPort("x_r"), vision.GetInputPort("p_WR"))
        c(vision.GetOutputPort("F_V"), slave.GetInputPort("F_V"))
        c(vision.GetOutputPort("F_V"), tank.GetInputPort("F_V"))
    systems = dict(
        operator=op, master=master, channel=channel,
        virtual_slave=slave, passivity_supervisor=tank, vehicle=vehicle, vision_force=vision,
    )  # fmt: skip
    logs = {}
    if log_period:
        for name, port in [
            ("p_m", master.GetOutputPort("p_m")),
            ("v_star", master.GetOutputPort("v_star")),
            ("f_f", master.GetOutputPort("f_f")),
            ("energy_sent", master.GetOutputPort("energy_packet")),
            ("energy_delivered", channel.GetOutputPort("energy_packet_out")),
            ("energy_in_transit", channel.GetOutputPort("energy_in_transit")),
            ("x_v", slave.GetOutputPort("x_v")),
            ("v_v", slave.GetOutputPort("v_v")),
            ("ke_v", slave.GetOutputPort("kinetic_energy")),
            ("slave_powers", slave.GetOutputPort("port_powers")),
            ("T", tank.GetOutputPort("tank_energy")),
            ("scaling", tank.GetOutputPort("scaling")),
            ("tank_powers", tank.GetOutputPort("port_powers")),
            ("dissipated", tank.GetOutputPort("dissipated_power")),
            ("received", tank.GetOutputPort("received_power")),
            ("injected", tank.GetOutputPort("injected_power")),
            ("spilled", tank.GetOutputPort("spilled_power")),
            ("x_r", vehicle.GetOutputPort("x_r")),
            ("F_c", vehicle.GetOutputPort("F_c")),
        ]:
            logs[name] = LogVectorOutput(port, b, publish_period=log_period)
    diagram = b.Build()
    return diagram, systems, logs


def run_loop(params: LoopParams, duration: float, log_period: float = 1e-3):
    diagram, systems, logs = build_teleop_loop(params, log_period=log_period)
    simulator = Simulator(diagram)
    simulator.AdvanceTo(duration)
    root = simulator.get_context()
    data = {name: log.FindLog(root).data() for name, log in logs.items()}
    data["t"] = logs["T"].FindLog(root).sample_times()
    return data


def hold(offset, t_on=0.1, t_end=100.0, ramp=0.3):
    """Operator schedule: ramp the hand to ``offset`` and hold it."""
    return OperatorParams(
        segments=segments_from_waypoints(
            [(0.0, [0, 0, 0]), (t_on, [0, 0, 0]), (t_on + ramp, offset), (t_end, offset)]
        )
    )


def test_constant_offset_converges_to_alpha_p_m():
    p = LoopParams(operator=hold([0.04, -0.02, 0.01]))
    d = run_loop(p, 4.0)
    alpha = p.master.alpha
    p_m = d["p_m"][:, -1]
    v_v = d["v_v"][:, -1]
    # The hand holds the offset: the handle settles there, the slave at alpha p_m (2 %).
    np.testing.assert_allclose(p_m, [0.04, -0.02, 0.01], atol=2e-4)
    assert np.linalg.norm(v_v - alpha * p_m) <= 0.02 * np.linalg.norm(alpha * p_m)
    np.testing.assert_allclose(d["v_star"][:, -1], alpha * p_m, rtol=1e-6)
    # Force feedback opposes the deviation: while the slave lags (|v_v| < |v*|), f_f points
    # against p_m (back to the centre).
    early = (d["t"] > 0.2) & (d["t"] < 0.6)
    f_along = np.einsum("ij,ij->j", d["f_f"][:, early], d["p_m"][:, early])
    assert np.all(f_along < 0.0)
    # The tank never went below its floor and the ledger closes.
    assert d["T"].min() >= p.passivity.min_energy_J
    _check_tank_ledger(d, p)


def _check_tank_ledger(d, p):
    h = 1.0 / p.passivity.rate_hz
    T = d["T"][0]
    net = d["dissipated"][0] + d["received"][0] - d["injected"][0] - d["spilled"][0]
    # Sample k holds T_k and the step [k-1, k]'s powers.
    np.testing.assert_allclose(np.diff(T), h * net[1:], rtol=0, atol=1e-12)
    total = T[-1] - T[0]
    assert abs(total - h * net[1:].sum()) <= 1e-9 * max(abs(total), T[0])
    # Slave + tank: KE + T <= KE(0) + T(0) + received (+ coupling damper, if credited).
    ke = d["ke_v"][0]
    storage = ke + T
    supplied = ke[0] + T[0] + h * np.cumsum(np.r_[0.0, d["received"][0][1:]])
    assert np.all(storage <= supplied + 1e-9)


@pytest.mark.parametrize("delay", [0.0, 0.1, 0.2, 0.5])
def test_delay_energy_bounded(delay):
    """Seeded random hand motions over a delayed channel: the slave + tank stays passive."""
    rng = np.random.default_rng(3)
    waypoints = [(0.0, [0, 0, 0])]
    t = 0.2
    for _ in range(6):
        t += 0.5
        waypoints.append((t, list(rng.uniform(-0.06, 0.06, 3))))
    p = LoopParams(
        operator=OperatorParams(segments=segments_from_waypoints(waypoints)),
        channel=ChannelParams(delay_s=delay),
    )
    d = run_loop(p, t + 0.5)
    assert d["T"].min() >= p.passivity.min_energy_J
    _check_tank_ledger(d, p)
    assert np.all(np.isfinite(d["v_v"]))
    # Bounded: the slave's energy never exceeds the initial tank plus what the master sent.
    assert d["ke_v"].max() <= p.passivity.initial_energy_J + d["energy_sent"].max() + 1e-9


def test_active_coupling_is_tamed_by_the_tank():
    """Negative coupling damping pumps energy into the slave; the tank pays and runs dry."""
    p = LoopParams(operator=hold([0.03, 0.0, 0.0]), B_c=-10.0)
    d = run_loop(p, 4.0)
    assert d["T"].min() >= p.passivity.min_energy_J
    _check_tank_ledger(d, p)
    bound = p.passivity.initial_energy_J + d["energy_sent"].max()
    assert d["ke_v"].max() <= bound + 1e-9
    assert d["scaling"][1].min() < 1.0  # the coupling was scaled
    # Without the supervisor the same loop diverges.
    off = LoopParams(
        operator=hold([0.03, 0.0, 0.0]),
        B_c=-10.0,
        passivity=PassivityParams(enabled=False),
    )
    d_off = run_loop(off, 4.0)
    assert d_off["ke_v"].max() > 10.0 * bound
