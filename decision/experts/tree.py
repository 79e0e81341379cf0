"""The goal-directed expert of Keramati, Dezfouli & Piray (2011): a depth-limited tree search.

Model (ARBITRATION.md §2), learned from every executed transition:

* ``R̂(s,a) ← (1 − ρ)·R̂(s,a) + ρ·r``;
* ``p_T(s,a,s') ← (1 − φ)·p_T(s,a,s') + φ`` for the observed successor s', and
  ``(1 − φ)·p_T(s,a,s'')`` for the others (so p_T(s,a,·) tends to a distribution).

Value, a tree of depth ``depth`` below the root (the published 3)::

    Q_G(s,a; d) = R̂(s,a) + γ·Σ_s' p_T(s,a,s')·max_b Q_G(s',b; d−1)     d > 0
    Q_G(s,a; 0) = R̂(s,a) + γ·Σ_s' p_T(s,a,s')·max_b Q_H(s',b)           (the leaves)

with ``Q_H`` the habitual expert's values at the leaves: a meta-controller that has a
habitual expert connects them (:attr:`TreeSearchExpert.leaf_values`; ``keramati`` does),
else the leaves are 0. This is the recursion of the published replication (its code:
``computeGoalValue`` with depth 3 counts the root's children down to 0).

**Where the reward comes from** (``reward_source``). The replication's ``computeGoalValue``
does not learn R̂: it copies the task's *true* reward table (``rewards[0]``, which
``exp1.py`` sets to 1, −1, 0 at the schedule's trials) at every call, so its goal-directed
values know a devaluation at the first decision of the first devalued trial, before it is
experienced. ``reward_source=task`` (the default) reads it the same way, through the task's
signals (:attr:`TreeSearchExpert.task_signals`, connected by ``keramati``): a task that
states the current value of its outcome (signal ``outcome_value``; the lever press does)
gives that value to every pair the tree has seen deliver a non-zero reward (where the
outcome is; on the lever press, S1 + em); every other pair, and every pair when the task
states no value, uses R̂. Before the first delivery the tree does not yet know where the
outcome is (R̂ = 0 there; the replication's table already holds 1): one trial differs.
``reward_source=learned`` uses R̂ alone (the spec's equations; this project's earlier
reading). Differences of that code kept out: it rebuilds p_T at every call from a fixed
prior (1/2, then φ towards the known successor, so 0.75 after one step) where ours is
learned (→ 1 on a deterministic task); along a path it blends its whole reward vector
towards each visited pair's reward with ρ (so a reward two levels down counts 0.91, not
1); and S1 + em ends its recursion with the habit's values of S0.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from decision.base import Expert, Proposal, param
from decision.softmax import choose_floats
from decision.table import GrowingTable
from decision.timing import TimeModel


@dataclass(frozen=True)
class TreeParams:
    gamma: float = param(0.95, 0.0, 1.0, hi_open=True, doc="discount γ (Keramati: 0.95)")
    phi: float = param(0.5, 0.0, 1.0, lo_open=True, doc="transition learning rate φ")
    rho: float = param(0.1, 0.0, 1.0, lo_open=True, doc="reward learning rate ρ")
    depth: int = param(3, 0, 8, doc="search depth below the root (Keramati: 3)")
    tau: float = param(
        1.0, 0.0, None, lo_open=True, doc="softmax temperature 1/β of its own proposals"
    )
    cost_s: float = param(
        0.08, 0.0, None, doc="modelled sim time of one deliberation (Keramati's τ, s)"
    )
    reward_source: str = param(
        "task",
        choices=("task", "learned"),
        doc="task: the outcome's current value as the task states it (signal outcome_value) "
        "where the outcome is delivered, as the published replication reads its reward "
        "table, R̂ elsewhere; learned: R̂ everywhere",
    )


class TreeSearchExpert(Expert):
    """Goal-directed values by a depth-limited tree over a learned model."""

    name = "tree"
    Params = TreeParams

    def __init__(
        self, n_actions: int, params: TreeParams, rng: np.random.Generator, time_model: TimeModel
    ) -> None:
        super().__init__(n_actions, params, rng, time_model)
        self.r = GrowingTable(n_actions, 0.0)
        #: p_T(s,a,·): successor -> probability, per (state, action)
        self.p: dict[tuple[int, int], dict[int, float]] = {}
        #: the habitual values at the leaves (set by the meta-controller), else zeros
        self.leaf_values: Callable[[int], np.ndarray] | None = None
        #: the task's signals of the last step (set by the meta-controller), else none
        self.task_signals: Callable[[], Mapping[str, float]] | None = None
        #: the (state, action) pairs seen to deliver a non-zero reward: where the outcome is
        self.outcome_pairs: set[tuple[int, int]] = set()
        self._told: float | None = None
        self.n_states = 0

    def _know(self, n_states: int) -> None:
        if n_states > self.n_states:
            self.r.ensure(n_states)
            self.n_states = n_states

    def reward(self, state: int, action: int) -> float:
        """R̂(state, action), the learned reward."""
        self._know(state + 1)
        return float(self.r.data[state, action])

    def told_value(self) -> float | None:
        """The outcome's current value as the task's last signals state it, or ``None``
        (``reward_source=learned``, no signals connected, or the task states none)."""
        if self.params.reward_source != "task" or self.task_signals is None:
            return None
        value = self.task_signals().get("outcome_value")
        return None if value is None else float(value)

    def model_reward(self, state: int, action: int) -> float:
        """The reward the tree plans with: the task's stated outcome value where the outcome
        is delivered (``reward_source=task``), else R̂."""
        if self._told is not None and (state, action) in self.outcome_pairs:
            return self._told
        return float(self.r.data[state, action])

    def transition(self, state: int, action: int) -> dict[int, float]:
        """p_T(state, action, ·), for inspection and tests."""
        return dict(self.p.get((state, action), {}))

    def learn(
        self, state: int, action: int, reward: float, next_state: int, terminal: bool = False
    ) -> None:
        prm = self.params
        self._know(max(state, next_state) + 1)
        self.r.data[state, action] += prm.rho * (reward - self.r.data[state, action])
        if reward != 0.0:
            self.outcome_pairs.add((state, action))
        if terminal:
            return  # a trial ended: no successor to learn
        succ = self.p.setdefault((state, action), {})
        for s2 in succ:
            succ[s2] *= 1.0 - prm.phi
        succ[next_state] = succ.get(next_state, 0.0) + prm.phi

    def _leaf(self, state: int) -> float:
        if self.leaf_values is None:
            return 0.0
        return float(np.maximum.reduce(self.leaf_values(state)))  # (np.max, less its wrapper)

    def value(self, state: int, action: int, depth: int) -> float:
        """Q_G(state, action; depth) by the recursion of the module docstring."""
        g = self.params.gamma
        future = 0.0
        for s2, p in self.p.get((state, action), {}).items():
            if depth > 0:
                best = max(self.value(s2, b, depth - 1) for b in range(self.n_actions))
            else:
                best = self._leaf(s2)
            future += p * best
        return self.model_reward(state, action) + g * future

    def action_values(self, state: int) -> np.ndarray:
        self._know(state + 1)
        self._told = self.told_value()
        return np.array([self.value(state, a, self.params.depth) for a in range(self.n_actions)])

    def propose(self, state: int, n_states: int) -> Proposal:
        self._know(max(n_states, state + 1))
        values = self.action_values(state)
        action, probs = choose_floats(values, self.params.tau, self.uniforms)
        return Proposal(action, values, probs, self.params.cost_s)
