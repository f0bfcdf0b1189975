"""Monocular perception algorithms of hapticnav (numpy + OpenCV, no Drake).

Paper sections "Camera Model", "Obstacle Localization", "3-D Occupancy Map" and "Image-Target
Localization" (Carloni et al., IEEE RAM 2013). Usable on real images with real poses:
``PerceptionPipeline(intrinsics, params, target_image).process(time_s, gray, X_WC)`` per frame,
or the pieces on their own.
"""

from hapticnav.perception.camera_model import (
    CameraIntrinsics,
    invert_pose,
    look_at,
    pixel_rays_W,
    relative_pose,
)
from hapticnav.perception.groundtruth import (
    map_precision_recall,
    surface_cubes,
    surface_points_box,
    surface_points_cylinder,
)
from hapticnav.perception.keyframes import Keyframe, KeyframeBuffer, detect_corners
from hapticnav.perception.matching import (
    MatchDiagnostics,
    MatchParams,
    MatchResult,
    essential_from_poses,
    match_keyframes,
    sampson_distance_px,
)
from hapticnav.perception.occupancy import CubeState, OccupancyMap, OccupancyParams
from hapticnav.perception.params import CornerParams, KeyframeParams, PerceptionParams
from hapticnav.perception.pipeline import FrameDiagnostics, PerceptionPipeline
from hapticnav.perception.target_detector import TargetDetection, TargetDetector, TargetParams
from hapticnav.perception.target_localizer import LocalizerParams, TargetLocalizer
from hapticnav.perception.triangulation import (
    Triangulation,
    TriangulationFilter,
    expected_error_m,
    filter_points,
    triangulate_rays,
)
from hapticnav.perception.two_view import TwoViewResult, match_and_triangulate

__all__ = [
    "CameraIntrinsics",
    "CornerParams",
    "CubeState",
    "FrameDiagnostics",
    "Keyframe",
    "KeyframeBuffer",
    "KeyframeParams",
    "LocalizerParams",
    "MatchDiagnostics",
    "MatchParams",
    "MatchResult",
    "OccupancyMap",
    "OccupancyParams",
    "PerceptionParams",
    "PerceptionPipeline",
    "TargetDetection",
    "TargetDetector",
    "TargetLocalizer",
    "TargetParams",
    "Triangulation",
    "TriangulationFilter",
    "TwoViewResult",
    "detect_corners",
    "essential_from_poses",
    "expected_error_m",
    "filter_points",
    "invert_pose",
    "look_at",
    "map_precision_recall",
    "match_and_triangulate",
    "match_keyframes",
    "pixel_rays_W",
    "relative_pose",
    "sampson_distance_px",
    "surface_cubes",
    "surface_points_box",
    "surface_points_cylinder",
    "triangulate_rays",
]
