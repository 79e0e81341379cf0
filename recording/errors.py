"""Errors of the recording layer."""

from tasks.errors import HabitbenchError


class BagError(HabitbenchError):
    """A bag is missing, truncated, corrupt, or lacks the topics of a habitbench run."""
