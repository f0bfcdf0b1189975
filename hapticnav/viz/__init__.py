"""Visualisation of a run: the Meshcat scene and its recording, and the Fig. 8 force-field plot.

- :mod:`~hapticnav.viz.params`: the scenario's ``viewer`` section (:class:`ViewerParams`).
- :mod:`~hapticnav.viz.colors`: the documented colour of each occupancy-cube state.
- :mod:`~hapticnav.viz.geometry`: pure numpy helpers (camera frustum, arrow poses).
- :mod:`~hapticnav.viz.meshcat_scene`: the ``meshcat_scene`` LeafSystem and
  :func:`~hapticnav.viz.meshcat_scene.AddMeshcatScene` (Drake).
- :mod:`~hapticnav.viz.recording`: record a run and save ``meshcat.html`` (Drake).
- :mod:`~hapticnav.plots.forcefield`: ``forcefield.png``, the paper's Fig. 8 (no Drake).
- :mod:`~hapticnav.viz.browser`: headless Chromium screenshots of a saved page (no Drake).

This package's ``__init__`` imports nothing, so the scenario can import the parameters without
loading Drake or matplotlib.
"""
