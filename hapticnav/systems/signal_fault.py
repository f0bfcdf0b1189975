"""A fault on a vector signal: ``pose_fault``, ``imu_fault``, ``operator_fault``."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from hapticnav.health.faults import SignalEffect


class SignalFault(LeafSystem):
    """Passes a vector signal through, changed inside the fault's spans.

    .. pydrake_system::

        name: signal_fault
        input_ports:
        - u
        output_ports:
        - y

    ``y = gain * u + offset`` inside a span of ``effect`` (:class:`~hapticnav.health.faults.
    SignalEffect`), ``y = u`` outside: a block placed in the signal's path, so the fault is
    what the consumer reads, not a flag. Stateless (the output is computed from ``u`` and the
    time); added to a diagram only when the scenario injects such a fault.

    Args:
        effect: the spans.
        name: the subsystem's name.
    """

    def __init__(self, *, effect: SignalEffect, name: str):
        super().__init__()
        self.set_name(name)
        self._effect = effect
        self._u = self.DeclareVectorInputPort("u", effect.size)
        self.DeclareVectorOutputPort("y", effect.size, self._calc)

    def _calc(self, context, output):
        u = self._u.Eval(context)
        output.SetFromVector(np.asarray(self._effect.apply(context.get_time(), u)))
