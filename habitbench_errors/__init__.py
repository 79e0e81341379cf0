"""The one error root of the project, below every layer.

Every layer's errors derive from :class:`HabitbenchError`: the decision layer's
(:mod:`decision.errors`), the tasks', the PyBullet world's (:mod:`bullet_sim.errors`), the
recording's (:mod:`recording.errors`) and the orchestration's (:mod:`habitbench.errors`).
So the command line prints any of them as one line and no layer converts another's errors
into its own: a bad ``mf.alpha`` is a :class:`ConfigError` where the decision layer finds it.
It is a package of its own, not a module of ``decision/``, because the PyBullet world never
imports the decision layer.
"""

__all__ = ["ConfigError", "HabitbenchError"]


class HabitbenchError(Exception):
    """Base class of every error meant for the user rather than the developer."""


class ConfigError(HabitbenchError, ValueError):
    """An option, config value or parameter is invalid; the message says which and why."""
