"""What a run measured, from its logs and the ground truth: map and target metrics
(:mod:`~hapticnav.analysis.map`), the perception figures (:mod:`~hapticnav.analysis.perception`),
the odometry figures and TUM files (:mod:`~hapticnav.analysis.odometry`), the vehicle's energy
(:mod:`~hapticnav.analysis.vehicle_energy`)."""
