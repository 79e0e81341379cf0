"""Eq. (4): softmax action selection, computed stably."""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Sequence
from itertools import accumulate

import numpy as np

#: below this many actions the softmax and the draw are computed on Python floats: the very
#: arithmetic numpy does on so few (a sequential sum; from 8 on, numpy's sum is pairwise),
#: at a fifth of the cost of its calls on three-element arrays. The exponentials are glibc's
#: (``math.exp``), which numpy calls for float64 on a CPU without AVX-512; on one with it,
#: numpy's own SIMD ``exp`` differs by an ulp on ~5 % of arguments, so the Python-float path
#: also keeps a run's every bit the same across machines (the golden digests pass on both)
SCALAR_BELOW = 8


def ordered_sum(values: list[float]) -> float:
    """numpy's sum of fewer than :data:`SCALAR_BELOW` floats: 0 + v0 + v1 + ..., in order
    (from 8 on numpy sums pairwise; Python's ``sum`` may compensate in later versions)."""
    total = 0.0
    for x in values:
        total += x
    return total


def softmax(values: np.ndarray | Sequence[float], tau: float) -> np.ndarray:
    """P(i) = exp(v_i/τ) / Σ_j exp(v_j/τ), with the max subtracted first (no overflow)."""
    if tau <= 0:
        raise ValueError(f"softmax temperature must be > 0, got {tau}")
    v = values.tolist() if isinstance(values, np.ndarray) else [float(x) for x in values]
    if len(v) >= SCALAR_BELOW:
        z = (np.asarray(values, dtype=float) - max(v)) / tau
        e = np.exp(z)
        return e / e.sum()
    return np.array(_softmax_floats(v, tau))


def sample_index(probs: np.ndarray, u: float) -> int:
    """Index drawn from ``probs`` with the uniform variate ``u`` in [0, 1) (inverse CDF)."""
    p = probs.tolist() if isinstance(probs, np.ndarray) else [float(x) for x in probs]
    if len(p) >= SCALAR_BELOW:
        cums = np.cumsum(probs)
        i = int(np.searchsorted(cums, u * cums[-1], side="right"))
        return min(i, len(p) - 1)
    return _sample_floats(p, u)


class Uniforms:
    """A generator's uniform variates, ``rng.random()`` after ``rng.random()``, drawn
    :attr:`BLOCK` at a time: numpy fills an array with the stream's doubles in order, so
    these are the very numbers of single calls, without a call into numpy for each (one a
    decision, for every expert and the random meta-controller).

    For a plugin whose every draw from ``rng`` is through it: a draw made from ``rng``
    directly would come after the block, not after the last variate taken here.
    """

    __slots__ = ("rng", "_ahead")

    BLOCK = 64

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self._ahead: list[float] = []  # the block's variates not taken yet, last first

    def random(self) -> float:
        """The stream's next uniform variate in [0, 1), as ``rng.random()`` gives it."""
        ahead = self._ahead
        if not ahead:
            ahead = self._ahead = self.rng.random(self.BLOCK).tolist()[::-1]
        return ahead.pop()


def choose(
    values: np.ndarray | Sequence[float], tau: float, rng: np.random.Generator | Uniforms
) -> tuple[int, np.ndarray]:
    """An expert's choice, Eq. (4): ``(sample_index(probs, rng.random()), probs)`` with
    ``probs = softmax(values, tau)``, the same numbers and the same draw, the floats passed
    on between the two rather than converted from and back to an array (every decision).
    ``rng``: a generator, or the :class:`Uniforms` of one."""
    action, probs = choose_floats(values, tau, rng)
    return action, np.array(probs) if isinstance(probs, list) else probs


def choose_floats(
    values: np.ndarray | Sequence[float], tau: float, rng: np.random.Generator | Uniforms
) -> tuple[int, list[float] | np.ndarray]:
    """:func:`choose`, its probabilities left as the Python floats they were computed as
    below :data:`SCALAR_BELOW` actions (an array from there): what an expert puts in its
    :class:`~decision.base.Proposal`, which makes an array of them only if one is asked for."""
    v = values.tolist() if isinstance(values, np.ndarray) else list(map(float, values))
    if len(v) >= SCALAR_BELOW or tau <= 0:
        probs = softmax(values, tau)
        return sample_index(probs, rng.random()), probs
    p = _softmax_floats(v, tau)
    return _sample_floats(p, rng.random()), p


def _softmax_floats(v: list[float], tau: float) -> list[float]:
    top = max(v)
    e = [math.exp((x - top) / tau) for x in v]
    total = ordered_sum(e)
    return [x / total for x in e]


def _sample_floats(p: list[float], u: float) -> int:
    # numpy's cumsum: a running sum, in order (from p[0]: 0.0 + p[0] is p[0], p >= 0)
    cumulative = list(accumulate(p))
    # searchsorted(..., side="right"): the first index whose cumulative sum exceeds
    # u * total (none, a NaN among them: the last)
    return min(bisect_right(cumulative, u * cumulative[-1]), len(p) - 1)
