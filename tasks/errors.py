"""Errors a user can fix, shared by every layer above the decision layer.

They live at the lowest layer that raises them (a task refusing a config value), so the
PyBullet world, the recording and the orchestration raise the same classes and the command
line prints every one of them as one line, without a traceback.
"""


class HabitbenchError(Exception):
    """Base class of every error meant for the user rather than the developer."""


class ConfigError(HabitbenchError, ValueError):
    """An option, config value or parameter is invalid; the message says which and why."""
