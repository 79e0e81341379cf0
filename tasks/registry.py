"""The tasks habitbench can run, and the backends that implement each."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from tasks.base import Task
from tasks.errors import ConfigError
from tasks.params import coerce_task_params
from tasks.perception import DirectStates, MemoryStates, Perception


@dataclass(frozen=True)
class TaskEntry:
    name: str
    backends: tuple[str, ...]
    cases: tuple[str, ...]
    make: Callable[[str, Mapping[str, Any], int], Task]
    make_perception: Callable[[Task], Perception]
    #: task parameters a case implies (``--set task.X`` still overrides them)
    case_params: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)


def _make_conveyor(backend: str, params: Mapping[str, Any], seed: int) -> Task:
    from tasks.conveyor import ConveyorConfig, ReferenceConveyor

    cfg = ConveyorConfig(**coerce_task_params(ConveyorConfig(), params))
    if backend == "reference":
        return ReferenceConveyor(cfg)
    if backend == "bullet":
        from bullet_sim.conveyor_world import BulletConveyor

        return BulletConveyor(cfg, seed=seed)
    raise ConfigError(f"conveyor has no backend {backend!r}; choose reference or bullet")


def _conveyor_perception(task: Task) -> Perception:
    return MemoryStates(task.modalities)


def _make_lever_press(backend: str, params: Mapping[str, Any], seed: int) -> Task:
    from tasks.lever_press import LeverPress, LeverPressConfig

    return LeverPress(LeverPressConfig(**coerce_task_params(LeverPressConfig(), params)))


def _lever_press_cases() -> dict[str, dict[str, int]]:
    from tasks.lever_press import CASES

    return CASES


TASKS: dict[str, TaskEntry] = {
    "conveyor": TaskEntry("conveyor", ("reference", "bullet"), ("regular", "speed-shift"),
                          _make_conveyor, _conveyor_perception),
    "lever-press": TaskEntry("lever-press", ("reference",), tuple(_lever_press_cases()),
                             _make_lever_press, lambda task: DirectStates(),
                             _lever_press_cases()),
}


def get_task(name: str) -> TaskEntry:
    try:
        return TASKS[name]
    except KeyError:
        raise ConfigError(f"unknown task {name!r}; choose one of {', '.join(TASKS)}") from None
