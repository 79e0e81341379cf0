"""Errors a user can fix. The CLI prints them as one line, without a traceback."""

from habitbench_errors import ConfigError, HabitbenchError

__all__ = ["ConfigError", "HabitbenchError", "Interrupted", "OutputExistsError", "RunFailed"]


class OutputExistsError(HabitbenchError):
    """The output directory is already used by another run; nothing was overwritten."""


class RunFailed(HabitbenchError):
    """A run stopped on a fault (e.g. a plugin that raised); its bag was closed."""


class Interrupted(BaseException):
    """SIGINT/SIGTERM stopped a batch; finished runs are kept and a rerun completes it.

    A ``BaseException``, like ``KeyboardInterrupt``: raised wherever the signal lands (in a
    plugin's code, too), it must not be taken for that code's error and recorded as a
    failed run.
    """

    def __init__(self, message: str, signum: int, *, runs_kept: bool = True) -> None:
        super().__init__(message)
        self.signum = signum
        #: a batch's finished runs are kept and a rerun completes it (the command line says
        #: so); False for a single run, whose message tells what its bag holds
        self.runs_kept = runs_kept
