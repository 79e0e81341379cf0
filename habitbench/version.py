"""The version of habitbench, written into every run's record. A module of its own so that
the loop reads it without importing the package's face (which registers the Gymnasium envs,
and so imports the loop)."""

__version__ = "0.1.0"
