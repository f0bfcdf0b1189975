"""The ``browser_master``: the browser's hand on the simulated haptic device, as one block."""

from __future__ import annotations

from pydrake.geometry import Meshcat
from pydrake.systems.framework import Diagram, DiagramBuilder

from hapticnav.diagram.hand import ConnectHandToDevice
from hapticnav.live.hand_input import HandInputParams
from hapticnav.live.meshcat_operator import MeshcatOperator
from hapticnav.systems.haptic_device import HapticDevice
from hapticnav.teleop.haptic import HapticDeviceParams
from hapticnav.teleop.operator_model import OperatorParams

#: Output ports of the block: (exported name, inner system, inner port).
_OUTPUTS = [
    ("p_m", "haptic_device", "p_m"),
    ("v_m", "haptic_device", "v_m"),
    ("clutch_engaged", "haptic_device", "clutch_engaged"),
    ("haptic_on", "operator", "haptic_on"),
    ("f_h", "operator", "f_h"),
    ("p_des", "operator", "p_des"),
    ("period", "operator", "period"),
    ("watchdog_trips", "operator", "watchdog_trips"),
    ("kinetic_energy", "haptic_device", "kinetic_energy"),
    ("port_powers", "haptic_device", "port_powers"),
    ("dissipated_power", "haptic_device", "dissipated_power"),
]


def MakeBrowserMaster(
    *,
    meshcat: Meshcat,
    operator: OperatorParams | None = None,
    device: HapticDeviceParams | None = None,
    hand: HandInputParams | None = None,
) -> Diagram:
    """A person at the Meshcat page holding the simulated Omega.6-like handle: a
    :class:`~hapticnav.live.meshcat_operator.MeshcatOperator` (named ``operator``) wired to a
    :class:`~hapticnav.systems.haptic_device.HapticDevice` (``haptic_device``) exactly as the
    scripted pair is, in one Diagram that stands for both.

    .. pydrake_system::

        name: browser_master
        input_ports:
        - f_f
        output_ports:
        - p_m
        - v_m
        - clutch_engaged
        - haptic_on
        - f_h
        - p_des
        - period
        - watchdog_trips
        - kinetic_energy
        - port_powers
        - dissipated_power

    ``f_f`` is the device's feedback input (N); the outputs are the device's (handle state,
    clutch, energy) and the operator's (``haptic_on``, the hand's force ``f_h``, the page's
    target ``p_des``, the ``period`` number and the page's ``watchdog_trips``); see the two
    blocks for their meaning.

    Args:
        meshcat: the page's ``Meshcat`` (the controls are added to it).
        operator: the hand impedance and its rate (scenario ``operator``; no schedule used).
        device: the simulated device (scenario ``haptic_device``).
        hand: the controls; ``range_m`` defaults to the device's workspace radius.
    """
    device = device if device is not None else HapticDeviceParams()
    if hand is None:
        hand = HandInputParams(range_m=device.workspace_radius_m)
    builder = DiagramBuilder()
    op = builder.AddSystem(MeshcatOperator(meshcat=meshcat, operator=operator, params=hand))
    dev = builder.AddSystem(HapticDevice(params=device))
    ConnectHandToDevice(builder, op, dev)
    builder.ExportInput(dev.GetInputPort("f_f"), "f_f")
    systems = {"operator": op, "haptic_device": dev}
    for name, system, port in _OUTPUTS:
        builder.ExportOutput(systems[system].GetOutputPort(port), name)
    diagram = builder.Build()
    diagram.set_name("browser_master")
    return diagram
