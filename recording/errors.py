"""Errors of the recording layer."""

from habitbench_errors import HabitbenchError


class BagError(HabitbenchError):
    """A bag is missing, truncated, corrupt, or lacks the topics of a habitbench run."""


class IncompleteBag(BagError):
    """A readable bag that does not hold a whole run: incomplete, failed, with gaps, mixed
    controllers, or joined by position (its reader names which)."""


class WriteFailed(HabitbenchError):
    """A file could not be written (a full disk, a quota): the command stops with one line;
    what was written before is kept readable (a bag closed and indexed as far as it got, a
    JSON file's old version) and no partial temporary file is left behind."""
