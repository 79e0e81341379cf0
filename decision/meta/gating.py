"""Strategy learning (Caluwaerts et al. 2012): a Q-learner over (state, expert) pairs.

The gating network learns which expert to trust in which state, from the task's reward::

    G(s, k) ← G(s, k) + α·[r + γ·max_k' G(s', k') − G(s, k)]

(the future term dropped on a terminal transition), and picks the expert by softmax over
G(s, ·) with temperature τ. Only the chosen expert is consulted; the decision's latency is
its latency. ``cost_weight`` > 0 (not in the original) subtracts the decision's latency,
in reward per second, from the reward the gate learns from.
"""

from __future__ import annotations

from dataclasses import dataclass

from decision.base import Consult, Decision, MetaController, param
from decision.softmax import choose
from decision.table import GrowingTable

ROLES = ("mf", "mb")


@dataclass(frozen=True)
class GatingParams:
    alpha: float = param(0.1, 0.0, 1.0, lo_open=True, doc="learning rate α of the gate")
    gamma: float = param(0.9, 0.0, 1.0, hi_open=True, doc="discount γ of the gate")
    tau: float = param(0.05, 0.0, None, lo_open=True, doc="softmax temperature over experts")
    cost_weight: float = param(
        0.0, 0.0, None, doc="reward per second of latency charged to the gate (0: none)"
    )


class Gating(MetaController):
    """Softmax over learned G(state, expert)."""

    name = "gating"
    Params = GatingParams
    roles = {"mf": "mf", "mb": "mb"}

    def __init__(self, experts, params, rng, n_actions) -> None:  # type: ignore[no-untyped-def]
        super().__init__(experts, params, rng, n_actions)
        self.g = GrowingTable(len(ROLES), 0.0)

    def decide(self, state: int, consult: Consult) -> Decision:
        self.g.ensure(state + 1)
        k, _ = choose(self.g[state], self.params.tau, self.rng)
        decision = self.follow(ROLES[k], consult(ROLES[k]))
        decision.info["gate"] = self.g[state].tolist()
        return decision

    def learn(
        self,
        state: int,
        action: int,
        reward: float,
        next_state: int,
        terminal: bool,
        decision: Decision,
    ) -> None:
        self.g.ensure(max(state, next_state) + 1)
        p = self.params
        k = ROLES.index(decision.expert)
        r = reward - p.cost_weight * decision.latency_s
        future = 0.0 if terminal else p.gamma * self.g[next_state].max()
        self.g[state, k] += p.alpha * (r + future - self.g[state, k])
