"""The task contract shared by every backend (reference numpy, PyBullet, ROS).

A task is a world the decision layer acts in. It knows nothing of experts: it receives an
action index and the decision time that preceded it, advances its own simulated clock by
both, and returns what the robot perceived and the reward.

Sim time is kept in integer nanoseconds (the unit of ROS time) so that the same sequence of
actions always lands on exactly the same instants, whatever the platform.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any

NS_PER_S = 1_000_000_000


def seconds_to_ns(seconds: float) -> int:
    """Convert seconds to integer nanoseconds (rounded), the sim clock's unit."""
    return int(round(seconds * NS_PER_S))


@dataclass(frozen=True, slots=True)
class StepResult:
    """What one executed action produced.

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
