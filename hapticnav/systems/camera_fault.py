"""The ``camera_fault``: a black or a frozen image between the camera and its consumers."""

from __future__ import annotations

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageRgba8U

from hapticnav.health.faults import BLACK, FROZEN, camera_mode
from hapticnav.health.params import Fault


class CameraFault(LeafSystem):
    """The camera's image, or a black one (``camera_blackout``), or the last image seen before
    the fault (``camera_freeze``).

    .. pydrake_system::

        name: camera_fault
        input_ports:
        - color_image
        output_ports:
        - color_image

    The last image is kept in abstract state by an update at the camera's rate (outside a
    freeze); inside a freeze the output is that image, inside a blackout a black image of the
    camera's size. Added only when the scenario injects a camera fault.

    Args:
        faults: the scenario's faults (the camera ones act here).
        width_px, height_px: the camera's image size.
        rate_hz: the camera's rate.
    """

    def __init__(self, *, faults: list[Fault], width_px: int, height_px: int, rate_hz: float):
        super().__init__()
        self.set_name("camera_fault")
        self._faults = list(faults)
        self._black = ImageRgba8U(width_px, height_px)
        self._black.mutable_data[:, :, 3] = 255
        model = AbstractValue.Make(ImageRgba8U(width_px, height_px))
        self._image = self.DeclareAbstractInputPort("color_image", model)
        self._held = self.DeclareAbstractState(AbstractValue.Make(ImageRgba8U(0, 0)))
        self.DeclareAbstractOutputPort(
            "color_image", lambda: AbstractValue.Make(ImageRgba8U(0, 0)), self._calc
        )
        self.DeclarePeriodicUnrestrictedUpdateEvent(
            period_sec=1.0 / rate_hz, offset_sec=0.0, update=self._update
        )

    def _update(self, context, state):
        if camera_mode(self._faults, context.get_time()) != FROZEN:
            image = self._image.Eval(context)
            # set_value copies the image into the state (the camera's output is not aliased).
            state.get_mutable_abstract_state(self._held).set_value(image)

    def _calc(self, context, output):
        mode = camera_mode(self._faults, context.get_time())
        if mode == BLACK:
            output.set_value(self._black)
        elif mode == FROZEN:
            output.set_value(context.get_abstract_state(self._held).get_value())
        else:
            output.set_value(self._image.Eval(context))
