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

    def __init__(self, system: LeafSystem, seed: int | Sequence[int]):
        self._seeded = stream_words(np.random.default_rng(seed))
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
        """``draws(rng)`` on the generator at ``words``: its result and the advanced words."""
        with self._lock:
            at, self._at = self._at, None  # unknown while drawing (a draw may raise)
            if at is None or at != np.asarray(words).tolist():
                self._bits.state = _state_of(words)
            result = draws(self._rng)
            advanced = stream_words(self._rng)
            self._at = advanced.tolist()
            return result, advanced
