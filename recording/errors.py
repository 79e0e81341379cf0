"""Errors of the recording layer."""

from tasks.errors import HabitbenchError


class BagError(HabitbenchError):
    """A bag is missing, truncated, corrupt, or lacks the topics of a habitbench run."""


class IncompleteBag(BagError):
    """A readable bag that does not hold a whole run: incomplete, failed, with gaps, mixed
    controllers, or joined by position (its reader names which)."""
