"""Live teleoperation: a person in the loop, from the Meshcat page or a real haptic device.

- :mod:`hapticnav.live.protocol`: the device bridge's UDP wire format and link logic (no Drake).
- :mod:`hapticnav.live.hand_input`: the browser controls' maths (no Drake).
- :mod:`hapticnav.live.device_bridge`: ``DeviceBridge``, a device over UDP in place of the
  ``operator`` and ``haptic_device``.
- :mod:`hapticnav.live.meshcat_operator`: ``MeshcatOperator``, the browser's hand in place of
  the ``operator``.
- :mod:`hapticnav.live.meshcat_panel`: ``LivePanel``, the numbers shown on the page.
"""
