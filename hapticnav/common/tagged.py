"""A YAML mapping with a type tag (``!Box {size_m: [1, 1, 2]}``), as plain data (no Drake).

Drake's ``yaml_load_typed`` reads a field typed ``Box | Cylinder`` from a mapping tagged with
the name of the variant (``!Cylinder``; an untagged mapping is the first variant). Code that
writes scenario data by hand (``hapticnav.world.generate``) marks an obstacle's variant with
:class:`Tagged`; ``hapticnav.config.scenario`` reads and writes the tag.
"""

from __future__ import annotations


class Tagged(dict):
    """A mapping written with the YAML tag ``!tag`` (e.g. ``Tagged("Box", size_m=[1, 1, 2])``)."""

    def __init__(self, tag: str, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.tag = tag

    def __repr__(self) -> str:
        return f"!{self.tag} {dict.__repr__(self)}"

    def __eq__(self, other) -> bool:
        return dict.__eq__(self, other) and getattr(other, "tag", None) == self.tag

    __hash__ = None
