"""The PNG figures of a run (matplotlib, Agg): trajectories and teleoperation signals
(:mod:`~hapticnav.plots.run`), the occupancy map (:mod:`~hapticnav.plots.map`), the odometry
error (:mod:`~hapticnav.plots.odometry`), the force field of the paper's Fig. 8
(:mod:`~hapticnav.plots.forcefield`)."""
