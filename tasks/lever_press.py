"""Instrumental lever pressing (Keramati et al. 2011 §Results; ARBITRATION.md §2).

A second, tiny task: it shows that the decision layer knows nothing of conveyors, and it is
where the speed/accuracy criterion (``keramati``) was published.

States and actions (ids in brackets)::

    S0 [0] --pl--> S1 [1]               reward 0
    S0 [0] --em--> end of trial         reward 0   (the magazine is empty)
    S1 [1] --pl--> S1 [1]               reward 0   (pressing again delivers nothing more)
    S1 [1] --em--> end of trial         reward = food value (1, then 0 once devalued)

Every trial starts in S0 and ends when the animal enters the magazine (``em``), so a trial
is pl…pl-em or a bare em (with ``empty_magazine_ends_trial=false``, em in S0 stays in S0, as
in the published replication's code, and only S1+em ends a trial). The ARBITRATION sheet
fixes S0+pl→S1 and S1+em→reward, end; the other two transitions are ours (the sheet leaves
them open): entering the magazine always ends the trial, pressing in S1 changes nothing.
With them Q(S0, em) = 0 and Q(S0, pl) = γ·Q(S1, em), which gives the published
pre-devaluation p(pl) ≈ 0.6-0.7 under β = 1 (0.72 with γ = 0.95); with the replication's
em-in-S0 loop, Q(S0, em) = γ·Q(S0, pl) and p(pl) stays near 0.51.

Cases (``--case``): ``moderate`` = 100 trials, devaluation from trial 40; ``extensive`` =
300 trials, devaluation from trial 240 (trials numbered from 0). Devaluation sets the food
value to ``devalued_reward`` (0) for every later trial: the test phase is in devalued
conditions, the outcome is still delivered but worth nothing. The run ends after the last
trial (or at ``--decisions``, whichever comes first).

Each action lasts ``action_s`` (1 s) of sim time, Keramati's unit time step, so the
per-second reward rate R̄ of the criterion equals the printed per-step one.

:func:`trial_table` reads a run back from its bag's actions and experts, so that the
lever-press analysis works on live ROS bags too.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from tasks.base import (
    Case,
    ObservationSpec,
    Perception,
    StepResult,
    Task,
    TaskPlugin,
    seconds_to_ns,
)
from tasks.errors import ConfigError

ACTIONS: tuple[str, ...] = ("pl", "em")
PL, EM = 0, 1
S0, S1 = 0, 1

CASES: dict[str, dict[str, int]] = {
    "moderate": {"trials": 100, "devaluation_trial": 40},
    "extensive": {"trials": 300, "devaluation_trial": 240},
}


@dataclass(frozen=True)
class LeverPressConfig:
    """Parameters of the lever-press task (``--set task.FIELD=VALUE``)."""

    trials: int = 100
    devaluation_trial: int = 40
    reward: float = 1.0
    devalued_reward: float = 0.0
    action_s: float = 1.0
    empty_magazine_ends_trial: bool = True

    def validate(self) -> None:
        if self.trials <= 0:
            raise ConfigError(f"task.trials must be > 0, got {self.trials}")
        if not 0 <= self.devaluation_trial <= self.trials:
            raise ConfigError(
                f"task.devaluation_trial must lie in [0, {self.trials}], "
                f"got {self.devaluation_trial}"
            )
        if not self.action_s > 0:
            raise ConfigError(f"task.action_s must be > 0 s, got {self.action_s}")


class LeverPress(Task):
    """The two-state instrumental task, with outcome devaluation."""

    actions = ACTIONS
    modalities = ("state",)

    def __init__(self, config: LeverPressConfig | None = None) -> None:
        self.config = config or LeverPressConfig()
        self.config.validate()
        self._action_ns = seconds_to_ns(self.config.action_s)
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        self._t_ns = 0
        self.state = S0
        self.trial = 0
        self.presses = 0
        self.rewards_delivered = 0

    @property
    def sim_time_ns(self) -> int:
        return self._t_ns

    @property
    def devalued(self) -> bool:
        return self.trial >= self.config.devaluation_trial

    @property
    def finished(self) -> bool:
        return self.trial >= self.config.trials

    def step(self, action: int, decision_time_s: float = 0.0) -> StepResult:
        if action not in (PL, EM):
            raise ValueError(f"lever-press has actions 0 (pl) and 1 (em), got {action!r}")
        if self.finished:
            raise RuntimeError("all trials are done; reset the task")
        start = self._t_ns
        act_start = start + seconds_to_ns(decision_time_s)
        end = act_start + self._action_ns
        self._t_ns = end
        reward = 0.0
        terminal = action == EM
        if action == PL:
            self.presses += 1
            self.state = S1
        elif self.state == S0 and not self.config.empty_magazine_ends_trial:
            terminal = False
        else:
            if self.state == S1:
                reward = self.config.devalued_reward if self.devalued else self.config.reward
                self.rewards_delivered += 1
            self.trial += 1
            self.state = S0
        return StepResult(
            perceptions=(self.state,),
            perceived=0,
            sense_time_ns=end,
            reward=reward,
            start_ns=start,
            action_start_ns=act_start,
            end_ns=end,
            terminal=terminal,
            info={"trial": self.trial, "devalued": self.devalued},
        )

    def stats(self) -> dict[str, Any]:
        return {
            "trials_completed": self.trial,
            "presses": self.presses,
            "rewards_delivered": self.rewards_delivered,
            "config": asdict(self.config),
        }


@dataclass
class TrialTable:
    """Per-trial view of one run: what happened at the trial's first decision (in S0)."""

    first_action: np.ndarray  # action id at the start of each trial
    first_expert: list[str]  # who controlled that decision
    s1_expert: list[str]  # who controlled the first decision in S1 ("" if none)

    @property
    def trials(self) -> int:
        return len(self.first_action)


def trial_table(
    actions: list[str], experts: list[str], empty_magazine_ends_trial: bool = True
) -> TrialTable:
    """Split a lever-press run (per-decision action names and experts) into trials.

    The task is deterministic, so the states follow from the actions: a trial starts in S0,
    ``pl`` leads to S1, ``em`` ends the trial. That is all a bag needs to hold.
    """
    first_action: list[int] = []
    first_expert: list[str] = []
    s1_expert: list[str] = []
    state = None
    for a, e in zip(actions, experts, strict=True):
        if state is None:
            first_action.append(ACTIONS.index(a))
            first_expert.append(e)
            s1_expert.append("")
            state = S0
        elif state == S1 and not s1_expert[-1]:
            s1_expert[-1] = e
        if a == "pl":
            state = S1
        elif state == S1 or empty_magazine_ends_trial:
            state = None  # the trial is over
    return TrialTable(np.array(first_action, dtype=int), first_expert, s1_expert)


def control_shift_trial(tables: list[TrialTable], role: str = "mb", window: int = 10) -> int | None:
    """First trial from which, over ``window`` trials, fewer than half of the runs' trial
    starts were under ``role`` control (the population's shift to habit), or ``None``."""
    n = min(t.trials for t in tables)
    goal = np.array([[e == role for e in t.first_expert[:n]] for t in tables], dtype=float)
    share = goal.mean(axis=0)
    for k in range(0, n - window + 1):
        if share[k : k + window].mean() < 0.5:
            return k
    return None


def devaluation_report(
    tables: list[TrialTable], devaluation_trial: int, window: int = 20, settle: int = 5
) -> dict[str, float | int | None]:
    """The published readouts over runs of one case.

    ``p_pl_before``: share of trials started with a press over the ``window`` trials before
    devaluation; ``p_pl_after``: the same over ``window`` trials starting ``settle`` trials
    after it; ``mb_at_devaluation``: share of runs under goal-directed control at the start
    of the devaluation trial's neighbourhood (±5 trials); ``shift_trial``: see
    :func:`control_shift_trial`.
    """
    n = min(t.trials for t in tables)
    pl = np.array([t.first_action[:n] == PL for t in tables], dtype=float)
    goal = np.array([[e == "mb" for e in t.first_expert[:n]] for t in tables], dtype=float)
    d = devaluation_trial
    return {
        "runs": len(tables),
        "p_pl_before": float(pl[:, max(0, d - window) : d].mean()),
        "p_pl_after": float(pl[:, d + settle : d + settle + window].mean()),
        "mb_at_devaluation": float(goal[:, max(0, d - 5) : d + 5].mean()),
        "shift_trial": control_shift_trial(tables),
    }


class LeverPressTask(TaskPlugin):
    """Keramati et al. (2011)'s instrumental lever press, with outcome devaluation."""

    name = "lever-press"
    description = "press a lever, then collect food at the magazine; the food is devalued"
    Config = LeverPressConfig
    cases = {
        name: Case(
            name, f"{p['trials']} trials, devaluation from trial {p['devaluation_trial']}", params=p
        )
        for name, p in CASES.items()
    }

    def make_reference(self, config: LeverPressConfig, seed: int) -> Task:
        return LeverPress(config)

    def make_perception(self, task: Task) -> Perception:
        from tasks.perception import DirectStates

        return DirectStates()

    def observation(self, config: LeverPressConfig) -> ObservationSpec:
        return ObservationSpec((1,), S1)
