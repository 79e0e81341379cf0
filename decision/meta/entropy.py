"""Entropy and cost (Dromnelle et al. 2020, 2022): the confident, cheap expert wins.

Each expert E keeps, per state, low-pass filtered action probabilities and decision cost::

    p_E(s) ← (1 − α_f)·p_E(s) + α_f·softmax_E(s)        α_f = 0.6
    C_E(s) ← (1 − α_f)·C_E(s) + α_f·latency_E(s)

updated whenever E is consulted in s (a new state starts from uniform p and zero cost). Then

    entropy-cost:  score(E) = −( H_E/H_max + exp(−κ·H_MF) · C_E / max_E' C_E' )
    entropy:       score(E) = −H_E/H_max

with H_E the entropy (bits) of p_E(s), H_max = log2|A|, H_MF the habitual expert's raw
(unfiltered) entropy now, κ = 1. The argmax controls (ties at random).

Consultation: MF is consulted every decision (its raw entropy enters the score, and it is
cheap); MB only when it wins, and its filtered entry for the state is then refreshed. The
decision's latency is MF's, plus MB's when MB controls.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from decision.base import Consult, Decision, MetaController, param
from decision.meta.common import entropy_bits, sequential_latency
from decision.table import GrowingTable

ROLES = ("mf", "mb")


@dataclass(frozen=True)
class EntropyCostParams:
    alpha_f: float = param(
        0.6, 0.0, 1.0, lo_open=True, doc="α_f, low-pass filter rate of probabilities and costs"
    )
    kappa: float = param(1.0, 0.0, None, doc="κ: how fast a confident habit makes cost weigh")


class EntropyCost(MetaController):
    """argmax_E −(H_E/H_max + exp(−κ·H_MF)·C_E/max C)."""

    name = "entropy-cost"
    Params: ClassVar[type] = EntropyCostParams
    roles = {"mf": "mf", "mb": "mb"}
    use_cost = True

    def __init__(self, experts, params, rng, n_actions) -> None:  # type: ignore[no-untyped-def]
        super().__init__(experts, params, rng, n_actions)
        self.h_max = math.log2(n_actions) if n_actions > 1 else 1.0
        self.probs = {r: GrowingTable(n_actions, 1.0 / n_actions) for r in ROLES}
        self.cost = {r: GrowingTable(None, 0.0) for r in ROLES}

    def _ensure(self, state: int) -> None:
        for r in ROLES:
            self.probs[r].ensure(state + 1)
            self.cost[r].ensure(state + 1)

    def _filter(self, role: str, state: int, probs: np.ndarray, latency: float) -> None:
        a = self.params.alpha_f
        self.probs[role][state] = (1 - a) * self.probs[role][state] + a * probs
        self.cost[role][state] = (1 - a) * self.cost[role][state] + a * latency

    def scores(self, state: int, raw_mf_entropy: float) -> np.ndarray:
        """Score of (MF, MB) in ``state`` from the filtered memories."""
        h = np.array([entropy_bits(self.probs[r][state]) for r in ROLES]) / self.h_max
        if not self.use_cost:
            return -h
        c = np.array([self.cost[r][state] for r in ROLES])
        c_norm = c / c.max() if c.max() > 0 else np.zeros(2)
        return -(h + math.exp(-self.params.kappa * raw_mf_entropy) * c_norm)

    def decide(self, state: int, consult: Consult) -> Decision:
        self._ensure(state)
        habit = consult("mf")
        self._filter("mf", state, habit.probs, habit.latency_s)
        score = self.scores(state, entropy_bits(habit.probs))
        best = (score == score.max()).nonzero()[0]  # (np.flatnonzero's own call, less its wrapper)
        winner = ROLES[int(best[0] if len(best) == 1 else self.rng.choice(best))]
        if winner == "mf":
            return Decision(
                habit.action, "mf", habit.latency_s, habit.probs, {"scores": score.tolist()}
            )
        plan = consult("mb")
        self._filter("mb", state, plan.probs, plan.latency_s)
        return Decision(
            plan.action,
            "mb",
            sequential_latency(habit, plan),
            plan.probs,
            {"scores": score.tolist()},
        )


@dataclass(frozen=True)
class EntropyParams:
    alpha_f: float = param(
        0.6, 0.0, 1.0, lo_open=True, doc="α_f, low-pass filter rate of the action probabilities"
    )


class EntropyOnly(EntropyCost):
    """argmax_E −H_E/H_max: the expert with the most decided (filtered) policy."""

    name = "entropy"
    Params = EntropyParams
    use_cost = False
