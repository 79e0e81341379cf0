"""Instrumental lever pressing (Keramati et al. 2011 §Results; ARBITRATION.md §2), as the
published replication runs it.

States and actions (ids in brackets), the replication's MDP (``mdp=replication``, the
default; public repository ``gviejo/Gohal``, ``run/Keramati/ReScience/exp1.py``)::

    S0 [0] --pl--> S1 [1]     reward 0
    S0 [0] --em--> S0         reward 0
    S1 [1] --pl--> S0         reward 0
    S1 [1] --em--> S0         reward = the food's value; the trial ends

The task **continues**: a trial ends after S1 + em, but no state is terminal, so the values
bootstrap from S0 across trials (every step's ``terminal`` is False; ``info["trial"]``
counts the trials). ``mdp=episodic`` is the earlier reading of this project (S1 + pl stays
in S1, S1 + em ends the trial as a terminal step, and S0 + em ends it too unless
``empty_magazine_ends_trial=false``); it is kept for the earlier results.

The food's value per trial (trials numbered from 0), the replication's schedule::

    trials [0, d)          reward            (1)
    trials [d, d + k)      devalued_reward   (−1: devaluation)
    trials [d + k, ...)    extinction_reward (0: the test, in extinction)

Cases (``--case``): ``moderate`` = 100 trials, d = 39, k = 2 (the loop's 39 training trials,
2 devalued, 59 in extinction); ``extensive`` = 350 trials, d = 239, k = 1. The run ends
after the last trial (or at ``--decisions``, whichever comes first).

After every step the task states the food's current value, ``cfg.food(trial)`` of the
trial now under way, as the signal ``outcome_value``: the published replication's
goal-directed value reads the task's reward table (``rewards[0]``, set at the schedule's
trials) rather than learning it, and the ``tree`` expert reads this signal the same way
(its ``reward_source=task``), so it knows the devaluation at the first decision of the
first devalued trial.

Each action lasts ``action_s`` (1 s) of sim time, Keramati's unit time step, so the
per-second reward rate R̄ of the criterion equals the printed per-step one.

:func:`trial_table` reads a run back from its bag's actions and experts, so that the
lever-press analysis works on live ROS bags too.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any, ClassVar

import numpy as np

from habitbench_errors import ConfigError
from tasks.base import (
    Case,
    ObservationSpec,
    Perception,
    StepResult,
    Task,
    TaskPlugin,
    seconds_to_ns,
    timed_action,
)

ACTIONS: tuple[str, ...] = ("pl", "em")
PL, EM = 0, 1
S0, S1 = 0, 1

CASES: dict[str, dict[str, int]] = {
    "moderate": {"trials": 100, "devaluation_trial": 39, "devalued_trials": 2},
    "extensive": {"trials": 350, "devaluation_trial": 239, "devalued_trials": 1},
}
MDPS = ("replication", "episodic")


@dataclass(frozen=True)
class LeverPressConfig:
    """Parameters of the lever-press task (``--set task.FIELD=VALUE``)."""

    trials: int = 100
    devaluation_trial: int = 39
    devalued_trials: int = 2
    reward: float = 1.0
    devalued_reward: float = -1.0
    extinction_reward: float = 0.0
    action_s: float = 1.0
    mdp: str = "replication"
    empty_magazine_ends_trial: bool = True

    def validate(self) -> None:
        if self.trials <= 0:
            raise ConfigError(f"task.trials must be > 0, got {self.trials}")
        if not 0 <= self.devaluation_trial <= self.trials:
            raise ConfigError(
                f"task.devaluation_trial must lie in [0, {self.trials}], "
                f"got {self.devaluation_trial}"
            )
        if self.devalued_trials < 0:
            raise ConfigError(f"task.devalued_trials must be >= 0, got {self.devalued_trials}")
        if not self.action_s > 0:
            raise ConfigError(f"task.action_s must be > 0 s, got {self.action_s}")
        if self.mdp not in MDPS:
            raise ConfigError(f"task.mdp must be one of {', '.join(MDPS)}, got {self.mdp!r}")

    def food(self, trial: int) -> float:
        """The food's value in ``trial`` (the schedule of the module docstring)."""
        if trial < self.devaluation_trial:
            return self.reward
        if trial < self.devaluation_trial + self.devalued_trials:
            return self.devalued_reward
        return self.extinction_reward


class LeverPress(Task):
    """The two-state instrumental task, with outcome devaluation then extinction."""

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
        act_start, end = timed_action(start, decision_time_s, self._action_ns)
        self._t_ns = end
        cfg = self.config
        reward = 0.0
        terminal = False
        food = cfg.food(self.trial)
        if action == PL:
            self.presses += 1
            # the replication: a second press leaves S1 (every pair but S0 + pl leads to S0)
            self.state = S0 if (self.state == S1 and cfg.mdp == "replication") else S1
        elif self.state == S1:
            reward = food
            self.rewards_delivered += 1
            self.trial += 1
            self.state = S0
            terminal = cfg.mdp == "episodic"  # the replication continues: no terminal state
        elif cfg.mdp == "episodic" and cfg.empty_magazine_ends_trial:
            self.trial += 1  # the earlier reading: an empty magazine ends the trial
            terminal = True
        return StepResult(
            perceptions=(self.state,),
            perceived=0,
            sense_time_ns=end,
            reward=reward,
            start_ns=start,
            action_start_ns=act_start,
            end_ns=end,
            terminal=terminal,
            info={
                "trial": self.trial,
                "devalued": self.devalued,
                # what the goal-directed system is told (the replication's reward table):
                # the food's value in the trial now under way
                "signals": {"outcome_value": cfg.food(self.trial)},
            },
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
    actions: list[str],
    experts: list[str],
    empty_magazine_ends_trial: bool = True,
    mdp: str = "episodic",
) -> TrialTable:
    """Split a lever-press run (per-decision action names and experts) into trials.

    The task is deterministic, so the states follow from the actions (``mdp`` and
    ``empty_magazine_ends_trial`` as the run's config says): a trial starts in S0, ``pl``
    in S0 leads to S1, ``em`` in S1 ends the trial; in the replication's MDP ``pl`` in S1
    leads back to S0 and ``em`` in S0 stays there. That is all a bag needs to hold.
    """
    first_action: list[int] = []
    first_expert: list[str] = []
    s1_expert: list[str] = []
    state = None
    replication = mdp == "replication"
    for a, e in zip(actions, experts, strict=True):
        if state is None:
            first_action.append(ACTIONS.index(a))
            first_expert.append(e)
            s1_expert.append("")
            state = S0
        elif state == S1 and not s1_expert[-1]:
            s1_expert[-1] = e
        if a == "pl":
            state = S0 if (state == S1 and replication) else S1
        elif state == S1 or (empty_magazine_ends_trial and not replication):
            state = None  # the trial is over
    return TrialTable(np.array(first_action, dtype=int), first_expert, s1_expert)


def trial_table_of(actions: list[str], experts: list[str], config: LeverPressConfig) -> TrialTable:
    """:func:`trial_table` under a run's own config."""
    return trial_table(actions, experts, config.empty_magazine_ends_trial, config.mdp)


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
    tables: list[TrialTable],
    devaluation_trial: int,
    devalued_trials: int = 0,
    window: int = 10,
    before_window: int = 20,
) -> dict[str, Any]:
    """The published readouts over runs of one case.

    ``p_pl_before``: share of trials started with a press over the ``before_window`` trials
    before devaluation; ``p_pl_after``: the same over the ``window`` trials of the test, in
    extinction, from the first trial after the devalued ones, and ``p_pl_after_per_run``
    (the study tests it against indifference: :func:`habitbench.studies.lever_press.abandonment`);
    ``mb_at_devaluation``: share of trial starts under
    goal-directed control within ±5 trials of the devaluation; ``shift_trial``: see
    :func:`control_shift_trial`.
    """
    n = min(t.trials for t in tables)
    pl = np.array([t.first_action[:n] == PL for t in tables], dtype=float)
    goal = np.array([[e == "mb" for e in t.first_expert[:n]] for t in tables], dtype=float)
    d = devaluation_trial
    test = d + devalued_trials
    after = pl[:, test : test + window].mean(axis=1)
    return {
        "runs": len(tables),
        "p_pl_before": float(pl[:, max(0, d - before_window) : d].mean()),
        "p_pl_after": float(after.mean()),
        "p_pl_after_per_run": [float(x) for x in after],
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
            name,
            f"{p['trials']} trials, food worth -1 in trials {p['devaluation_trial']}.."
            f"{p['devaluation_trial'] + p['devalued_trials'] - 1}, then extinction",
            params=p,
        )
        for name, p in CASES.items()
    }
    #: none: the lever press records no topic of its own (the generic columns tell its run)
    columns = ()

    #: keramati as published on this task: the depth-3 tree as its goal-directed expert, τ
    #: as the replication computes it (the running mean of 0.08 s x the exploration cost of
    #: each (state, action) taken: 8, 12, 12, 0 for S0+pl, S0+em, S1+pl, S1+em) and its
    #: reward-rate rule
    controller_defaults: ClassVar[Mapping[str, Mapping[str, str]]] = {
        "keramati": {
            "roles.mb": "tree",
            "meta.tau_source": "replication",
            "meta.tau_weights": "8,12,12,0",
            "meta.rate_rule": "replication",
        }
    }

    def make_reference(self, config: LeverPressConfig, seed: int) -> Task:
        return LeverPress(config)

    def make_perception(self, task: Task) -> Perception:
        from tasks.perception import DirectStates

        return DirectStates()

    def observation(self, config: LeverPressConfig) -> ObservationSpec:
        return ObservationSpec((1,), S1)
