"""The colour of each occupancy-cube state in the Meshcat scene (no Drake import).

Saturated hues that nothing else in the room's illustration carries (the box obstacle is orange,
hue ~25 deg; the cylinder blue, ~205 deg; walls, floor and target plate grey), so a cube's state
can be read off a screenshot, and the same hues as the Fig. 6 map plot (red obstacles, green
target):

============  ======================  ========  ===============================================
state         RGBA                    hue, deg  drawn as
============  ======================  ========  ===============================================
OCCUPIED      (1.00, 0.75, 0.00, 0.7) 45        points of 0.6 x the cube edge (candidates)
OBSTACLE      (0.90, 0.05, 0.05, 1.0) 0         points of one cube edge
IGNORED       (0.60, 0.60, 0.70, 0.4) 240       points of 0.4 x the cube edge (grey-blue)
TARGET        (0.05, 0.85, 0.05, 1.0) 120       points of 3 x the cube edge (one cube: made
                                                visible from across the room)
============  ======================  ========  ===============================================

FREE cubes are not stored and not drawn. The browser renders a point cloud's colour through its
own colour pipeline (tone mapping: the TARGET green comes out about (97, 173, 63) on screen), so
a screenshot test compares with the colours of a reference page drawn the same way
(``tests/viz/test_run_artifacts.py``), not with these numbers.
"""

from hapticnav.perception.occupancy import CubeState

#: RGBA in [0, 1] of each drawn cube state.
CUBE_STATE_RGBA: dict[CubeState, tuple[float, float, float, float]] = {
    CubeState.OCCUPIED: (1.00, 0.75, 0.00, 0.7),
    CubeState.OBSTACLE: (0.90, 0.05, 0.05, 1.0),
    CubeState.IGNORED: (0.60, 0.60, 0.70, 0.4),
    CubeState.TARGET: (0.05, 0.85, 0.05, 1.0),
}

#: Point size of each drawn state, in cube edges.
CUBE_STATE_POINT_SCALE: dict[CubeState, float] = {
    CubeState.OCCUPIED: 0.6,
    CubeState.OBSTACLE: 1.0,
    CubeState.IGNORED: 0.4,
    CubeState.TARGET: 3.0,
}

#: RGBA of the other scene elements.
# The virtual slave: a translucent vehicle-sized box and its trajectory, pink (not the red of
# OBSTACLE cubes).
GHOST_RGBA = (0.95, 0.40, 0.85, 0.35)
VEHICLE_TRAIL_RGBA = (0.10, 0.30, 0.95, 1.0)  # the flown trajectory (blue, as in the plots)
SLAVE_TRAIL_RGBA = (0.95, 0.40, 0.85, 1.0)
FRUSTUM_RGBA = (0.95, 0.85, 0.10, 1.0)  # the camera's field of view (yellow lines)
TARGET_ESTIMATE_RGBA = (0.0, 0.55, 0.0, 0.6)  # the perception's target estimate (sphere)
#: Force arrows: the total vision force, its repulsive and attractive terms, the feedback
#: force felt at the master (as in the Figs. 10-12 plots: purple, green, blue).
FORCE_RGBA = {
    "F_V": (0.15, 0.15, 0.15, 1.0),
    "F_repulsive": (0.60, 0.20, 0.80, 1.0),
    "F_attractive": (0.20, 0.75, 0.30, 1.0),
    "f_f": (0.10, 0.45, 0.90, 1.0),
}
