"""The task contract shared by every backend (reference numpy, PyBullet, ROS).

A task is a world the decision layer acts in. It knows nothing of experts: it receives an
action index and the decision time that preceded it, advances its own simulated clock by
both, and returns what the robot perceived and the reward.

Sim time is kept in integer nanoseconds (the unit of ROS time) so that the same sequence of
actions always lands on exactly the same instants, whatever the platform.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol

from habitbench_errors import ConfigError

NS_PER_S = 1_000_000_000


def seconds_to_ns(seconds: float) -> int:
    """Convert seconds to integer nanoseconds (rounded), the sim clock's unit."""
    return int(round(seconds * NS_PER_S))


def timed_action(start_ns: int, decision_time_s: float, action_ns: int) -> tuple[int, int]:
    """``(action_start_ns, end_ns)`` of an action that lasts ``action_ns`` once the decision's
    latency has been charged to the clock: the world keeps time while the agent deliberates
    (the trial-based tasks' one timing rule)."""
    act_start = start_ns + seconds_to_ns(decision_time_s)
    return act_start, act_start + action_ns


@dataclass(slots=True)
class StepResult:
    """What one executed action produced (a value: made once a step and never changed; not
    frozen, whose every field set is a call, ~3x the cost of a plain one).

    Attributes:
        perceptions: one binary datum per perceptive modality, in the task's
            ``modalities`` order (e.g. ``(p_bs, p_bt)`` for the conveyor).
        perceived: index of the modality that produced a datum, or ``None`` when the action
            perceives nothing (Do Nothing).
        sense_time_ns: sim time of the perception (``None`` when nothing was perceived).
        reward: reward of the action.
        start_ns: sim time at which the decision began (before its latency).
        action_start_ns: sim time at which the action began (after the latency).
        end_ns: sim time at which the action ended.
        terminal: the episode ended with this action (trial-based tasks).
        info: backend-specific extras (blocks pushed, joint states, ...).
    """

    perceptions: tuple[int, ...]
    perceived: int | None
    sense_time_ns: int | None
    reward: float
    start_ns: int
    action_start_ns: int
    end_ns: int
    terminal: bool = False
    info: dict[str, Any] = field(default_factory=dict)


class Task(ABC):
    """A world with a discrete action set and a simulated clock.

    Subclasses implement :meth:`reset` and :meth:`step`. The decision layer never sees a
    task: the runner (or the ROS sim node) passes perceptions through a perception module.
    """

    #: action names, index = action id
    actions: tuple[str, ...] = ()
    #: perceptive modalities, in the order of :attr:`StepResult.perceptions`
    modalities: tuple[str, ...] = ()

    @abstractmethod
    def reset(self, seed: int | None = None) -> None:
        """Restore the initial world and set the clock to 0."""

    @abstractmethod
    def step(self, action: int, decision_time_s: float = 0.0) -> StepResult:
        """Let ``decision_time_s`` of sim time pass, then execute ``action``."""

    @property
    @abstractmethod
    def sim_time_ns(self) -> int:
        """Current sim time in nanoseconds."""

    @property
    def finished(self) -> bool:
        """True when the task has nothing left to do (e.g. after a trial-based task's last
        trial); the runner then stops before ``--decisions``."""
        return False

    def stats(self) -> dict[str, Any]:
        """Task counters for the run summary (e.g. blocks pushed and missed)."""
        return {}

    def set_parameter(self, name: str, value: float) -> None:
        """Change a world parameter mid-run (e.g. the belt speed at a speed shift)."""
        raise KeyError(f"task {type(self).__name__} has no parameter {name!r}")

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release resources (physics clients, files)."""

    def record_per_step(self, enabled: bool) -> None:  # noqa: B027 - optional hook
        """Whether per-physics-step data (joint states at a driver's rate) will be recorded;
        when not (``--record decisions``) a task may skip producing it. What the world does
        must not depend on it."""


# -- the task plugin contract --------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Change:
    """One scheduled change of a case: just before decision ``decision`` (0-based, counted
    from the episode's start), the task's parameter ``parameter`` takes ``value``
    (through :meth:`Task.set_parameter`)."""

    decision: int
    parameter: str
    value: Any


def no_changes(config: Any) -> tuple[Change, ...]:
    """The schedule of a case in which nothing changes during the run."""
    return ()


@dataclass(frozen=True)
class Case:
    """A named experimental condition of a task.

    Attributes:
        name: what ``--case`` takes.
        description: one line for ``--help`` and the docs.
        params: task settings the case implies (``--set task.X`` still overrides them), e.g.
            the lever press's training length.
        schedule: the changes during the run, computed from the task's config (so a user moves
            them with ``--set task.…``); the first one is "the shift" of a run's summary.
    """

    name: str
    description: str
    params: Mapping[str, Any] = field(default_factory=dict)
    schedule: Callable[[Any], tuple[Change, ...]] = no_changes


@dataclass(slots=True)
class TopicDatum:
    """One per-decision datum a task adds to the run's record, beyond the generic ones (a
    value, not frozen: a few are made every decision, see :class:`StepResult`).

    The recording layer turns it into a standard ROS message of type ``msgtype`` (``value``
    as that type's builder takes it, see ``recording.messages``); ``stamp`` says which instant
    of the step it belongs to: ``"done"`` (the action's end), ``"sensed"`` (its perception),
    or an int: its own instant, in ns relative to the action's end (<= 0; e.g. one joint-state
    sample of several a step carries).
    """

    topic: str
    msgtype: str
    value: Any
    stamp: str | int = "done"


@dataclass(frozen=True, slots=True)
class Column:
    """A per-decision column of a run read back from its bag, filled from one of the task's
    topics (a number datum, or the first ``width`` numbers of an array datum).

    Why the task declares it: the reader of bags is generic; which of a task's data an
    analysis takes as columns (and their shapes) is the task's to say.

    Attributes:
        name: the column's name in the run's record (``RunRecord.columns``).
        topic: the task's topic whose datum fills it (one of :attr:`TaskPlugin.topics`).
        width: 0: one float per decision (NaN where unknown); N: the first N values of the
            datum's array as integers (-1 where unknown), a ``(decisions, N)`` column.
    """

    name: str
    topic: str
    width: int = 0


@dataclass(frozen=True, slots=True)
class ObservationSpec:
    """The shape of a task's observation (the Perception Module's state array), which the
    Gymnasium env turns into a space: every element an integer in ``[0, high]``."""

    shape: tuple[int, ...]
    high: int = 1


class TaskPlugin(ABC):
    """What a task declares so that every driver (runner, ROS nodes, Gymnasium) can run it.

    Register a subclass under the entry-point group ``habitbench.tasks``; more backends of
    the same task register under ``habitbench.task_backends`` as ``TASK.BACKEND`` (the
    PyBullet world registers ``conveyor.bullet`` that way). Generic code never names a
    task's parameters: it asks the plugin.
    """

    #: the ``--task`` name
    name: ClassVar[str]
    #: one line for ``--help``
    description: ClassVar[str] = ""
    #: the frozen dataclass of the task's settings (``--set task.FIELD=VALUE``)
    Config: ClassVar[type]
    #: the task's cases, by name; the first is the default
    cases: ClassVar[Mapping[str, Case]]
    #: per-decision topics the task adds to the record: name -> ROS message type
    topics: ClassVar[Mapping[str, str]] = {}
    #: the columns a run's record read back from its bag takes from those topics
    columns: ClassVar[tuple[Column, ...]] = ()
    #: settings a controller takes on this task unless the user sets them (``--set``
    #: wins), e.g. keramati's published goal-directed expert on the lever press
    controller_defaults: ClassVar[Mapping[str, Mapping[str, str]]] = {}

    @abstractmethod
    def make_reference(self, config: Any, seed: int) -> Task:
        """The task's own backend (``reference``)."""

    @abstractmethod
    def make_perception(self, task: Task) -> Perception:
        """The Perception Module that turns this task's step results into states."""

    @abstractmethod
    def observation(self, config: Any) -> ObservationSpec:
        """The shape of :meth:`Perception.state_array` for a config."""

    def expand_settings(self, values: Mapping[str, Any]) -> dict[str, Any]:
        """The task's settings with any shorthand expanded (e.g. a named preset standing
        for several settings); called before they are converted and checked."""
        return dict(values)

    def reward_rate_bound(self, config: Any, after_change: bool) -> float | None:
        """The best reward per decision the task allows (before or after its case's first
        change), for metrics relative to it; None when the task does not say."""
        return None

    def config_after(self, case: Case, config: Any) -> Any:
        """The config as the world stands after the case's changes (each change's parameter
        set as a config field of that name; a frozen dataclass config)."""
        import dataclasses

        for change in case.schedule(config):
            config = dataclasses.replace(config, **{change.parameter: change.value})
        return config

    def summary_extras(self, task: Task) -> dict[str, Any]:
        """Fields the task adds to ``summary.json`` (e.g. blocks pushed and missed)."""
        return {}

    def record(self, result: StepResult, task: Task) -> tuple[TopicDatum, ...]:
        """The task's per-decision topics for one step, in publication order."""
        return ()

    def check_case(self, case: Case, config: Any, decisions: int | None) -> None:
        """Refuse a case whose changes fall outside a run of ``decisions`` decisions."""
        if decisions is None:
            return
        for change in case.schedule(config):
            if not 0 < change.decision < decisions:
                raise ConfigError(
                    f"case {case.name!r} changes {change.parameter} at decision "
                    f"{change.decision}, outside the run's {decisions} decisions "
                    "(set the decision with --set task.… or run more decisions)"
                )


class Perception(Protocol):
    """Turns step results into hashable states (the Perception Module)."""

    dims: list[tuple[str, int]]

    def reset(self, t_ns: int = 0) -> int: ...

    def observe(self, result: StepResult) -> int: ...

    def state_array(self) -> Any: ...
