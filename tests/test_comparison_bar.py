"""The comparison's bar on constructed inputs (issue 12, tests made paired and corrected by
the verdicts issue): per case against the best single expert in that case, deliberation
against MB alone, non-inferiority and "beats both" by paired one-sided t-tests."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import ttest_rel

from habitbench.studies.comparison import check_bar, kept, markdown, paired_greater, tabulate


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
    mf = _seeds(0.18)
    rows = _rows(
        {
            ("regular", "mf"): (mf, 0.0001),
            ("regular", "mb"): (_seeds(0.10), 0.2),
            # MF's own runs, 0.005 lower give or take 0.001 (paired by seed)
            ("regular", "good"): (
                [x - 0.005 + 0.001 * e for x, e in zip(mf, _seeds(0.0, 1.0), strict=True)],
                0.05,
            ),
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
    bar, beats = [line for line in text.splitlines() if line.startswith("| good |")][-2:]
    assert " / 0.25 / – / " in bar and " / 0.45 / – / " in bar and " ✓" in bar
    assert bar.endswith("| **yes** |")
    assert beats.startswith("| good | ") and beats.count("**") == 2  # devaluation only
    assert "| (mf alone) |" in text and "regular (best: MF)" in text


def test_beats_both_is_the_paired_one_sided_test_against_each_single_expert():
    a, b = _seeds(0.105, 0.02), _seeds(0.1, 0.02)
    want = ttest_rel(a, b, alternative="greater").pvalue
    assert paired_greater(np.array(a), np.array(b)) == pytest.approx(want)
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
