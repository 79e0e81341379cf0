"""Errors of the decision layer; they derive from the project's one root
(:class:`habitbench_errors.HabitbenchError`): an unknown plugin or a bad parameter is a
:class:`~habitbench_errors.ConfigError` as it is found, never converted."""

from habitbench_errors import ConfigError, HabitbenchError


class DecisionError(HabitbenchError):
    """Base class of decision-layer errors."""


class ParameterError(DecisionError, ConfigError):
    """A plugin parameter is unknown, of the wrong type, or out of its documented range."""


class PluginNotFound(DecisionError, ConfigError, LookupError):
    """No expert or meta-controller is registered under that name."""


class PluginFault(DecisionError, RuntimeError):
    """A plugin raised, hung, or returned something invalid. The message names it."""


class NonFiniteReward(DecisionError, ValueError):
    """A reward that is NaN or infinite reached the decision layer: it is refused, nothing
    is learned from it (one NaN would poison every Kalman value). The message names where it
    came from."""
