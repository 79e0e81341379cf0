"""The loop "decide → step → perceive → learn", written once for every driver.

The architecture of the paper, with time made explicit::

    decision = agent.decide(state)                     # experts think: costs sim time
    step = episode.step(decision.action, decision.latency_s)  # belt moves during both
    agent.learn(state, decision, step)                 # both experts learn, always
    record = episode.record(step, ...)                 # one DecisionRecord per decision

:class:`Episode` is the world half (task, Perception Module, the case's schedule, the
per-decision record, the summary); :class:`Agent` the decide half (the decision layer and
what it is told between decisions). The headless runner uses both; the ROS sim node the
world half; the ROS decide node the decide half; the Gymnasium env the world half. Nothing
here names a task's parameters: the task's plugin declares them.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from decision.base import Decision
from decision.controller import Controller
from decision.layer import DecisionLayer, check_reward, planning_time
from decision.timing import TimeModel
from habitbench.errors import HabitbenchError
from habitbench.loop.metrics import summarize
from recording import DecisionRecord
from tasks.base import Change, StepResult, TopicDatum
from tasks.registry import build_config, check_backend, get_case, get_task, make_task


@dataclass(slots=True)
class Step:
    """One executed decision, as the world saw it (a value, not frozen: see StepResult)."""

    start_ns: int  # sim time at which the decision began
    action: int
    state: np.ndarray  # the state array the decision was made in
    result: StepResult
    next_state: Hashable  # the Perception Module's state after the step

    @property
    def signals(self) -> dict[str, float]:
        """What the world tells the meta-controller before the next decision."""
        r = self.result
        step_s = (r.end_ns - r.start_ns) * 1e-9
        signals = r.info.get("signals")
        return {"step_s": step_s} if signals is None else {**signals, "step_s": step_s}


class Episode:
    """A task on a backend in one case: the world half of the loop.

    Args:
        task: a registered task name (entry point ``habitbench.tasks``).
        backend: ``reference`` or a registered backend of the task.
        case: one of the task's cases.
        settings: task settings (``--set task.X`` without the prefix), as text or values.
        seed: the world's seed.
        decisions: the run's length, to check the case's schedule against (None: open).
        images: record camera images (the task's ``sensor_msgs/Image`` data).
        backend_options: passed to a registered backend's constructor (e.g. ``gui``).
        per_step: per-physics-step data (joint states) will be recorded; False lets the
            task skip producing it (:meth:`tasks.base.Task.record_per_step`).
    """

    def __init__(
        self,
        task: str,
        backend: str,
        case: str,
        settings: Mapping[str, Any],
        seed: int,
        decisions: int | None = None,
        images: bool = True,
        backend_options: Mapping[str, Any] | None = None,
        per_step: bool = True,
    ) -> None:
        self.plugin = get_task(task)
        check_backend(task, backend)
        self.case = get_case(self.plugin, case)
        self.config = build_config(self.plugin, case, settings)
        self.plugin.check_case(self.case, self.config, decisions)
        changes: tuple[Change, ...] = self.case.schedule(self.config)
        self.schedule = {c.decision: c for c in changes}
        #: the decision of the case's first change ("the shift" of a summary), or None
        self.shift = min(self.schedule) if self.schedule else None
        self.seed = seed
        self.images = images
        self.name = f"task {task!r} ({backend} backend)"
        self.task = make_task(
            self.plugin, backend, self.config, seed, **dict(backend_options or {})
        )
        if not per_step:
            self.task.record_per_step(False)
        self.perception = self.plugin.make_perception(self.task)
        self.actions: tuple[str, ...] = tuple(self.task.actions)
        self.index = 0  # decisions in this episode: the schedule counts these

    def begin(self) -> Hashable:
        """Restore the world to t = 0 as configured; return the first state."""
        self.task.reset(self.seed)
        self.index = 0
        return self.perception.reset(self.task.sim_time_ns)

    def next_trial(self) -> Hashable:
        """After a terminal step (a trial-based task): a fresh start, the clock running on."""
        return self.perception.reset(self.task.sim_time_ns)

    def step(self, action: int, latency_s: float) -> Step:
        """Apply the case's change due now, then let ``latency_s`` pass and act."""
        change = self.schedule.get(self.index)
        if change is not None:
            self.task.set_parameter(change.parameter, change.value)
        start = self.task.sim_time_ns
        state = self.perception.state_array()
        action = int(action)
        result = self.task.step(action, latency_s)
        check_reward(result.reward, self.name, self.index)
        next_state = self.perception.observe(result)
        self.index += 1
        return Step(start, action, state, result, next_state)

    @property
    def finished(self) -> bool:
        return self.task.finished

    def task_data(self, step: Step) -> tuple[TopicDatum, ...]:
        """The task's own per-decision topics for the step (its plugin's ``record``)."""
        return self.plugin.record(step.result, self.task)

    def record(
        self,
        step: Step,
        expert: str,
        latency_s: float,
        expert_cost: Sequence[float],
        cost_label: str,
        stamp: Callable[[int], int] | None = None,
        task_data: Sequence[TopicDatum] | None = None,
        index: int = 0,
        episode: int = 0,
    ) -> DecisionRecord:
        """The step's per-decision record; ``stamp`` maps task time to published time (None:
        the same); ``index``: the decision's index in the run (what a reader joins by)."""
        r = step.result
        decided, acted, done, sensed = step.start_ns, r.action_start_ns, r.end_ns, r.sense_time_ns
        if stamp is not None:
            decided, acted, done = stamp(decided), stamp(acted), stamp(done)
            sensed = stamp(sensed) if sensed else 0
        return DecisionRecord(
            decided_ns=decided,
            action_ns=acted,
            done_ns=done,
            sensed_ns=sensed or 0,
            state=step.state,
            state_dims=self.perception.dims,
            expert=expert,
            latency_s=latency_s,
            expert_cost=expert_cost,
            cost_label=cost_label,
            action=self.actions[step.action],
            perceptions=r.perceptions,
            reward=r.reward,
            task_data=self.task_data(step) if task_data is None else task_data,
            images=self.images,
            index=index,
            episode=episode,
        )

    def summary(
        self,
        rewards: Sequence[float],
        experts: Sequence[str],
        latencies: Sequence[float],
        planning_s: float,
        sim_time_s: float,
        extra: Mapping[str, Any],
    ) -> dict[str, Any]:
        """``summary.json``'s fields: the generic metrics, the task's extras, ``extra``."""
        return summarize(
            np.asarray(rewards, dtype=float),
            list(experts),
            np.asarray(latencies, dtype=float),
            sim_time_s,
            None,
            self.shift,
            planning_s,
            extra={**self.plugin.summary_extras(self.task), **extra},
        )

    def close(self) -> None:
        self.task.close()


class Agent:
    """The decide half of the loop: a decision layer and what it is told between decisions."""

    def __init__(self, layer: DecisionLayer) -> None:
        self.layer = layer
        self.roles = sorted(layer.experts)
        self.cost_label = ",".join(self.roles)
        self.signals: dict[str, float] = {}
        self.planning_s = 0.0

    @classmethod
    def build(
        cls,
        controller: Controller,
        n_actions: int,
        seed: int,
        time_model: str,
        time_scale: float,
        timeout_s: float | None,
    ) -> Agent:
        """The agent of a resolved ``controller`` (:func:`habitbench.loop.config.resolve`)."""
        return cls(
            DecisionLayer.build(
                controller,
                n_actions,
                seed,
                time_model=TimeModel(time_model, time_scale),
                timeout_s=timeout_s,
            )
        )

    def decide(self, state: Hashable, signals: Mapping[str, float] | None = None) -> Decision:
        """The layer's decision in ``state``, the meta-controller told ``signals`` (None: what
        the last :meth:`learn` was told, in a dict of the agent's own that it replaces)."""
        return self.layer.decide(state, self.signals if signals is None else dict(signals))

    def costs(self, decision: Decision) -> list[float]:
        """Each role's deliberation time for the decision, −1 where it was not consulted."""
        consulted = decision.info.get("consulted", {})
        return [consulted.get(r, -1.0) for r in self.roles]

    def learn(
        self,
        state: Hashable,
        decision: Decision,
        reward: float,
        next_state: Hashable,
        terminal: bool,
        signals: Mapping[str, float] | None = None,
        source: str = "the task",
    ) -> None:
        """Both experts learn from the transition; a terminal one ends the trial. A
        non-finite reward is refused (:class:`~decision.errors.NonFiniteReward` naming
        ``source``), nothing learned."""
        self.layer.learn(
            state, int(decision.action), reward, next_state, terminal, decision, source
        )
        self.planning_s += planning_time(decision)
        self.signals = dict(signals or {})
        if terminal:
            self.layer.end_trial()


def config_of(spec: Mapping[str, Any]) -> Any:
    """The task config a recorded run used, rebuilt from the spec its bag holds (task, case
    and ``task.*`` settings) exactly as the run built it, so an analysis reads the run's
    settings the run's way (never a parse of its own)."""
    plugin = get_task(str(spec.get("task", "conveyor")))
    case = str(spec.get("case", next(iter(plugin.cases))))
    settings = {
        k.split(".", 1)[1]: v
        for k, v in dict(spec.get("sets") or {}).items()
        if k.startswith("task.")
    }
    return build_config(plugin, case, settings)


def shift_of(spec: Mapping[str, Any]) -> int | None:
    """The decision of a recorded run's first scheduled change ("the shift"), from the spec
    its bag holds, or None when its case changes nothing. Bags written before the cases
    moved into the tasks carry ``shift_decision``."""
    if "shift_decision" in spec:  # a bag of habitbench 0.1.0 before the task plugins
        return int(spec["shift_decision"]) if spec.get("case") == "speed-shift" else None
    try:
        plugin = get_task(str(spec.get("task", "conveyor")))
        case = get_case(plugin, str(spec.get("case", next(iter(plugin.cases)))))
        changes = case.schedule(config_of(spec))
    except HabitbenchError:  # an unknown task or case, or settings it refuses
        return None
    return min(c.decision for c in changes) if changes else None
