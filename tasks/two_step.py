"""The two-step task of Daw, Gershman, Seymour, Dayan & Dolan (2011), ARBITRATION.md §7.

The field's standard task for telling model-based from model-free control apart. States and
actions (ids in brackets)::

    stage 1   S0 [0] --a0--> S1 [1] with p = common (0.7), S2 [2] with 1 − p (rare)
              S0 [0] --a1--> S2 [2] with p = common (0.7), S1 [1] with 1 − p (rare)
    stage 2   S1, S2 --a0/a1--> reward 1 with probability p(state, action), else 0;
              the trial ends (a terminal step) and the next one starts in S0

**Decisions and trials.** A trial is two decisions: the first-stage choice in S0 (reward 0)
then the second-stage choice in S1 or S2, whose step is terminal. A run of ``trials`` trials
(201 by default, as the original) is ``2·trials`` decisions; the run ends after the last
trial (or at ``--decisions``, whichever comes first).

**Reward probabilities.** The four second-stage probabilities start uniform in
[``p_min``, ``p_max``] (our choice: the original's starting values are not restated in
ARBITRATION.md) and, after every trial, each takes an independent Gaussian step of sd
``drift_sd`` (0.025), reflected at the bounds (0.25, 0.75): ``p > p_max`` becomes
``2·p_max − p``, ``p < p_min`` becomes ``2·p_min − p``, until it lies inside.

**Seeding.** The world's random numbers come from its own streams, seeded by the run's seed
(through a seed sequence tagged for this task, so they are never the decision layer's
streams): the drift path, and one uniform number per trial for the transition and one for
the reward, all drawn at reset. The world is therefore the same for every controller on a
seed (common random numbers): only the choices differ.

**Perception.** The state is the stage's state id (S0, S1, S2), perceived directly
(:class:`tasks.perception.DirectStates`); experts learn them as any other states. The
habitual (MF) expert learns Q(S0, a) by TD bootstrapping from max Q(S1/S2, ·) (it has no
eligibility trace); the flexible (MB) expert learns T(S0, a, ·) and R(S1/S2, a).

**Time.** Each action lasts ``action_s`` (1 s) of sim time, after the decision's latency,
which is charged to the clock as on the belt. Nothing in the task depends on the time (the
original's 2 s choice deadline is not modelled): deliberation costs only the clock and the
cost a criterion weighs.

**Record.** Every decision publishes :data:`TRIAL_TOPIC` (``std_msgs/UInt32MultiArray``,
``trial,stage,first_choice,second_state,common,rewarded``; at stage 1 ``rewarded`` is 0)
and :data:`PROBS_TOPIC` (the four reward probabilities of the trial under way); both are
copied into the decision record, so :func:`trials_of_records` reads the signature's inputs
from any bag, live ones included.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from habitbench_errors import ConfigError
from tasks.base import (
    Case,
    ObservationSpec,
    Perception,
    StepResult,
    Task,
    TaskPlugin,
    TopicDatum,
    seconds_to_ns,
    timed_action,
)

ACTIONS: tuple[str, ...] = ("a0", "a1")
S0, S1, S2 = 0, 1, 2
#: per decision: trial, stage, first-stage choice, second-stage state, common, rewarded
TRIAL_TOPIC = "/habitbench/two_step/trial"
TRIAL_FIELDS = "trial,stage,first_choice,second_state,common,rewarded"
#: per decision: the reward probabilities of (S1,a0), (S1,a1), (S2,a0), (S2,a1)
PROBS_TOPIC = "/habitbench/two_step/reward_probs"
_UINT32S = "std_msgs/msg/UInt32MultiArray"
_FLOAT64S = "std_msgs/msg/Float64MultiArray"
#: tags the task's seed sequence, so its streams differ from the decision layer's
_SEED_TAG = 0x74776F  # "two"

CASES: dict[str, dict[str, int]] = {"regular": {"trials": 201}, "long": {"trials": 1000}}


@dataclass(frozen=True)
class TwoStepConfig:
    """Parameters of the two-step task (``--set task.FIELD=VALUE``)."""

    trials: int = 201
    common: float = 0.7
    drift_sd: float = 0.025
    p_min: float = 0.25
    p_max: float = 0.75
    reward: float = 1.0
    action_s: float = 1.0

    def validate(self) -> None:
        if self.trials <= 0:
            raise ConfigError(f"task.trials must be > 0, got {self.trials}")
        if not 0.5 <= self.common <= 1.0:
            raise ConfigError(f"task.common must lie in [0.5, 1], got {self.common}")
        if self.drift_sd < 0:
            raise ConfigError(f"task.drift_sd must be >= 0, got {self.drift_sd}")
        if not 0.0 <= self.p_min < self.p_max <= 1.0:
            raise ConfigError(
                f"task.p_min and task.p_max need 0 <= p_min < p_max <= 1, "
                f"got {self.p_min}, {self.p_max}"
            )
        if not self.action_s > 0:
            raise ConfigError(f"task.action_s must be > 0 s, got {self.action_s}")


def reflect(p: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """``p`` reflected into [lo, hi] (as often as needed: a step larger than the interval
    would need more than one reflection)."""
    p = np.array(p, dtype=float)
    while True:
        above, below = p > hi, p < lo
        if not (above.any() or below.any()):
            return p
        p[above] = 2 * hi - p[above]
        p[below] = 2 * lo - p[below]


def drift_path(config: TwoStepConfig, rng: np.random.Generator) -> np.ndarray:
    """The reward probabilities of every trial, shape ``(trials, 4)``: a uniform start in
    [p_min, p_max], then a reflected Gaussian walk of sd ``drift_sd`` per trial."""
    path = np.empty((config.trials, 4))
    p = rng.uniform(config.p_min, config.p_max, 4)
    steps = rng.normal(0.0, config.drift_sd, (config.trials, 4))
    for t in range(config.trials):
        path[t] = p
        p = reflect(p + steps[t], config.p_min, config.p_max)
    return path


def common_state(first_choice: int) -> int:
    """The second-stage state a first-stage action leads to commonly (a0 → S1, a1 → S2)."""
    return S1 + first_choice


class TwoStep(Task):
    """Two stages, a 0.7/0.3 transition, four drifting reward probabilities."""

    actions = ACTIONS
    modalities = ("state",)

    def __init__(self, config: TwoStepConfig | None = None, seed: int = 0) -> None:
        self.config = config or TwoStepConfig()
        self.config.validate()
        self._action_ns = seconds_to_ns(self.config.action_s)
        self.reset(seed)

    def reset(self, seed: int | None = None) -> None:
        self.seed = 0 if seed is None else int(seed)
        cfg = self.config
        drift, transit, pay = (
            np.random.default_rng(s)
            for s in np.random.SeedSequence([_SEED_TAG, self.seed]).spawn(3)
        )
        self.probs = drift_path(cfg, drift)
        self._u_transition = transit.random(cfg.trials)
        self._u_reward = pay.random(cfg.trials)
        self._t_ns = 0
        self.state = S0
        self.trial = 0
        self.first_choice = 0
        self.common = False
        self.rewards = 0
        self.commons = 0

    @property
    def sim_time_ns(self) -> int:
        return self._t_ns

    @property
    def finished(self) -> bool:
        return self.trial >= self.config.trials

    def reward_probs(self) -> np.ndarray:
        """The four reward probabilities of the trial under way (the last one's when done)."""
        return self.probs[min(self.trial, self.config.trials - 1)]

    def step(self, action: int, decision_time_s: float = 0.0) -> StepResult:
        if action not in (0, 1):
            raise ValueError(f"two-step has actions 0 (a0) and 1 (a1), got {action!r}")
        if self.finished:
            raise RuntimeError("all trials are done; reset the task")
        start = self._t_ns
        act_start, end = timed_action(start, decision_time_s, self._action_ns)
        self._t_ns = end
        t = self.trial
        stage = 1 if self.state == S0 else 2
        reward = 0.0
        terminal = False
        rewarded = False
        if stage == 1:
            self.first_choice = action
            self.common = bool(self._u_transition[t] < self.config.common)
            self.commons += self.common
            target = common_state(action)
            self.state = target if self.common else (S1 + S2) - target
            second = self.state
        else:
            second = self.state
            p = self.probs[t, 2 * (self.state - S1) + action]
            rewarded = bool(self._u_reward[t] < p)
            reward = self.config.reward if rewarded else 0.0
            self.rewards += rewarded
            self.state = S0
            self.trial += 1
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
                "trial": t,
                "stage": stage,
                "first_choice": self.first_choice,
                "second_state": second,
                "common": self.common,
                "rewarded": rewarded,
                "reward_probs": tuple(float(x) for x in self.probs[t]),
            },
        )

    def stats(self) -> dict[str, Any]:
        return {
            "trials_completed": self.trial,
            "rewards": self.rewards,
            "common_transitions": self.commons,
            "config": asdict(self.config),
        }


@dataclass
class TwoStepTrials:
    """One run's trials: what the signature reads (one entry per completed trial)."""

    first_choice: np.ndarray  # 0/1
    common: np.ndarray  # bool
    rewarded: np.ndarray  # bool
    first_expert: list[str]  # who controlled the first-stage decision

    @property
    def trials(self) -> int:
        return len(self.first_choice)


def trials_of_records(records: Iterable[Mapping[str, Any]]) -> TwoStepTrials:
    """A run's trials from its decision records (the JSON of ``/habitbench/decision``, each
    with the task's :data:`TRIAL_TOPIC` datum): the stage-2 rows hold each trial's
    first-stage choice, transition and reward; the stage-1 rows who chose."""
    choice: list[int] = []
    common: list[bool] = []
    rewarded: list[bool] = []
    experts: dict[int, str] = {}
    for rec in records:
        trial, stage, first, _second, com, rew = rec["task"][TRIAL_TOPIC]
        if stage == 1:
            experts[trial] = str(rec.get("expert", ""))
        else:
            choice.append(first)
            common.append(bool(com))
            rewarded.append(bool(rew))
    return TwoStepTrials(
        np.array(choice, dtype=int),
        np.array(common, dtype=bool),
        np.array(rewarded, dtype=bool),
        [experts.get(t, "") for t in range(len(choice))],
    )


class TwoStepTask(TaskPlugin):
    """Daw et al. (2011)'s two-step task: MB and MF control leave different signatures."""

    name = "two-step"
    description = "two stages, 0.7/0.3 transitions, four drifting reward probabilities"
    Config = TwoStepConfig
    cases = {
        "regular": Case("regular", "201 trials, as Daw et al. 2011", params=CASES["regular"]),
        "long": Case("long", "1000 trials (the signature's power)", params=CASES["long"]),
    }
    topics = {TRIAL_TOPIC: _UINT32S, PROBS_TOPIC: _FLOAT64S}
    #: none: a trial's fields are read from the decision records (:func:`trials_of_records`)
    columns = ()

    def make_reference(self, config: TwoStepConfig, seed: int) -> Task:
        return TwoStep(config, seed)

    def make_perception(self, task: Task) -> Perception:
        from tasks.perception import DirectStates

        return DirectStates()

    def observation(self, config: TwoStepConfig) -> ObservationSpec:
        return ObservationSpec((1,), S2)

    def reward_rate_bound(self, config: TwoStepConfig, after_change: bool) -> float | None:
        return config.reward * config.p_max / 2  # at best p_max per trial of two decisions

    def summary_extras(self, task: Task) -> dict[str, Any]:
        stats = task.stats()
        return {
            "trials_completed": int(stats["trials_completed"]),
            "rewards": int(stats["rewards"]),
        }

    def record(self, result: StepResult, task: Task) -> tuple[TopicDatum, ...]:
        i = result.info
        fields = (
            i["trial"],
            i["stage"],
            i["first_choice"],
            i["second_state"],
            int(i["common"]),
            int(i["rewarded"]),
        )
        return (
            TopicDatum(TRIAL_TOPIC, _UINT32S, (fields, TRIAL_FIELDS)),
            TopicDatum(PROBS_TOPIC, _FLOAT64S, (i["reward_probs"], "s1a0,s1a1,s2a0,s2a1")),
        )
