"""The hand on the haptic device: one wiring for every operator block (scripted, browser)."""

from __future__ import annotations

from pydrake.systems.framework import DiagramBuilder, LeafSystem, OutputPort


def ConnectHandToDevice(
    builder: DiagramBuilder,
    operator: LeafSystem,
    device: LeafSystem,
    *,
    f_h: OutputPort | None = None,
    clutch: OutputPort | None = None,
) -> None:
    """Connects an operator block (the hand: outputs ``f_h``, ``haptic_on``, ``clutch``;
    inputs ``p_m``, ``v_m``) and a haptic device (the converse) both ways. The device's
    ``f_f`` input (the displayed feedback) is left to the caller.

    Args:
        f_h: the port that drives the device's ``f_h`` instead of the operator's own (e.g.
            through a fault block); default the operator's ``f_h``.
        clutch: likewise for the device's ``clutch``.
    """
    c = builder.Connect
    c(device.GetOutputPort("p_m"), operator.GetInputPort("p_m"))
    c(device.GetOutputPort("v_m"), operator.GetInputPort("v_m"))
    c(f_h or operator.GetOutputPort("f_h"), device.GetInputPort("f_h"))
    c(operator.GetOutputPort("haptic_on"), device.GetInputPort("haptic_on"))
    c(clutch or operator.GetOutputPort("clutch"), device.GetInputPort("clutch"))
