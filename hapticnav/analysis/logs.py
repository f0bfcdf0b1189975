"""Columns of logged signals by label, not by number (numpy only).

A run logs each signal as an ``(N, k)`` array (``logs.npz``, :func:`hapticnav.simulation.run.
collect_logs`) and names its ``k`` columns in ``signals.json`` (the ``labels`` of each
:class:`hapticnav.diagram.signals.Signal`: ``STATE_LABELS`` for a vehicle state, the blocks'
``*_LABELS`` for the rest). Reading ``state[:, 4:7]`` silently reads the wrong quantity the day
a signal gains a column; reading ``columns(state, STATE_LABELS, "x", "y", "z")`` fails loudly
instead, naming the labels the signal has.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np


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


def signal_labels(source) -> dict[str, list[str]]:
    """``{signal name: column labels}`` of a run folder (its ``signals.json``), of a
    ``signals.json``-like mapping, or of an iterable of :class:`~hapticnav.diagram.signals.Signal`
    (e.g. ``BuiltDiagram.signals``)."""
    if isinstance(source, str | Path):
        path = Path(source) / "signals.json"
        source = json.loads(path.read_text())
    if isinstance(source, Mapping):
        return {name: list(meta["labels"]) for name, meta in source.items()}
    return {s.name: list(s.labels) for s in source}


@dataclass
class LabelledLogs:
    """A run's logs with their column labels: ``logs.columns("plant.vehicle_state", "z")``.

    Attributes:
        logs: ``{name: (N, k) array, name + ".time": (N,) array}`` (a run's ``logs.npz``).
        labels: ``{name: k labels}`` (:func:`signal_labels`).
    """

    logs: Mapping[str, np.ndarray]
    labels: Mapping[str, Sequence[str]]

    @classmethod
    def of(cls, logs: Mapping[str, np.ndarray], source: Iterable | Mapping | str | Path):
        """``logs`` labelled from ``source`` (anything :func:`signal_labels` reads)."""
        return cls(logs, signal_labels(source))

    def columns(self, signal: str, *names: str) -> np.ndarray:
        """The columns ``names`` of ``signal`` (:func:`columns`)."""
        if signal not in self.labels:
            raise KeyError(f"signal {signal!r} has no labels; labelled: {sorted(self.labels)}")
        return columns(self.logs[signal], self.labels[signal], *names)

    def time(self, signal: str) -> np.ndarray:
        """The sample times of ``signal``, s."""
        return np.asarray(self.logs[signal + ".time"])

    def __getitem__(self, name: str) -> np.ndarray:
        return self.logs[name]
