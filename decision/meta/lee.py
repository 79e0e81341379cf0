"""Reliability-based arbitration (Lee, Shimojo & O'Doherty 2014, Neuron 81, 687-699), as
ARBITRATION.md §6 states it.

Each expert's reliability comes from its own prediction errors; a two-state dynamical system
moves the probability P_MB that MB controls. After every executed transition (processed
just before the next decision, when MF's values at the successor are at hand):

* **MB reliability** from the state prediction error of MB's learned model,
  ``SPE = 1 − T(s, a, s′)`` with T as it stood *before* MB learned the transition. Each SPE
  falls in one of K = 3 categories: near zero (k = 0, ``|SPE| ≤ θ_SPE``), negative
  (``SPE < −θ_SPE``), positive (``SPE > θ_SPE``); over the last M events (a moving window)
  the counts n_k give a Dirichlet posterior::

      m_k = (1 + n_k) / (K + M′)
      v_k = (1 + n_k)(K + M′ − 1 − n_k) / ((K + M′)²(K + M′ + 1))
      χ_MB = (m_0/v_0) / Σ_k (m_k/v_k)

  with M′ the events held so far (≤ M). With no event yet χ_MB = 1/3. As SPE = 1 − T ≥ 0,
  the negative category stays empty here (it keeps its pseudo-count 1, as the formula has
  it). A transition that ends a trial has no successor in MB's model: no SPE event.
* **MF reliability** from the reward prediction error, associatively::

      χ_MF ← χ_MF + η((1 − |RPE|/RPE_max) − χ_MF)

  where RPE is MF's TD error, computed as ``change-aware`` computes it from the values MF
  exposes: ``δ = r + γ·max_a Q_MF(s′, a) − Q_MF(s, a)`` (γ term dropped at a trial's end),
  Q_MF(s, a) read when MF was consulted at s, Q_MF(s′, ·) at the next consultation, γ the
  MF expert's own. |RPE|/RPE_max is clipped to 1 (ours: keeps χ_MF in [0, 1] should a
  reward exceed the stated range).
* **Transition rates**: MF → MB at ``α(χ_MF) = A_α / (1 + exp(B_α·χ_MF))``, MB → MF at
  ``β(χ_MB) = A_β / (1 + exp(B_β·χ_MB))``.
* ``P_MB ← clip(P_MB + (α(1 − P_MB) − β·P_MB)·Δt, 0, 1)``.

**Control** (``mode``): ``sample`` (default, entry point ``lee``): MB controls with
probability P_MB, and pays its deliberation; ``mix`` (entry point ``lee-mix``, the original's
reading): ``Q = P_MB·Q_MB + (1 − P_MB)·Q_MF``, then a softmax of temperature ``tau``; both
experts are consulted and the decision is labelled with the role of the larger weight.

**What it sees.** Only what experts expose: MF's action values (MF is consulted at every
decision, so a decision's latency is MF's, plus MB's when MB is consulted, as in
``change-aware``), and MB's transition model through its ``transition(state, action)``
method (``decision.experts.flexible`` and ``decision.experts.tree`` both have it; reading it
neither plans nor draws a random number). An MB expert without it is refused at
construction.

**Parameters.** K = 3 is ARBITRATION.md's. The paper fits η, θ_SPE, M, A_α, B_α, A_β, B_β
per subject and reports group values, but ARBITRATION.md does not restate them and they
cannot be checked here: every default below is **our choice**, stated as such (in
``docs/arbitration.md`` too), picked so that both reliabilities move the control on the
two-step task's scale of errors; they are not the paper's fitted values.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from decision.base import Consult, Decision, MetaController, param
from decision.errors import ParameterError
from decision.meta.common import sequential_latency, softmax_decision

#: SPE categories, k = 0 the near-zero one (ARBITRATION.md §6)
ZERO, NEGATIVE, POSITIVE = 0, 1, 2
K = 3


@dataclass(frozen=True)
class LeeParams:
    theta_spe: float = param(
        0.5, 0.0, 1.0, doc="θ_SPE, |SPE| at most this is 'near zero' (ours; paper fits it)"
    )
    window: int = param(10, 1, None, doc="M, SPE events the MB reliability holds (ours)")
    eta: float = param(
        0.1, 0.0, 1.0, lo_open=True, doc="η, rate of the MF reliability (ours; paper fits it)"
    )
    rpe_max: float = param(
        1.0, 0.0, None, lo_open=True, doc="RPE_max, the largest |RPE| (rewards in [0, 1]: 1)"
    )
    a_alpha: float = param(1.0, 0.0, None, doc="A_α, largest MF → MB rate (ours)")
    b_alpha: float = param(5.0, 0.0, None, doc="B_α, steepness of α(χ_MF) (ours)")
    a_beta: float = param(1.0, 0.0, None, doc="A_β, largest MB → MF rate (ours)")
    b_beta: float = param(5.0, 0.0, None, doc="B_β, steepness of β(χ_MB) (ours)")
    dt: float = param(1.0, 0.0, None, lo_open=True, doc="Δt, one step per transition (ours)")
    p_mb: float = param(0.5, 0.0, 1.0, doc="initial P_MB (ours: no preference)")
    chi_mf: float = param(0.5, 0.0, 1.0, doc="initial χ_MF (ours: halfway)")
    gamma: float = param(0.9999, 0.0, 1.0, doc="γ of the RPE when the MF expert has none")
    mode: str = param(
        "sample", choices=("sample", "mix"), doc="MB with probability P_MB, or mixed values"
    )
    tau: float = param(0.05, 0.0, None, lo_open=True, doc="softmax temperature of mix (ours)")


# -- the equations, one function each (tests/test_lee.py checks them by hand) --------------


def spe_category(spe: float, theta: float) -> int:
    """The SPE's category: near zero (``|SPE| ≤ θ``), negative or positive."""
    if spe < -theta:
        return NEGATIVE
    if spe > theta:
        return POSITIVE
    return ZERO


def dirichlet_moments(counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and variance of each category's probability under the Dirichlet posterior of
    ``counts`` (a uniform prior of pseudo-count 1 each), M′ = the events counted."""
    n = np.asarray(counts, dtype=float)
    total = len(n) + n.sum()  # K + M′
    mean = (1 + n) / total
    var = (1 + n) * (total - 1 - n) / (total**2 * (total + 1))
    return mean, var


def mb_reliability(counts: np.ndarray) -> float:
    """χ_MB = (m_0/v_0) / Σ_k (m_k/v_k): the near-zero category's share of precision."""
    mean, var = dirichlet_moments(counts)
    ratio = mean / var
    return float(ratio[ZERO] / ratio.sum())


def mf_reliability_step(chi: float, rpe: float, eta: float, rpe_max: float) -> float:
    """χ_MF ← χ_MF + η((1 − |RPE|/RPE_max) − χ_MF), |RPE|/RPE_max clipped to 1."""
    return chi + eta * ((1.0 - min(abs(rpe) / rpe_max, 1.0)) - chi)


def transition_rate(chi: float, amplitude: float, steepness: float) -> float:
    """A / (1 + exp(B·χ)): high when the reliability that argues against switching is low."""
    return amplitude / (1.0 + math.exp(steepness * chi))


def p_mb_step(p_mb: float, alpha: float, beta: float, dt: float) -> float:
    """P_MB ← clip(P_MB + (α(1 − P_MB) − β·P_MB)·Δt, 0, 1)."""
    return min(1.0, max(0.0, p_mb + (alpha * (1.0 - p_mb) - beta * p_mb) * dt))


class LeeArbitration(MetaController):
    """MB with probability P_MB, moved by the two experts' reliabilities (``mode=sample``)."""

    name = "lee"
    Params = LeeParams
    roles = {"mf": "mf", "mb": "mb"}

    def __init__(self, experts, params, rng, n_actions) -> None:  # type: ignore[no-untyped-def]
        super().__init__(experts, params, rng, n_actions)
        model = getattr(self.experts["mb"], "transition", None)
        if not callable(model):
            raise ParameterError(
                f"lee needs an MB expert with transition(state, action) (its learned model) "
                f"in role 'mb'; {type(self.experts['mb']).__name__} has none "
                "(try --set roles.mb=mb)"
            )
        #: MB's learned model, T(state, action, ·) as {successor: probability}
        self._transition: Callable[[int, int], Mapping[int, float]] = model
        self.gamma = float(getattr(self.experts["mf"].params, "gamma", params.gamma))
        self.events: deque[int] = deque(maxlen=params.window)
        self.counts = np.zeros(K)
        self.chi_mb = mb_reliability(self.counts)
        self.chi_mf = params.chi_mf
        self.p_mb = params.p_mb
        self.alpha = self.beta = 0.0
        self._q_sa = 0.0
        self._t_sa: dict[int, float] = {}
        #: the last transition, until the next decision: (Q_MF(s,a), r, terminal, SPE)
        self._last: tuple[float, float, bool, float | None] | None = None

    def _observe_spe(self, spe: float) -> None:
        if len(self.events) == self.events.maxlen:
            self.counts[self.events[0]] -= 1  # the oldest event leaves the window
        k = spe_category(spe, self.params.theta_spe)
        self.events.append(k)
        self.counts[k] += 1
        self.chi_mb = mb_reliability(self.counts)

    def _update(self, values_now: np.ndarray) -> None:
        """Process the last transition: both reliabilities, the rates, P_MB."""
        if self._last is None:
            return
        p = self.params
        q_sa, reward, terminal, spe = self._last
        self._last = None
        if spe is not None:
            self._observe_spe(spe)
        future = 0.0 if terminal else self.gamma * float(np.maximum.reduce(values_now))
        rpe = reward + future - q_sa
        self.chi_mf = mf_reliability_step(self.chi_mf, rpe, p.eta, p.rpe_max)
        self.alpha = transition_rate(self.chi_mf, p.a_alpha, p.b_alpha)
        self.beta = transition_rate(self.chi_mb, p.a_beta, p.b_beta)
        self.p_mb = p_mb_step(self.p_mb, self.alpha, self.beta, p.dt)

    def decide(self, state: int, consult: Consult) -> Decision:
        habit = consult("mf")
        self._update(habit.values)
        info = {"p_mb": self.p_mb, "chi_mb": self.chi_mb, "chi_mf": self.chi_mf}
        if self.params.mode == "mix":
            plan = consult("mb")
            w = self.p_mb
            decision = softmax_decision(
                w * plan.values + (1.0 - w) * habit.values,
                self.params.tau,
                self.rng.random(),
                "mb" if w >= 0.5 else "mf",
                sequential_latency(habit, plan),
                **info,
            )
        elif self.rng.random() < self.p_mb:
            plan = consult("mb")
            decision = Decision(
                plan.action, "mb", sequential_latency(habit, plan), plan.probs, info
            )
        else:
            decision = Decision(habit.action, "mf", habit.latency_s, habit.probs, info)
        self._q_sa = float(habit.values[decision.action])
        # T(s, a, ·) before MB learns the transition: the prediction the SPE scores
        self._t_sa = dict(self._transition(state, int(decision.action)))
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
        spe = None if terminal else 1.0 - self._t_sa.get(int(next_state), 0.0)
        self._last = (self._q_sa, float(reward), bool(terminal), spe)


@dataclass(frozen=True)
class LeeMixParams(LeeParams):
    mode: str = param(
        "mix", choices=("sample", "mix"), doc="MB with probability P_MB, or mixed values"
    )


class LeeMix(LeeArbitration):
    """The original's reading: Q = P_MB·Q_MB + (1 − P_MB)·Q_MF, then softmax (``mode=mix``)."""

    name = "lee-mix"
    Params = LeeMixParams
