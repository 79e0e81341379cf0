"""The Habitual Expert (MF): model-free Q-learning on a one-layer network, Eqs. (1)-(4)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from decision.base import Expert, Proposal, param
from decision.softmax import choose_floats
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
        #: W, a row of Python floats per known state (``w[state][action]``). Why not a numpy
        #: table: a decision reads one row of 3 and learning writes one value, and every numpy
        #: call (an index, an add, a ``tolist``) cost more than the arithmetic, which is the
        #: same on Python floats (IEEE doubles, in the same order)
        self.w: list[list[float]] = []
        self._initial_row = [float(params.initial_value)] * n_actions

    def ensure(self, n_states: int) -> None:
        """W has a row for each of ``n_states`` states (new ones at ``initial_value``)."""
        w, row = self.w, self._initial_row
        while len(w) < n_states:
            w.append(row.copy())

    def _values(self, state: int) -> list[float]:
        """:meth:`action_values` as Python floats (what a proposal chooses from)."""
        if state >= len(self.w):
            self.ensure(state + 1)
        bias = self.params.bias
        return [x + bias for x in self.w[state]]

    def action_values(self, state: int) -> np.ndarray:
        """Eq. (1) for one-hot S: the weights of the state's input, plus the bias."""
        return np.array(self._values(state))

    def propose(self, state: int, n_states: int) -> Proposal:
        values = self._values(state)
        action, probs = choose_floats(values, self.params.tau, self.uniforms)
        return Proposal(action, values, probs, MF_DECISION_S)  # (floats: arrays when read)

    def learn(
        self, state: int, action: int, reward: float, next_state: int, terminal: bool = False
    ) -> None:
        w = self.w
        if state >= len(w) or next_state >= len(w):
            self.ensure(max(state, next_state) + 1)
        future = 0.0 if terminal else self.params.gamma * max(w[next_state])
        row = w[state]
        old = row[action]
        delta = reward + future - old
        row[action] = old + self.params.alpha * delta
        self.last_delta = delta
