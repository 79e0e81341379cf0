"""Helpers shared by the arbitration criteria (no criterion of its own)."""

from __future__ import annotations

import numpy as np

from decision.base import Decision, Expert, Proposal
from decision.errors import ParameterError
from decision.softmax import sample_index, softmax


def require_uncertainty(experts: dict[str, Expert], role: str, criterion: str) -> None:
    """Refuse, at construction, an expert in ``role`` that exposes no posterior variance."""
    expert = experts[role]
    if type(expert).uncertainty is Expert.uncertainty:
        raise ParameterError(
            f"{criterion} needs an expert with uncertainty() in role {role!r}; "
            f"{type(expert).__name__} has none (try --set roles.{role}=kalman)"
        )


def sequential_latency(*proposals: Proposal | None) -> float:
    """Latency of experts consulted one after the other: the sum of their latencies."""
    return float(sum(p.latency_s for p in proposals if p is not None))


def softmax_decision(
    values: np.ndarray, temperature: float, u: float, expert: str, latency_s: float, **info: object
) -> Decision:
    """Sample an action from the softmax of ``values`` (the criterion's mixed values)."""
    probs = softmax(np.asarray(values, dtype=float), temperature)
    return Decision(sample_index(probs, u), expert, latency_s, probs, dict(info))


def entropy_bits(probs: np.ndarray) -> float:
    """Shannon entropy of a distribution, in bits (0·log 0 = 0)."""
    p = np.asarray(probs, dtype=float)
    p = p[p > 0]
    return float(-(p * np.log2(p)).sum())
