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

``tau_source=replication`` computes τ as the published replication does (gviejo/Gohal,
``computeExplorationCost``): the running mean of the list ``[0, τ0·w(s_1,a_1), τ0·w(s_2,a_2),
…]`` over the steps taken, with ``τ0 = tau_prior_s`` and ``w`` the per-(state, action)
exploration costs ``tau_weights`` (the lever press's 8, 12, 12, 0). With
``rate_rule=replication`` R̄ follows that code too: ``R̄ ← (1 − σ)^(1 + τ0·w(s,a))·R̄ + σ·r``,
only after a step whose action was the habit's greedy one. The lever-press task sets both
(and the ``tree`` expert as MB) for keramati by default.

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
from decision.errors import ParameterError, PluginFault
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
    order = (-mu).argsort(kind="stable")  # (the method: np.argsort is a Python wrapper of it)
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
        choices=("observed", "fixed", "replication"),
        doc="τ = MB's last observed latency, always tau_prior_s, or the replication's "
        "running mean of tau_prior_s x tau_weights[state, action] over the steps taken",
    )
    tau_weights: str = param(
        "",
        doc="replication: exploration cost per (state, action), state-major, comma-separated "
        "(the lever press's: 8,12,12,0)",
    )
    rate_rule: str = param(
        "per-second",
        choices=("per-second", "replication"),
        doc="R̄ ← (1−σ)R̄ + σ·r/Δt every step, or the replication's "
        "R̄ ← (1−σ)^(1+τ0·w(s,a))·R̄ + σ·r only after the habit's greedy action",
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
        if hasattr(planner, "task_signals"):  # a tree search may read the task's outcome value
            planner.task_signals = lambda: self.signals
        self.rate = params.initial_rate
        self.tau_s = params.tau_prior_s
        self._pending_reward: float | None = None
        self._weights: list[float] = []
        if params.tau_source == "replication":
            try:
                self._weights = [float(w) for w in params.tau_weights.split(",") if w.strip()]
            except ValueError:
                raise ParameterError(
                    f"meta.tau_weights must be numbers separated by commas, "
                    f"got {params.tau_weights!r}"
                ) from None
            if not self._weights:
                raise ParameterError("meta.tau_source=replication needs meta.tau_weights")
            self.tau_s = 0.0  # the mean of the replication's list [0]
        self._tau_sum, self._tau_count = 0.0, 1
        self._greedy = -1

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
        self._greedy = int(mu.argmax())  # the habit's best action (first among ties)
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
        if self.params.rate_rule == "replication":
            # the replication's rule: only after the habit's greedy action, with an extra
            # decay for the time the step's exploration cost stands for
            if action == self._greedy:
                w = self._weight(state, action)
                s = self.params.sigma
                delay = self.params.tau_prior_s * w
                self.rate = (1.0 - s) ** (1.0 + delay) * self.rate + s * float(reward)
        else:
            self._pending_reward = float(reward)
        if self._weights:  # the replication's τ: mean of [0, τ0·w(s,a) for each step]
            self._tau_sum += self.params.tau_prior_s * self._weight(state, action)
            self._tau_count += 1
            self.tau_s = self._tau_sum / self._tau_count

    def _weight(self, state: int, action: int) -> float:
        """The replication's exploration cost w(state, action) (``tau_weights``; 0 when none
        are given)."""
        if not self._weights:
            return 0.0
        k = state * self.n_actions + action
        if k >= len(self._weights):
            raise PluginFault(
                f"keramati: meta.tau_weights has {len(self._weights)} entries, "
                f"none for state {state} action {action}"
            )
        return self._weights[k]
