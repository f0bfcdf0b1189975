"""Live teleoperation: a person in the loop, from the Meshcat page or a real haptic device.

Pure (no Drake):

- :mod:`hapticnav.live.protocol`: the device bridge's UDP wire format and link logic.
- :mod:`hapticnav.live.hand_input`: the browser controls' maths (sticks, dead-man, periods).
- :mod:`hapticnav.live.realtime`: the real-time lag monitor and the clean stop on Ctrl-C.

Blocks and the session:

- :mod:`hapticnav.live.device_bridge`: ``DeviceBridge``, a device over UDP in place of the
  ``master``'s simulated hand and device (the master law and tank stay).
- :mod:`hapticnav.live.meshcat_operator`: ``MeshcatOperator`` (``browser_master``), the
  browser's hand target and dead-man in place of the scripted ``operator``.
- :mod:`hapticnav.live.meshcat_panel`: ``LivePanel``, the numbers shown on the page.
- :mod:`hapticnav.live.session`: ``run_live``, the real-time session behind ``hapticnav
  teleop``.
"""
