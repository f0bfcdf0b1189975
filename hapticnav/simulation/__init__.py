"""Running scenarios: one run into a run folder (:mod:`~hapticnav.simulation.run`) and a
grid of runs on Dask (:mod:`~hapticnav.simulation.sweep`)."""
