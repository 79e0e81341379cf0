"""The paper's meta-controller: an equiprobable random choice of expert at each decision."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from decision.base import Consult, Decision, Expert, MetaController, param
from decision.softmax import Uniforms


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

    def __init__(
        self,
        experts: Mapping[str, Expert],
        params: Any,
        rng: np.random.Generator,
        n_actions: int,
    ) -> None:
        super().__init__(experts, params, rng, n_actions)
        self.uniforms = Uniforms(rng)  # its every draw

    def decide(self, state: int, consult: Consult) -> Decision:
        role = "mb" if self.uniforms.random() < self.params.p_mb else "mf"
        return self.follow(role, consult(role))
