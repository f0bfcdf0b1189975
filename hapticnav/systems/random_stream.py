"""A block's random stream kept in its context: a numpy generator as a discrete state group.

A block that draws noise keeps its generator (numpy's PCG64, seeded ``default_rng(seed)``) as
a discrete state group: the bit generator's 128-bit state and increment as 32-bit words (exact
in doubles) and its buffered 32-bit draw. The stream is then part of the context like any other
state: ``Clone`` copies it, ``SetDefaultContext`` and a fresh context start it at the seed, and
an update that draws is a function of its context that writes the advanced stream back with its
other results. Two clones of one context draw independently, each the sequence a fresh context
of the same seed draws; two simulators of one diagram do not share a stream.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from typing import TypeVar

import numpy as np
from pydrake.systems.framework import DiscreteStateIndex, LeafSystem

T = TypeVar("T")

_WORD = 1 << 32
_N_WORDS = 4  # 32-bit words of a 128-bit number
#: Size of the state group: state (4 words), increment (4 words), has_uint32, uinteger.
RANDOM_STREAM_SIZE = 2 * _N_WORDS + 2


def _split(value: int) -> list[float]:
    m = _WORD - 1
    return [float(value & m), float((value >> 32) & m), float((value >> 64) & m),
            float((value >> 96) & m)]  # fmt: skip


def _join(words: np.ndarray) -> int:
    return sum(int(w) << (32 * i) for i, w in enumerate(words))


def stream_words(rng: np.random.Generator) -> np.ndarray:
    """The state of a PCG64 ``rng`` as the state group's values."""
    s = rng.bit_generator.state
    if s["bit_generator"] != "PCG64":
        raise TypeError(f"a random stream holds a PCG64 generator; got {s['bit_generator']}")
    return np.array(
        _split(s["state"]["state"])
        + _split(s["state"]["inc"])
        + [float(s["has_uint32"]), float(s["uinteger"])]
    )


def _state_of(words: np.ndarray) -> dict:
    n = _N_WORDS
    return {
        "bit_generator": "PCG64",
        "state": {"state": _join(words[:n]), "inc": _join(words[n : 2 * n])},
        "has_uint32": int(words[2 * n]),
        "uinteger": int(words[2 * n + 1]),
    }


class RandomStream:
    """The random stream of ``system``: declares its discrete state group (:attr:`index`).

    Args:
        system: the block (in its constructor).
        seed: what ``np.random.default_rng`` is seeded with (an int or a sequence of ints).
    """

    def __init__(self, system: LeafSystem, seed: int | Sequence[int], *, extra: int = 0):
        # The group: the words, then ``extra`` values of the caller's (zero at the seed).
        self._seeded = np.r_[stream_words(np.random.default_rng(seed)), np.zeros(extra)]
        self.index: DiscreteStateIndex = system.DeclareDiscreteState(self._seeded)
        # One bit generator loaded with a stream's words for each draw (building a fresh one
        # costs a seeding); the lock keeps two simulators in two threads apart.
        self._bits = np.random.PCG64(0)
        self._rng = np.random.Generator(self._bits)
        self._lock = threading.Lock()
        # The words the bit generator is at (those the last draw returned): a draw from them,
        # the usual case of one simulation, skips loading them again.
        self._at: list[float] | None = None

    def seeded(self) -> np.ndarray:
        """The stream's values at its seed (a copy)."""
        return self._seeded.copy()

    def words(self, context) -> np.ndarray:
        """The stream's values in ``context``."""
        return context.get_discrete_state(self.index).get_value()

    def draw(
        self, words: np.ndarray, draws: Callable[[np.random.Generator], T]
    ) -> tuple[T, np.ndarray]:
        """``draws(rng)`` on the generator at ``words`` (the group's first
        ``RANDOM_STREAM_SIZE`` values): its result and the advanced words."""
        words = np.asarray(words)[:RANDOM_STREAM_SIZE]
        with self._lock:
            at, self._at = self._at, None  # unknown while drawing (a draw may raise)
            if at is None or at != words.tolist():
                self._bits.state = _state_of(words)
            result = draws(self._rng)
            advanced = stream_words(self._rng)
            self._at = advanced.tolist()
            return result, advanced


class NormalRows:
    """Rows of ``size`` standard normal draws, one a step, from a random stream of the
    context, drawn ``rows`` steps at a time.

    The state group (:attr:`index`) holds the stream's words where the current block of rows
    starts and the row the next draw takes. Row ``k`` of a block is what the ``k``-th of
    ``rows`` successive ``standard_normal(size)`` draws from those words gives (numpy fills a
    ``(rows, size)`` draw in the same order), so the sequence is that of drawing a row at a
    time from the stream, and a draw is still a function of the context (a clone draws the
    rows of its own words and row). The block of the words last seen is kept: the generator's
    state is loaded and read back once a block instead of at every step (most of a step's
    cost for a dozen numbers).

    Args:
        system: the block (in its constructor).
        seed: as :class:`RandomStream`'s.
        size: numbers a row.
        rows: rows a block.
    """

    def __init__(self, system: LeafSystem, seed: int | Sequence[int], *, size: int, rows: int = 64):
        self.stream = RandomStream(system, seed, extra=1)
        self.index: DiscreteStateIndex = self.stream.index
        self._size, self._rows = int(size), int(rows)
        self._lock = threading.Lock()
        self._words: list[float] | None = None  # the words of the kept block
        self._block = self._after = None

    def seeded(self) -> np.ndarray:
        """The group's values at the seed (a copy)."""
        return self.stream.seeded()

    def starting_at(self, words) -> np.ndarray:
        """The group's values for a block starting at the stream's ``words`` (e.g. those a
        :meth:`RandomStream.draw` of another size returned)."""
        return np.r_[np.asarray(words, float)[:RANDOM_STREAM_SIZE], 0.0]

    def values(self, context) -> np.ndarray:
        """The group's values in ``context``."""
        return context.get_discrete_state(self.index).get_value()

    def draw(self, values) -> tuple[np.ndarray, np.ndarray]:
        """The next row (a view of the kept block: read it, do not keep it) and the group's
        advanced values."""
        *words, row = np.asarray(values).tolist()
        k = int(row)
        with self._lock:
            if words != self._words:
                self._words = None  # unknown while drawing (a draw may raise)
                shape = (self._rows, self._size)
                self._block, self._after = self.stream.draw(
                    values, lambda rng: rng.standard_normal(shape)
                )
                self._words = words
            drawn = self._block[k]
            if k + 1 < self._rows:
                advanced = np.array(values, float)
                advanced[-1] = k + 1
            else:
                advanced = np.r_[self._after, 0.0]
        return drawn, advanced
