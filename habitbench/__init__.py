"""habitbench: a benchmark for robots that share control between habits and planning."""

__version__ = "0.1.0"
