"""The Habitual Expert (MF): model-free Q-learning on a one-layer network, Eqs. (1)-(4)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from decision.base import Expert, Proposal, param
from decision.softmax import choose
from decision.table import GrowingTable
from decision.timing import MF_DECISION_S, TimeModel


@dataclass(frozen=True)
class HabitualParams:
    alpha: float = param(0.1, 0.0, 1.0, lo_open=True, doc="learning rate α_MF")
    gamma: float = param(0.9999, 0.0, 1.0, doc="discount γ_MF")
    tau: float = param(0.05, 0.0, None, lo_open=True, doc="softmax temperature τ_MF")
    bias: float = param(0.0, doc="bias b of every output, Eq. (1)")
    initial_value: float = param(0.0, doc="initial weights W")


class HabitualExpert(Expert):
    """MF: ``A(i) = W·S + b(i)`` with one-hot S, so W is a Q-table over known states.

    Learning, Eqs. (2)-(3), with one-hot input ``W(a) += α·δ·S_{t-1}``::

        δ = r + γ·max_a W(a)·S_t − W(a_{t-1})·S_{t-1}

    Only the experienced state-action value changes. Terminal transitions (trial-based
    tasks) drop the future term.
    """

    name = "mf"
    Params = HabitualParams

    def __init__(
        self,
        n_actions: int,
        params: HabitualParams,
        rng: np.random.Generator,
        time_model: TimeModel,
    ) -> None:
        super().__init__(n_actions, params, rng, time_model)
        self.w = GrowingTable(n_actions, params.initial_value)
        #: b of every output as an array: numpy adds an array of the row's shape faster than
        #: a Python float it must first convert (the same sums)
        self._bias = np.full(n_actions, params.bias)

    def action_values(self, state: int) -> np.ndarray:
        """Eq. (1) for one-hot S: the weights of the state's input, plus the bias."""
        self.w.ensure(state + 1)
        return self.w.data[state] + self._bias

    def propose(self, state: int, n_states: int) -> Proposal:
        values = self.action_values(state)
        action, probs = choose(values, self.params.tau, self.uniforms)
        return Proposal(action, values, probs, MF_DECISION_S)

    def learn(
        self, state: int, action: int, reward: float, next_state: int, terminal: bool = False
    ) -> None:
        self.w.ensure(max(state, next_state) + 1)
        q = self.w.data
        future = 0.0 if terminal else self.params.gamma * max(q[next_state].tolist())
        old = q.item(state, action)  # a Python float: the same arithmetic, one lookup
        delta = reward + future - old
        q[state, action] = old + self.params.alpha * delta
        self.last_delta = delta
