"""``mb.budget_s`` under ``--time-model measured``: no sweep starts when the time left cannot
hold one more, as estimated from the sweeps so far (issue 13). A scripted process clock makes
the test exact: no timing of the real machine."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from decision.base import build_params
from decision.experts.flexible import FlexibleExpert, FlexibleParams
from decision.timing import TimeModel


@dataclass(frozen=True)
class ScriptedClock(TimeModel):
    """``measured``, but every reading of the process clock advances it by ``step_ns``."""

    step_ns: int = 30_000

    def now_ns(self) -> int:  # type: ignore[override]
        ticks = _TICKS.setdefault(id(self), [0])
        ticks[0] += 1
        return (ticks[0] - 1) * self.step_ns


_TICKS: dict[int, list[int]] = {}


def _expert(budget_s: float, clock: TimeModel) -> FlexibleExpert:
    prm = build_params(
        FlexibleParams,
        {"budget_s": budget_s, "tolerance": 1e-300, "max_sweeps": 200, "gamma": 0.999},
        "mb",
    )
    e = FlexibleExpert(3, prm, np.random.default_rng(0), clock)
    rng = np.random.default_rng(1)
    for _ in range(400):  # a chain with rewards: value iteration takes many sweeps
        s = int(rng.integers(20))
        e.learn(s, int(rng.integers(3)), float(s == 19), (s + 1) % 20)
    return e


def test_no_sweep_starts_that_the_estimate_says_would_overrun() -> None:
    """Each sweep costs 30 µs on the scripted clock, the budget is 100 µs. The plan reads the
    clock at its start (0) and before each sweep (30, 60, 90 µs): the first sweep is estimated
    at its modelled cost (< 40 µs here), the next ones at the 30 µs measured. Sweeps start at
    30 (30+est <= 100) and 60 (60+30 <= 100), not at 90 (90+30 > 100): two sweeps, the plan
    ending at 90 µs. The old loop checked only "time spent < budget" and started the first
    sweep unconditionally: four sweeps, ending at 120 µs."""
    clock = ScriptedClock("measured", 1.0)
    e = _expert(100e-6, clock)
    plan = e.plan(0)
    assert plan["sweeps"] == 2 and plan["converged"] == 0.0


def test_a_budget_below_one_sweep_gives_no_sweep_under_measured() -> None:
    """0.1 µs: even the modelled cost of one sweep (15 µs fixed) cannot fit; the old loop
    always ran the first sweep."""
    e = _expert(1e-7, TimeModel("measured", 1.0))
    assert e.plan(0)["sweeps"] == 0


def test_the_modelled_clock_is_unchanged_and_exact() -> None:
    """Modelled: the sweeps' modelled cost never exceeds the budget (the same rule as before)."""
    e = _expert(100e-6, TimeModel("modelled", 1.0))
    plan = e.plan(0)
    n = plan["sweeps"]
    fixed = 10e-6 + 0.05e-6 * plan["known"]
    per_sweep = (plan["modelled_s"] - fixed) / n
    assert n >= 1 and plan["modelled_s"] <= 100e-6 + 1e-18
    assert plan["modelled_s"] + per_sweep > 100e-6  # one more would not have fitted
