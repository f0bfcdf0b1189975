"""The ``live_panel``: the numbers a person flying the vehicle watches, on the Meshcat page."""

from __future__ import annotations

import math

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.framework import LeafSystem

from hapticnav.live.protocol import LINK_STATUS_LABELS

_AGE = LINK_STATUS_LABELS.index("age_s")

#: Labels of the read-only displays (Meshcat sliders set by the simulation).
FORCE_DISPLAY = "|f_f| [N]"
TANK_DISPLAY = "tank [J]"
PERIOD_DISPLAY = "period (odd: on)"
LINK_DISPLAY = "device age [s]"


class LivePanel(LeafSystem):
    """Shows the feedback force's magnitude, the tank energy, the current period and (with a
    device) the age of the last device packet as read-only sliders in the Meshcat controls.
    (Drake's Meshcat has no text element; a slider set by the simulation is the display it
    has. Dragging one changes nothing: it is overwritten at the next refresh.) The force
    itself is drawn as an arrow by :class:`~hapticnav.viz.meshcat_scene.MeshcatScene`.

    .. pydrake_system::

        name: live_panel
        input_ports:
        - f_f
        - tank_energy (optional)
        - period (optional)
        - link_status (optional)

    - ``f_f`` (3): the feedback force, N.
    - ``tank_energy`` (1, optional): the passivity tank, J; unconnected = not shown.
    - ``period`` (1, optional): the live operator's period number; unconnected = not shown.
    - ``link_status`` (optional): the device bridge's ``link_status``; its ``age_s`` (time
      since the last accepted device packet) is shown; unconnected = not shown.

    Args:
        meshcat: the ``Meshcat`` to show in.
        max_force_N: top of the force display, N.
        max_tank_energy_J: top of the tank display, J.
        rate_hz: refresh rate, Hz.
    """

    def __init__(
        self,
        *,
        meshcat: Meshcat,
        max_force_N: float = 12.0,
        max_tank_energy_J: float = 10.0,
        rate_hz: float = 10.0,
    ):
        super().__init__()
        self.set_name("live_panel")
        for name, value in (
            ("max_force_N", max_force_N),
            ("max_tank_energy_J", max_tank_energy_J),
            ("rate_hz", rate_hz),
        ):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"live_panel {name}: got {value!r}; allowed: a number > 0")
        self._meshcat = meshcat
        self._ranges = {
            FORCE_DISPLAY: (0.0, float(max_force_N), 0.01),
            TANK_DISPLAY: (0.0, float(max_tank_energy_J), 0.001),
            PERIOD_DISPLAY: (0.0, 99.0, 1.0),
            LINK_DISPLAY: (0.0, 10.0, 0.001),
        }
        self._f_f = self.DeclareVectorInputPort("f_f", 3)
        self._tank = self.DeclareVectorInputPort("tank_energy", 1)
        self._period = self.DeclareVectorInputPort("period", 1)
        self._link = self.DeclareVectorInputPort("link_status", len(LINK_STATUS_LABELS))
        self._added: set[str] = set()
        self.DeclarePeriodicPublishEvent(
            period_sec=1.0 / rate_hz, offset_sec=0.0, publish=self._publish
        )
        self.DeclareInitializationPublishEvent(self._publish)

    def _show(self, name: str, value: float) -> None:
        m = self._meshcat
        if name not in self._added:
            if name in m.GetSliderNames():
                m.DeleteSlider(name)
            low, high, step = self._ranges[name]
            m.AddSlider(name, low, high, step, low)
            self._added.add(name)
        if math.isfinite(value):
            m.SetSliderValue(name, value)

    def _publish(self, context):
        f = self._f_f.Eval(context)
        self._show(FORCE_DISPLAY, float(np.sqrt(f @ f)))
        if self._tank.HasValue(context):
            self._show(TANK_DISPLAY, float(self._tank.Eval(context)[0]))
        if self._period.HasValue(context):
            self._show(PERIOD_DISPLAY, float(self._period.Eval(context)[0]))
        if self._link.HasValue(context):
            self._show(LINK_DISPLAY, float(self._link.Eval(context)[_AGE]))
