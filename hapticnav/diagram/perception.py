"""The camera and the ``perception`` block in a diagram: the wiring helper.

:func:`AddCameraAndPerception` adds the ``camera`` and ``perception`` subsystems of a
scenario to a builder (``map_source: perception``); the builder connects the perception's
``vehicle_state`` input and its ``map`` output. The run's perception figures are
:mod:`hapticnav.analysis.perception`.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from hapticnav.common.errors import ConfigError
from hapticnav.diagram.health import CameraImagePort
from hapticnav.perception.camera_model import RENDER_DELAY_MARGIN_S, CameraIntrinsics
from hapticnav.perception.target_detector import (
    MIN_TARGET_KEYPOINTS,
    TargetDetector,
    TargetTextureError,
)
from hapticnav.systems.camera import AddVehicleCamera
from hapticnav.systems.perception import Perception


@dataclass
class PerceptionHandles:
    """What the builder and a run need of the camera + perception pair."""

    camera: object  # the ``camera`` Diagram (output ``color_image``)
    perception: object  # the ``perception`` LeafSystem
    intrinsics: CameraIntrinsics
    X_BC: np.ndarray  # 4x4 pose of the camera frame in the body frame


def target_gray_image(scenario) -> np.ndarray | None:
    """The scenario's target image as uint8 gray, as it appears on its plate, or None if the
    file is absent.

    The image is drawn stretched over the plate (``target.size_m``), so the detector's template
    is resampled to the plate's aspect (same pixels per metre across and down; the larger
    side keeps its pixels): a 4:3 photograph on a square plate looks square in every camera
    image, and descriptors of the unstretched photograph match it poorly.

    Given to the perception block even when the room has no target (``target.enabled``
    false): the detector then has something to search for and must report none.

    Raises:
        ConfigError: ``target.image`` has too little texture for the detector (fewer than
            ``MIN_TARGET_KEYPOINTS`` keypoints), named here rather than by the perception at
            its first frame.
    """
    path = scenario.path(scenario.target.image)
    if not path.is_file():
        if scenario.target.enabled:
            raise ValueError(f"target.image: got {scenario.target.image!r}; not a file ({path})")
        return None
    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise ValueError(f"target.image: {path} is not an image OpenCV can read")
    width_m, height_m = (float(v) for v in scenario.target.size_m)
    height_px, width_px = image.shape
    aspect = (width_m / height_m) / (width_px / height_px)
    if abs(aspect - 1.0) > 0.01:
        if aspect > 1.0:
            size = (round(width_px * aspect), height_px)
        else:
            size = (width_px, round(height_px / aspect))
        image = cv2.resize(image, size, interpolation=cv2.INTER_LINEAR)
    try:  # here, not at the first frame in the perception's worker
        TargetDetector(image, scenario.perception.target)
    except TargetTextureError as e:
        raise ConfigError(
            f"target.image: got {scenario.target.image!r}; allowed: a picture in which the "
            f"target detector (perception.target) finds at least {MIN_TARGET_KEYPOINTS} "
            f"keypoints ({e})"
        ) from None
    return image


def AddCameraAndPerception(builder, scenario, quad) -> PerceptionHandles:
    """Adds ``camera`` (colour only, at ``scenario.camera``) on the vehicle at its
    ``camera_optical`` frame and ``perception`` fed by its images.

    Connected here: scene graph -> camera -> perception ``color_image``. Left to the caller:
    the perception's ``vehicle_state`` input (the pose paired with each image) and its
    outputs.
    """
    camera, intrinsics, X_BC = AddVehicleCamera(builder, quad, scenario.camera)
    perception = builder.AddSystem(
        Perception(
            intrinsics=intrinsics,
            X_BC=X_BC,
            params=scenario.perception,
            rate_hz=scenario.camera.rate_hz,
            target_image=target_gray_image(scenario),
            target_size_m=scenario.target.size_m,
            room_size_m=scenario.room.size_m,
            # The image of t_k is there from t_k + render_delay_s on (0: at once).
            processing_delay_s=scenario.camera.render_delay_s + RENDER_DELAY_MARGIN_S,
            # > 0: in a worker process, published this much later.
            publish_delay_s=scenario.camera.perception_delay_s,
        )
    )
    perception.set_name("perception")
    image = CameraImagePort(builder, scenario, camera)  # through camera_fault if injected
    builder.Connect(image, perception.GetInputPort("color_image"))
    return PerceptionHandles(
        camera=camera, perception=perception, intrinsics=intrinsics, X_BC=X_BC.GetAsMatrix4()
    )
