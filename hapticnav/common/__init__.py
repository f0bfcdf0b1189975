"""Low modules every package may import: one-line configuration errors and the ``check_*``
helpers (:mod:`~hapticnav.common.errors`), quaternion and SO(3) maths in plain numpy
(:mod:`~hapticnav.common.rotation`). No Drake import; nothing here imports the rest of
hapticnav."""
