"""Tasks: worlds the decision layer acts in, behind one contract (:class:`Task`)."""

from tasks.base import NS_PER_S, StepResult, Task, seconds_to_ns

__all__ = ["NS_PER_S", "StepResult", "Task", "seconds_to_ns"]
