"""The paper's meta-controller: an equiprobable random choice of expert at each decision."""

from __future__ import annotations

from dataclasses import dataclass

from decision.base import Consult, Decision, MetaController, param


@dataclass(frozen=True)
class RandomParams:
    p_mb: float = param(0.5, 0.0, 1.0, doc="probability of giving control to MB")


class RandomChoice(MetaController):
    """MB with probability ``p_mb`` (1/2 in the paper), else MF.

    Only the chosen expert is consulted: experts run in parallel, so the latency is the
    chosen expert's, and the other's answer would be discarded. Both still learn from every
    transition (the decision layer sees to it).
    """

    name = "random"
    Params = RandomParams
    roles = {"mf": "mf", "mb": "mb"}

    def decide(self, state: int, consult: Consult) -> Decision:
        role = "mb" if self.uniforms.random() < self.params.p_mb else "mf"
        return self.follow(role, consult(role))
