"""Time models: how much sim time a decision costs.

The belt keeps moving while an expert deliberates, so every decision's latency is charged to
sim time before its action executes. Three models:

* ``modelled`` (default, deterministic): the cost of the work an expert counted (Bellman
  backups, transition terms, sweeps, ...) times the constants below, times ``scale`` (1 by
  default: a slower computer is a larger scale).
* ``measured``: the process time the call really took on this machine, times ``scale``.
* ``none``: decisions are free; planning is still bounded in modelled units, so the
  algorithm is the same as under ``modelled`` and only the charge differs.

The constants were calibrated against the ``measured`` model of this implementation (numpy,
one core of the reference machine, see ``benchmarks/decision_speed.py``) and rounded, so that
``modelled`` is a deterministic stand-in for what the code really costs.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

TIME_MODELS = ("modelled", "measured", "none")

#: Modelled cost constants, seconds.
MF_DECISION_S = 4e-6  # one habitual decision: read a Q row, softmax, sample
MB_DECISION_S = 10e-6  # fixed overhead of a flexible decision (softmax, bookkeeping)
MB_FOCUS_PER_STATE_S = 0.05e-6  # entropy of visits and ranking, per known state
MB_SWEEP_S = 15e-6  # fixed overhead of one value-iteration sweep
MB_BACKUP_S = 0.05e-6  # one state-action backup (max with the reward, write)
MB_EDGE_S = 0.03e-6  # one transition term T(s,a,s')·V(s')


@dataclass(frozen=True)
class TimeModel:
    """Turns an expert's counted work or measured process time into sim seconds."""

    kind: str = "modelled"
    scale: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in TIME_MODELS:
            raise ValueError(f"unknown time model {self.kind!r}; choose one of {TIME_MODELS}")
        if not self.scale > 0:
            raise ValueError(f"time scale must be > 0, got {self.scale}")

    def charge(self, modelled_s: float, measured_ns: int) -> float:
        """Sim seconds charged for a call that modelled ``modelled_s`` and took ``measured_ns``.

        ``scale`` multiplies the charge under both clocks: under ``modelled`` it stands for a
        slower (or faster) computer, every counted unit of work costing ``scale`` times more.
        """
        if self.kind == "modelled":
            return modelled_s * self.scale
        if self.kind == "measured":
            return measured_ns * 1e-9 * self.scale
        return 0.0

    @property
    def modelled_scale(self) -> float:
        """What a unit of modelled work costs in sim time (budgets compare with this)."""
        return self.scale if self.kind == "modelled" else 1.0

    @property
    def bounds_in_measured_time(self) -> bool:
        """Whether planning budgets are enforced on the real process clock."""
        return self.kind == "measured"

    def real_budget_ns(self, budget_s: float) -> int:
        """Process-time nanoseconds allowed for a sim-time budget under ``measured``."""
        return int(budget_s / self.scale * 1e9)

    @staticmethod
    def now_ns() -> int:
        """The clock used by ``measured``: this process's CPU time."""
        return time.process_time_ns()
