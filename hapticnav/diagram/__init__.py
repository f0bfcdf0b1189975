"""Assembling the Diagram: :func:`~hapticnav.diagram.builder.build_diagram` and the
``AddX(builder, scenario, ...) -> handles`` wiring helpers (Drake's naming, as
``systems/``'s ``AddImu``: ``AddOdometry``, ``AddCameraAndPerception``, ``AddHealthMonitors``,
``AddSignalFault``, ``AddFoxgloveView``),
with the logged-signal record :class:`~hapticnav.diagram.signals.Signal`."""
