"""Run metrics, computed the same way from a live run and from a bag.

* ``slope_last15``: slope (reward per decision) of a least-squares line through the
  cumulative reward CR over the last 15 % of decisions: the paper's policy quality.
* ``slope_before_shift`` / ``slope_after_shift`` (speed-shift case): the same fit over a
  window of the same length just before / just after the shift decision.
* ``loss_at_shift`` = ``slope_before_shift − slope_after_shift``: how much reward per
  decision the change cost right after it happened (positive: the policy broke).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

WINDOW_FRACTION = 0.15


def window_length(decisions: int, fraction: float = WINDOW_FRACTION) -> int:
    """Decisions in a 15 % window (at least 2 so that a slope exists)."""
    return max(2, math.ceil(fraction * decisions - 1e-9))


def cr_slope(cumulative: np.ndarray, start: int, stop: int) -> float:
    """Least-squares slope of CR over decisions ``[start, stop)``."""
    start, stop = max(0, start), min(len(cumulative), stop)
    if stop - start < 2:
        return float("nan")
    x = np.arange(start, stop, dtype=float)
    y = cumulative[start:stop]
    xm = x - x.mean()
    return float((xm * (y - y.mean())).sum() / (xm * xm).sum())


def summarize(
    rewards: np.ndarray,
    experts: Sequence[str],
    latencies: np.ndarray,
    sim_time_s: float,
    blocks: tuple[int, int] | None,
    shift_decision: int | None,
    planning_time_s: float,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The ``summary.json`` fields of a run (see the README's table)."""
    n = len(rewards)
    cr = np.cumsum(rewards)
    w = window_length(n)
    roles, counts = np.unique(np.asarray(experts, dtype=object).astype(str), return_counts=True)
    deciding = float(np.sum(latencies))
    out: dict[str, Any] = {
        "decisions": n,
        "cumulative_reward": float(cr[-1]) if n else 0.0,
        "slope_last15": cr_slope(cr, n - w, n),
        "sim_time_s": sim_time_s,
        "deciding_time_s": deciding,
        "deciding_share": deciding / sim_time_s if sim_time_s > 0 else 0.0,
        "planning_time_s": planning_time_s,
        "expert_share": {str(r): int(c) / n for r, c in zip(roles, counts, strict=True)},
    }
    if blocks is not None:
        out["blocks_pushed"], out["blocks_missed"] = int(blocks[0]), int(blocks[1])
    if shift_decision is not None and 0 < shift_decision < n:
        before = cr_slope(cr, shift_decision - w, shift_decision)
        after = cr_slope(cr, shift_decision, shift_decision + w)
        out["shift_decision"] = shift_decision
        out["slope_before_shift"] = before
        out["slope_after_shift"] = after
        out["loss_at_shift"] = before - after
    if extra:
        out.update(extra)
    return out


def slope_over_time(rewards: np.ndarray, every: int = 70) -> tuple[np.ndarray, np.ndarray]:
    """Fig. 4b: CR slope in consecutive windows of ``every`` decisions (centre, slope)."""
    cr = np.cumsum(rewards)
    starts = np.arange(0, len(cr) - every + 1, every)
    return starts + every / 2, np.array([cr_slope(cr, int(s), int(s) + every) for s in starts])
