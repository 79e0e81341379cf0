"""A two-armed bandit for habitbench: one state, arms "left" and "right"; the good arm pays 1
with probability ``p_good``, the other with ``p_bad``; case ``reversal`` swaps them at
decision ``task.reversal_decision``."""

from dataclasses import dataclass

import numpy as np

from tasks.base import Case, Change, ObservationSpec, StepResult, Task, TaskPlugin
from tasks.perception import DirectStates

STEP_NS = 100_000_000  # every pull lasts 0.1 s of sim time


@dataclass(frozen=True)
class BanditConfig:
    p_good: float = 0.8
    p_bad: float = 0.2
    good_arm: int = 0  # 0 left, 1 right
    reversal_decision: int = 100


class Bandit(Task):
    actions = ("left", "right")
    modalities = ("state",)

    def __init__(self, config: BanditConfig, seed: int = 0) -> None:
        self.config = config
        self.reset(seed)

    def reset(self, seed: int | None = None) -> None:
        self.rng = np.random.default_rng(seed)
        self.good_arm, self.pulls, self._t = self.config.good_arm, [0, 0], 0

    @property
    def sim_time_ns(self) -> int:
        return self._t

    def step(self, action: int, decision_time_s: float = 0.0) -> StepResult:
        start, act = self._t, self._t + round(decision_time_s * 1e9)
        p = self.config.p_good if action == self.good_arm else self.config.p_bad
        reward = float(self.rng.random() < p)
        self.pulls[action] += 1
        self._t = act + STEP_NS
        return StepResult(
            (0,), 0, self._t, reward, start, act, self._t, info={"good_arm": self.good_arm}
        )

    def set_parameter(self, name: str, value: float) -> None:
        if name != "good_arm":
            raise KeyError(f"the bandit can change only good_arm, not {name!r}")
        self.good_arm = int(value)

    def stats(self) -> dict:
        return {"pulls_left": self.pulls[0], "pulls_right": self.pulls[1]}


def _reversal(cfg: BanditConfig) -> tuple[Change, ...]:
    return (Change(cfg.reversal_decision, "good_arm", 1 - cfg.good_arm),)


class BanditTask(TaskPlugin):
    name = "bandit"
    description = "a two-armed bandit whose good arm may swap"
    Config = BanditConfig
    cases = {
        "regular": Case("regular", "the good arm stays"),
        "reversal": Case("reversal", "the arms swap at task.reversal_decision", schedule=_reversal),
    }

    def make_reference(self, config: BanditConfig, seed: int) -> Task:
        return Bandit(config, seed)

    def make_perception(self, task: Task) -> DirectStates:
        return DirectStates()

    def observation(self, config: BanditConfig) -> ObservationSpec:
        return ObservationSpec((1,), 0)
