"""The conveyor's negative control, a meta-controller plugin the task registers.

A policy that ignores every input is the floor of a comparison and the control of a finding.
It lives apart from :mod:`tasks.conveyor` so that the PyBullet world, which implements that
task, never imports the decision layer.
"""

from __future__ import annotations

from dataclasses import dataclass

from decision.base import param
from decision.meta.oracle import Constant, ConstantParams
from tasks.conveyor import ACTIONS


@dataclass(frozen=True)
class AlwaysPushParams(ConstantParams):
    action: int = param(ACTIONS.index("PA"), 0, None, doc="the action taken (PushArm's index)")


class AlwaysPush(Constant):
    """The conveyor's negative control: PushArm at every decision, whatever is seen.

    With one-space zones a block stays in C_a longer than a PushArm lasts, so pushing all the
    time catches most blocks: a claim this policy satisfies does not need learning.
    """

    name = "always-push"
    Params = AlwaysPushParams
