"""The comparison's bar on constructed inputs (issue 12): per case against the best single
expert in that case, deliberation against MB alone, and "beats both" by a one-sided Welch
test."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import ttest_ind

from habitbench.comparison import check_bar, kept, markdown, tabulate, welch_greater


def _rows(values: dict[tuple[str, str], tuple[list[float], float]]):
    """Per (case, controller): window rewards per seed and a deliberation (same each seed)."""
    return {
        key: [
            {
                "window_reward": w,
                "slope_last15": w,
                "deciding_s": d,
                "deciding_share": 0.0,
                "planning_s": d,
                "mb_share": 0.0,
                "post_shift_250": math.nan,
                "loss_at_shift": math.nan,
            }
            for w in ws
        ]
        for key, (ws, d) in values.items()
    }


rng = np.random.default_rng(0)


def _seeds(mean: float, sd: float = 0.01, n: int = 20) -> list[float]:
    return list(mean + sd * rng.standard_normal(n))


def test_kept_is_the_ratio_for_a_positive_best_and_the_shortfall_for_a_negative_one():
    assert kept(0.19, 0.2) == pytest.approx(0.95)
    assert kept(-0.105, -0.1) == pytest.approx(0.95)  # 5 % worse than a negative best
    assert kept(-0.05, -0.1) == pytest.approx(1.5)  # better than the best single expert
    assert math.isnan(kept(0.1, 0.0))


def test_the_habit_alone_no_longer_meets_the_bar_when_a_change_needs_the_planner():
    rows = _rows(
        {
            ("regular", "mf"): (_seeds(0.18), 0.0001),
            ("regular", "mb"): (_seeds(0.10), 0.2),
            ("regular", "good"): (_seeds(0.175), 0.05),
            ("regular", "slow"): (_seeds(0.18), 0.15),
            ("devaluation", "mf"): (_seeds(-0.20), 0.0001),
            ("devaluation", "mb"): (_seeds(-0.05), 0.2),
            ("devaluation", "good"): (_seeds(-0.02), 0.09),
            ("devaluation", "slow"): (_seeds(-0.05), 0.2),
        }
    )
    table = tabulate(rows)
    v = check_bar(table, rows)
    # the best single expert is per case: MF on the regular belt, MB after devaluation
    assert v["good"]["cases"]["regular"]["best"] == "mf"
    assert v["good"]["cases"]["devaluation"]["best"] == "mb"
    means = {k: np.mean([r["window_reward"] for r in rs]) for k, rs in rows.items()}
    assert v["good"]["cases"]["regular"]["kept"] == pytest.approx(
        means[("regular", "good")] / means[("regular", "mf")]
    )
    assert v["good"]["cases"]["devaluation"]["kept"] == pytest.approx(
        1
        + (means[("devaluation", "good")] - means[("devaluation", "mb")])
        / abs(means[("devaluation", "mb")])
    )
    assert v["good"]["max_deliberation_vs_mb"] == pytest.approx(0.45)  # 0.09 / 0.2
    assert v["good"]["meets_bar"] is True
    assert v["good"]["beats_both_in"] == ["devaluation"]  # −0.02 > −0.05 > −0.20
    assert v["slow"]["meets_bar"] is False  # as good as the best, but 75 % / 100 % of MB's time
    assert v["slow"]["beats_both_in"] == []
    assert v["mf"]["meets_bar"] is False  # keeps −0.20 of MB's −0.05: far worse
    assert v["mf"]["single_expert"] and "p_vs_mb" not in v["mf"]["cases"]["regular"]
    text = markdown(table, v, "habitbench compare --constructed")
    assert text.splitlines()[0] == "Command: `habitbench compare --constructed`"
    good = [line for line in text.splitlines() if line.startswith("| good |")][-1]  # the bar
    assert " / 0.25 (p " in good and "0.45 **beats both** (p " in good
    assert good.endswith("| **yes** | devaluation |")
    assert "| (mf alone) |" in text and "regular (best: MF)" in text


def test_beats_both_is_the_one_sided_welch_test_against_each_single_expert():
    a, b = _seeds(0.105, 0.02), _seeds(0.1, 0.02)
    want = ttest_ind(a, b, equal_var=False, alternative="greater").pvalue
    assert welch_greater(a, b) == pytest.approx(want)
    # a mean above both that is not significant is not "beats both"
    rows = _rows(
        {
            ("regular", "mf"): (b, 0.0),
            ("regular", "mb"): (_seeds(0.05), 0.1),
            ("regular", "x"): (a, 0.01),
        }
    )
    v = check_bar(tabulate(rows), rows)["x"]["cases"]["regular"]
    assert v["p_vs_mf"] == pytest.approx(want) and want > 0.05
    assert v["beats_both"] is False


def test_without_both_single_experts_in_a_case_there_is_no_verdict():
    rows = _rows({("regular", "mf"): (_seeds(0.1), 0.0), ("regular", "x"): (_seeds(0.1), 0.0)})
    v = check_bar(tabulate(rows), rows)
    assert "meets_bar" not in v["x"]
