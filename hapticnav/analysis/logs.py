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

from hapticnav.common.labels import column_index, columns

__all__ = ["LabelledLogs", "column_index", "columns", "signal_labels"]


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
