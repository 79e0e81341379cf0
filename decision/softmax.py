"""Eq. (4): softmax action selection, computed stably."""

from __future__ import annotations

import numpy as np


def softmax(values: np.ndarray, tau: float) -> np.ndarray:
    """P(i) = exp(v_i/τ) / Σ_j exp(v_j/τ), with the max subtracted first (no overflow)."""
    if tau <= 0:
        raise ValueError(f"softmax temperature must be > 0, got {tau}")
    # the max as a Python float: exact, and on the few actions of a task a third of the
    # cost of numpy's reduction
    z = (values - max(values.tolist())) / tau
    e = np.exp(z)
    return e / e.sum()


def sample_index(probs: np.ndarray, u: float) -> int:
    """Index drawn from ``probs`` with the uniform variate ``u`` in [0, 1) (inverse CDF)."""
    c = np.cumsum(probs)
    i = int(np.searchsorted(c, u * c[-1], side="right"))
    return min(i, len(probs) - 1)
