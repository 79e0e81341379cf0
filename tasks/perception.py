"""Adapters from a task's :class:`StepResult` to the decision layer's states."""

from __future__ import annotations

import numpy as np

from decision.perception import MemoryPerception
from tasks.base import Perception, StepResult

__all__ = ["MEMORY_LENGTH", "DirectStates", "MemoryStates", "Perception"]

#: elements of each modality's memory (SPEC §5)
MEMORY_LENGTH = 8


class MemoryStates:
    """The conveyor's Perception Module: one 8-element memory per modality (SPEC §5)."""

    def __init__(
        self,
        modalities: tuple[str, ...],
        length: int = MEMORY_LENGTH,
        max_duration_ns: int = 100_000_000,
    ) -> None:
        self.memory = MemoryPerception(len(modalities), length, max_duration_ns)
        self.dims = [("modality:" + ",".join(modalities), len(modalities)), ("memory", length)]

    def reset(self, t_ns: int = 0) -> int:
        return self.memory.reset(t_ns)

    def observe(self, result: StepResult) -> int:
        k = result.perceived
        datum = result.perceptions[k] if k is not None else 0
        return self.memory.observe(k, datum, result.sense_time_ns, result.end_ns)

    def state_array(self) -> np.ndarray:
        """The memories, read-only (:meth:`MemoryPerception.memories_view`: the array kept
        for the state; the Gymnasium env's observation is a copy)."""
        return self.memory.memories_view()


class DirectStates:
    """For tasks whose perceptions already are the discrete state (e.g. lever pressing)."""

    def __init__(self) -> None:
        self.dims = [("state", 1)]
        self._state = 0

    def reset(self, t_ns: int = 0) -> int:
        self._state = 0
        return 0

    def observe(self, result: StepResult) -> int:
        self._state = int(result.perceptions[0])
        return self._state

    def state_array(self) -> np.ndarray:
        return np.array([self._state], dtype=np.uint8)
