"""Flight control and the scripted references (no Drake import): the cascaded position and
attitude controller with its mixer and the coupling force (:mod:`~hapticnav.control.flight`),
the scripted loop and spiral (:mod:`~hapticnav.control.trajectory`). The LeafSystems in
``hapticnav.systems`` wrap them."""
