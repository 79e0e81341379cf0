"""Speed/accuracy trade-off (Keramati, Dezfouli & Piray 2011): deliberate only when it pays.

The habitual expert (role ``mf``, Kalman Q-learning by default) gives each Q(s, a) a Gaussian
posterior N(μ, σ²). The value of perfect information of an action, :func:`vpi`, is what
knowing its true value would gain on average. Per action::

    VPI(s, a) ≥ R̄ · τ   →  use the goal-directed value Q_G(s, a) from the MB expert
    otherwise           →  use the habitual mean μ(s, a)

then softmax with inverse temperature β over the mixed values.

How a decision runs (the experts are consulted in sequence, and both latencies are charged):

1. consult the habitual expert (cheap): μ and σ² of the current state, VPI of each action;
2. only if some action's VPI reaches ``R̄·τ``, consult the MB expert (plan) and use its
   values for those actions. The decision's latency is then MF's plus MB's; otherwise MF's.

``τ`` is the deliberation time the criterion expects to pay: the MB latency it last observed
(sim seconds under the run's time model), initially ``tau_prior_s`` (0.08 s, the original's
value). With ``tau_source=fixed`` it stays ``tau_prior_s`` (the original model, where τ is a
constant of the animal).

``R̄`` is the reward rate per sim second, so that ``R̄·τ`` is the reward forgone while
deliberating: ``R̄ ← (1 − σ)·R̄ + σ·r/Δt`` with Δt the sim duration of the step that earned
r (the runner's ``step_s`` signal; ``step_s`` below when a driver gives none). With 1-s
steps this is the printed per-step update ``R̄ ← (1 − σ)R̄ + σr``.

Early in training σ is large, VPI exceeds the threshold and control is goal-directed; as the
habit's posterior tightens VPI falls below ``R̄·τ`` and control becomes habitual.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.special import ndtr

from decision.base import Consult, Decision, MetaController, param
from decision.errors import PluginFault
from decision.meta.common import require_uncertainty, sequential_latency, softmax_decision

_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)


def vpi(means: np.ndarray, variances: np.ndarray) -> np.ndarray:
    """Closed-form value of perfect information of every action (ARBITRATION.md §2).

    For the best action a1 (highest mean, first among ties) and the second best a2::

        VPI(a1) = E[max(μ_a2 − Q_a1, 0)],   VPI(ai) = E[max(Q_ai − μ_a1, 0)]   (i ≠ 1)

    with Q ~ N(μ, σ²): ``E[max(X, 0)] = m·Φ(m/s) + s·φ(m/s)`` for X ~ N(m, s²). A zero
    variance gives the deterministic limit ``max(m, 0)``.
    """
    mu = np.asarray(means, dtype=float)
    sd = np.sqrt(np.maximum(np.asarray(variances, dtype=float), 0.0))
    if len(mu) < 2:
        return np.zeros(len(mu))
    order = np.argsort(-mu, kind="stable")
    a1, a2 = order[0], order[1]
    gain = mu - mu[a1]  # m for ai: μ_ai − μ_a1 (≤ 0)
    gain[a1] = mu[a2] - mu[a1]  # m for a1: μ_a2 − μ_a1 (≤ 0)
    out = np.maximum(gain, 0.0)
    pos = sd > 0
    z = gain[pos] / sd[pos]
    out[pos] = gain[pos] * ndtr(z) + sd[pos] * _INV_SQRT_2PI * np.exp(-0.5 * z * z)
    return out


@dataclass(frozen=True)
class KeramatiParams:
    sigma: float = param(0.02, 0.0, 1.0, lo_open=True, doc="reward-rate update rate σ")
    beta: float = param(
        1.0, 0.0, None, lo_open=True, doc="inverse temperature β of the softmax over mixed values"
    )
    tau_prior_s: float = param(
        0.08, 0.0, None, doc="deliberation time τ before MB was first consulted, s"
    )
    tau_source: str = param(
        "observed",
        choices=("observed", "fixed"),
        doc="τ = MB's last observed latency, or always tau_prior_s",
    )
    step_s: float = param(
        1.0,
        0.0,
        None,
        lo_open=True,
        doc="step duration assumed when the driver sends no step_s signal",
    )
    initial_rate: float = param(0.0, doc="R̄ before any reward, per second")


class Keramati(MetaController):
    """VPI ≥ R̄·τ per action: goal-directed values where deliberation pays, else habitual."""

    name = "keramati"
    Params = KeramatiParams
    roles = {"mf": "kalman", "mb": "mb"}

    def __init__(self, experts, params, rng, n_actions) -> None:  # type: ignore[no-untyped-def]
        super().__init__(experts, params, rng, n_actions)
        require_uncertainty(self.experts, "mf", "keramati")
        planner: Any = self.experts.get("mb")
        if hasattr(planner, "leaf_values"):  # a tree search: the habit's values at its leaves
            planner.leaf_values = getattr(self.experts["mf"], "action_values", None)
        self.rate = params.initial_rate
        self.tau_s = params.tau_prior_s
        self._pending_reward: float | None = None

    @property
    def threshold(self) -> float:
        """R̄·τ: the reward expected to be lost while deliberating."""
        return self.rate * self.tau_s

    def decide(self, state: int, consult: Consult) -> Decision:
        if self._pending_reward is not None:  # fold in the last step, now that Δt is known
            dt = float(self.signals.get("step_s", self.params.step_s)) or self.params.step_s
            s = self.params.sigma
            self.rate = (1.0 - s) * self.rate + s * self._pending_reward / dt
            self._pending_reward = None
        habit = consult("mf")
        mu = np.asarray(habit.values, dtype=float)
        variances = self.experts["mf"].uncertainty(state)
        if variances is None:  # require_uncertainty saw an uncertainty() that can give none
            raise PluginFault(
                f"{type(self.experts['mf']).__name__}.uncertainty({state}) "
                "returned None: keramati needs the habit's variances"
            )
        info_values = vpi(mu, variances)
        threshold = self.threshold
        deliberate = info_values >= threshold
        plan = None
        values = mu
        if deliberate.any():
            plan = consult("mb")
            if self.params.tau_source == "observed":
                self.tau_s = plan.latency_s
            values = np.where(deliberate, plan.values, mu)
        return softmax_decision(
            values,
            1.0 / self.params.beta,
            self.rng.random(),
            "mb" if plan is not None else "mf",
            sequential_latency(habit, plan),
            vpi=info_values.tolist(),
            threshold=threshold,
            deliberated=int(deliberate.sum()),
        )

    def learn(
        self,
        state: int,
        action: int,
        reward: float,
        next_state: int,
        terminal: bool,
        decision: Decision,
    ) -> None:
        self._pending_reward = float(reward)
