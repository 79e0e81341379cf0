"""Errors of the PyBullet world that a user can fix (they print as one line in the CLI)."""

from habitbench_errors import ConfigError


class UrdfError(ConfigError):
    """A URDF file is missing or malformed; the message names the file."""


class WorldError(ConfigError):
    """The world cannot be built as configured (e.g. the arm cannot reach the arm zone)."""
