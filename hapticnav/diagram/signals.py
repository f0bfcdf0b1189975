"""The record of a logged signal, shared by the builder and every wiring helper."""

from __future__ import annotations

from dataclasses import dataclass

from pydrake.systems.framework import OutputPort
from pydrake.systems.primitives import VectorLogSink

from hapticnav.common.labels import (  # the state's labels, re-exported for the wiring
    ANGULAR_VELOCITY,
    QUATERNION,
    STATE_LABELS,
    VELOCITY,
    XYZ,
)

__all__ = [
    "ANGULAR_VELOCITY",
    "ESTIMATE_LOG",
    "QUATERNION",
    "STATE_LABELS",
    "TRUTH_LOG",
    "VELOCITY",
    "VO_DIAGNOSTICS_LOG",
    "XYZ",
    "Signal",
]

#: The log of the plant's state and of the estimate (names of ``logs.npz``).
TRUTH_LOG = "plant.vehicle_state"
ESTIMATE_LOG = "odometry.vehicle_state_estimate"
VO_DIAGNOSTICS_LOG = "visual_odometry.diagnostics"


@dataclass
class Signal:
    """A logged signal: ``name`` is ``subsystem.port``; one column label per element."""

    name: str
    port: OutputPort
    labels: list[str]
    unit: str
    logger: VectorLogSink | None = None
