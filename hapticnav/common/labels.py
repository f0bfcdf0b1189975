"""Columns of a labelled array by label, not by number (numpy only).

A logged signal is an ``(N, k)`` array whose ``k`` columns have labels (``STATE_LABELS`` for a
vehicle state: ``qw qx qy qz x y z wx wy wz vx vy vz``). ``columns(state, STATE_LABELS, "x",
"y", "z")`` reads the position; a label the signal does not have fails loudly, naming the labels
it has, where ``state[:, 4:7]`` would silently read the wrong quantity the day the layout changes.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: The labels of the vehicle state's position, attitude quaternion, angular and linear velocity.
XYZ = ["x", "y", "z"]
QUATERNION = ["qw", "qx", "qy", "qz"]
ANGULAR_VELOCITY = ["wx", "wy", "wz"]
VELOCITY = ["vx", "vy", "vz"]
#: Column labels of the vehicle's 13-vector state (the MultibodyPlant's free-body state:
#: quaternion, position, angular velocity, velocity).
STATE_LABELS = [*QUATERNION, *XYZ, *ANGULAR_VELOCITY, *VELOCITY]


def column_index(labels: Sequence[str], *names: str) -> int | list[int]:
    """The index of each label in ``names`` within ``labels``: an int for one name, else a
    list (usable as ``array[:, index]``).

    Raises:
        KeyError: naming the label that is missing and the labels there are.
    """
    if not names:
        raise ValueError(f"column_index: no label given; allowed: one or more of {list(labels)}")
    where = {label: i for i, label in enumerate(labels)}
    missing = [n for n in names if n not in where]
    if missing:
        raise KeyError(f"label {missing[0]!r} not in the signal's labels {list(labels)}")
    index = [where[n] for n in names]
    return index[0] if len(names) == 1 else index


def columns(data, labels: Sequence[str], *names: str) -> np.ndarray:
    """The columns of ``data`` (``(N, k)`` samples, or one ``(k,)`` sample) named ``names``:
    ``(N,)`` (or a scalar) for one name, ``(N, len(names))`` for several."""
    data = np.asarray(data)
    if data.shape[-1] != len(labels):
        raise ValueError(
            f"columns: data has {data.shape[-1]} columns but {len(labels)} labels {list(labels)}"
        )
    return data[..., column_index(labels, *names)]
