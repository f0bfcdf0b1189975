"""Assembling the Diagram: :func:`~hapticnav.diagram.builder.build_diagram` and the
``add_*(builder, scenario, ...) -> handles`` wiring helpers (odometry, camera and perception),
with the logged-signal record :class:`~hapticnav.diagram.signals.Signal`."""
