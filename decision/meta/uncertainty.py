"""Uncertainty-based competition (Daw, Niv & Dayan 2005): per action, trust the surer expert.

Both experts expose a posterior variance per action value; for each action the value of the
expert with the smaller variance is used, then softmax over the selected values.

* MF's variance (role ``mf``, Kalman Q-learning by default): ``diag(P)`` of its posterior.
* MB's variance, defined here (the paper's flexible expert keeps no posterior)::

      σ²_MB(s, a) = v0 / (1 + n(s, a))  +  ν · d

  The first term is the model's uncertainty: the learned T and R of (s, a) are built from
  ``n(s, a)`` experienced transitions (counted by this criterion, which sees every one), with
  prior variance ``v0``. The second is Daw et al.'s computational noise, which grows with
  the depth of the search: ``d`` is the number of value-iteration sweeps MB's last plan
  needed (each sweep one more step of look-ahead), ``ν`` the noise added per sweep.

σ²_MB is known *before* MB plans, so MB is consulted only when it wins at least one action;
then the decision's latency is MF's plus MB's (sequential), else MF's alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from decision.base import Consult, Decision, MetaController, param
from decision.meta.common import require_uncertainty, sequential_latency, softmax_decision
from decision.table import GrowingTable


@dataclass(frozen=True)
class UncertaintyParams:
    prior_variance: float = param(
        1.0, 0.0, None, lo_open=True, doc="v0: MB's model variance before any experience"
    )
    noise_per_sweep: float = param(
        0.002, 0.0, None, doc="ν: computational noise variance per planning sweep"
    )
    tau: float = param(
        0.05, 0.0, None, lo_open=True, doc="softmax temperature over the selected values"
    )


class Uncertainty(MetaController):
    """Per action, the value of the expert with the lower posterior variance."""

    name = "uncertainty"
    Params = UncertaintyParams
    roles = {"mf": "kalman", "mb": "mb"}

    def __init__(self, experts, params, rng, n_actions) -> None:  # type: ignore[no-untyped-def]
        super().__init__(experts, params, rng, n_actions)
        require_uncertainty(self.experts, "mf", "uncertainty")
        self.counts = GrowingTable(n_actions, 0.0)
        self.last_sweeps = 0.0

    def mb_variance(self, state: int) -> np.ndarray:
        """σ²_MB(state, ·) as defined in the module docstring."""
        self.counts.ensure(state + 1)
        p = self.params
        return p.prior_variance / (1.0 + self.counts[state]) + p.noise_per_sweep * self.last_sweeps

    def decide(self, state: int, consult: Consult) -> Decision:
        habit = consult("mf")
        var_mf = np.asarray(self.experts["mf"].uncertainty(state), dtype=float)
        var_mb = self.mb_variance(state)
        use_mb = var_mb < var_mf
        plan = None
        values = np.asarray(habit.values, dtype=float)
        if use_mb.any():
            plan = consult("mb")
            self.last_sweeps = float(plan.info.get("sweeps", 0.0))
            values = np.where(use_mb, plan.values, values)
        return softmax_decision(
            values,
            self.params.tau,
            self.rng.random(),
            "mb" if plan is not None else "mf",
            sequential_latency(habit, plan),
            var_mf=var_mf.tolist(),
            var_mb=var_mb.tolist(),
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
        self.counts.ensure(state + 1)
        self.counts[state, action] += 1.0
