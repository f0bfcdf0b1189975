"""The room and its obstacles as geometry (:mod:`~hapticnav.world.geometry`, no Drake): poses,
surface samples, true surface cubes, segment tests. The oracle map and the metrics build on it."""
