"""Upper bounds of every numeric option, and why: what a run may cost in memory and time.

Each bound is checked where the option is parsed (one line, exit 2) and again where it is
used (:meth:`habitbench.loop.runner.RunSpec.validate`, the ROS nodes' options), before any work
or output starts. Values must be finite numbers.
"""

from __future__ import annotations

import math

from habitbench.errors import ConfigError

#: decisions of one run: a bag takes ~1.1 kB a decision (11 GB at the bound) and the runner
#: ~0.4 ms (about an hour): beyond that a run is a mistake, not an experiment
MAX_DECISIONS = 10_000_000
#: any timeout (a decision's wall-clock limit, the master's, a connection's): one day; the
#: timers behind them overflow on larger values
MAX_TIMEOUT_S = 86_400.0
#: sim seconds per modelled (or measured) second: a computer a million times slower
MAX_TIME_SCALE = 1e6
#: realtime: sim seconds per wall second (a 0.1 s action then lasts 10 µs of wall time)
MAX_RATE = 1e4
#: realtime: /clock messages per wall second
MAX_CLOCK_HZ = 1000.0
#: actions that may wait while one executes (the sim's queue)
MAX_QUEUE = 100_000
#: parallel runs of one command (processes or Ray tasks)
MAX_JOBS = 1024
#: seeds per controller and case of ``compare`` (each a whole run)
MAX_SEEDS = 100_000


def check_number(name: str, value: float, high: float, *, low: float = 0.0) -> float:
    """``value`` if it is a finite number in ``(low, high]``, else a ConfigError naming it."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"{name} must be a finite number, got {value!r}")
    if not low < value <= high:
        raise ConfigError(f"{name} must be > {low:g} and at most {high:g}, got {value!r}")
    return value


def check_count(name: str, value: int, high: int, *, low: int = 1) -> int:
    """``value`` if it is an integer in ``[low, high]``, else a ConfigError naming it."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{name} must be an integer, got {value!r}")
    if not low <= value <= high:
        raise ConfigError(f"{name} must be an integer from {low} to {high}, got {value}")
    return value
