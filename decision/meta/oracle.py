"""Oracles and negative controls: the ceiling and the floor of an arbitration comparison.

None of these is an arbitration criterion; every table marks them as what they are.

* :class:`Oracle` knows when the world changes (``change_decision``) and which single
  expert earns more before and after it (``before``, ``after``; the comparison fills them from
  the single experts' own runs of the same case and seeds). It hands control to that expert
  and consults only it, so up to the change it draws exactly what that expert alone draws.
* :class:`OracleSwitch` knows only when the world changes: MB for ``k`` decisions from each
  change on, MF otherwise.
* :class:`Constant` and :class:`Uniform` ignore every input: always one action (on the
  conveyor, always-PushArm), or each action with equal probability. They are the negative
  controls a finding's claim is tested against: a claim they satisfy does not need learning.
  Their decisions are the meta-controller's own (``expert="meta"``), at no cost.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from decision.base import OWN_DECISION, Consult, Decision, MetaController, param

OWN = OWN_DECISION


@dataclass(frozen=True)
class OracleParams:
    change_decision: int = param(
        -1, -1, None, doc="decision index of the case's change (-1: no change)"
    )
    before: str = param("mf", choices=("mf", "mb"), doc="the expert that controls before it")
    after: str = param("mb", choices=("mf", "mb"), doc="the expert that controls from it on")


class _Scheduled(MetaController):
    """A schedule of control over decisions: ``role_at(t)`` controls decision ``t``, and only
    it is consulted (experts run in parallel; the other one's answer would be discarded)."""

    def __init__(self, experts, params, rng, n_actions) -> None:  # type: ignore[no-untyped-def]
        super().__init__(experts, params, rng, n_actions)
        self.t = 0

    def role_at(self, t: int) -> str:
        raise NotImplementedError

    def decide(self, state: int, consult: Consult) -> Decision:
        role = self.role_at(self.t)
        self.t += 1
        return self.follow(role, consult(role))


class Oracle(_Scheduled):
    """The better single expert of each phase, told by whoever knows the case (an oracle)."""

    name = "oracle"
    Params = OracleParams
    roles = {"mf": "mf", "mb": "mb"}

    def role_at(self, t: int) -> str:
        change = self.params.change_decision
        return self.params.after if 0 <= change <= t else self.params.before


@dataclass(frozen=True)
class OracleSwitchParams:
    change_decision: int = param(
        -1, -1, None, doc="decision index of the case's change (-1: no change)"
    )
    k: int = param(250, 1, None, doc="decisions MB controls from the change on")


class OracleSwitch(_Scheduled):
    """MB for ``k`` decisions from the (known) change on, MF otherwise (an oracle)."""

    name = "oracle-switch"
    Params = OracleSwitchParams
    roles = {"mf": "mf", "mb": "mb"}

    def role_at(self, t: int) -> str:
        change = self.params.change_decision
        return "mb" if 0 <= change <= t < change + self.params.k else "mf"


@dataclass(frozen=True)
class ConstantParams:
    action: int = param(0, 0, None, doc="the action taken at every decision (its index)")


class Constant(MetaController):
    """Always the same action, whatever the state (a negative control)."""

    name = "constant"
    Params = ConstantParams
    roles: ClassVar[dict[str, str]] = {}

    def __init__(self, experts, params, rng, n_actions) -> None:  # type: ignore[no-untyped-def]
        super().__init__(experts, params, rng, n_actions)
        if params.action >= n_actions:
            from decision.errors import ParameterError

            raise ParameterError(
                f"meta.action={params.action} is not an action: the task has {n_actions} "
                f"(0..{n_actions - 1})"
            )
        self.probs = np.zeros(n_actions)
        self.probs[params.action] = 1.0

    def decide(self, state: int, consult: Consult) -> Decision:
        return Decision(self.params.action, OWN, 0.0, self.probs)


class Uniform(MetaController):
    """Each action with probability 1/|A|, whatever the state (a negative control)."""

    name = "uniform"
    roles: ClassVar[dict[str, str]] = {}

    def __init__(self, experts, params, rng, n_actions) -> None:  # type: ignore[no-untyped-def]
        super().__init__(experts, params, rng, n_actions)
        self.probs = np.full(n_actions, 1.0 / n_actions)

    def decide(self, state: int, consult: Consult) -> Decision:
        return Decision(int(self.rng.integers(self.n_actions)), OWN, 0.0, self.probs)
