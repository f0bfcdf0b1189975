"""The record of a logged signal, shared by the builder and every wiring helper."""

from __future__ import annotations

from dataclasses import dataclass

from pydrake.systems.framework import OutputPort
from pydrake.systems.primitives import VectorLogSink

#: The labels of the state's position, attitude quaternion, angular and linear velocity.
XYZ = ["x", "y", "z"]
QUATERNION = ["qw", "qx", "qy", "qz"]
ANGULAR_VELOCITY = ["wx", "wy", "wz"]
VELOCITY = ["vx", "vy", "vz"]
#: Column labels of the vehicle's 13-vector state (the MultibodyPlant's free-body state:
#: quaternion, position, angular velocity, velocity).
STATE_LABELS = [*QUATERNION, *XYZ, *ANGULAR_VELOCITY, *VELOCITY]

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
