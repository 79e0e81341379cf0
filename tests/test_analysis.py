"""Analysis from bags: statistics against hand-computed values, claims, figures, bag reading."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from habitbench.analysis.findings import evaluate_findings
from habitbench.analysis.runs import RunResult, find_bags, read_record, read_records
from habitbench.analysis.stats import (
    alike,
    describe,
    greater,
    mean_curve,
    mean_positive,
    more_spread,
    unchanged,
)
from habitbench.loop.runner import RunSpec, run
from habitbench.reports import plots
from habitbench.studies.comparison import comparison_row
from habitbench.studies.protocol import SearchRow, grid_points, point_name, rank_search
from recording import read_run


def fake(controller: str, case: str, **summary: float) -> RunResult:
    """A result with the given summary fields (no bag needed for the statistics)."""
    rewards = np.full(140, summary.get("slope_last15", 0.1))
    return RunResult(
        "x.bag",
        {"controller": controller, "case": case},
        dict(summary),
        np.cumsum(rewards),
        np.full(2, summary.get("slope_last15", 0.1)),
    )


def test_describe_matches_hand_computed_t_interval():
    d = describe([1.0, 2.0, 3.0, 4.0])
    sd = math.sqrt(5 / 3)  # sample sd of 1..4
    half = 3.182446305284263 * sd / 2  # t(0.975, 3) * sd / sqrt(4)
    assert d.n == 4 and d.mean == pytest.approx(2.5)
    assert d.sd == pytest.approx(sd)
    assert (d.ci_low, d.ci_high) == pytest.approx((2.5 - half, 2.5 + half))
    assert describe([float("nan"), 1.0]).n == 1
    assert describe([]).n == 0 and describe([]).cell() == "–"


def test_claims_go_the_claimed_way():
    rng = np.random.default_rng(0)
    hi, lo = 0.18 + 0.002 * rng.standard_normal(20), 0.10 + 0.002 * rng.standard_normal(20)
    assert greater(hi, lo, "").holds and greater(hi, lo, "").p_value < 1e-10
    assert not greater(lo, hi, "").holds and greater(lo, hi, "").p_value > 0.99
    # a > 2·b: 0.18 is not more than twice 0.10
    assert not greater(hi, lo, "", b_factor=2.0).holds
    wide, narrow = 0.15 + 0.03 * rng.standard_normal(20), 0.15 + 0.003 * rng.standard_normal(20)
    assert more_spread(wide, narrow, "").holds
    assert not more_spread(narrow, wide, "").holds
    assert alike(hi, hi + 0.001, "", margin=0.01).holds
    assert not alike(hi, lo, "", margin=0.01).holds


def test_findings_reproduced_on_runs_that_behave_like_the_paper():
    rng = np.random.default_rng(1)
    runs = []
    for _ in range(40):  # enough seeds for every claim's power at its margin
        e = rng.standard_normal(4)
        runs += [
            fake("mf", "regular", slope_last15=0.18 + 0.02 * e[0]),
            fake("mb", "regular", slope_last15=0.12 + 0.004 * e[1]),
            fake("random", "regular", slope_last15=0.15 + 0.004 * e[2]),
            fake(
                "mf",
                "speed-shift",
                slope_last15=0.15 + 0.002 * e[3],
                loss_at_shift=0.08 + 0.005 * e[0],
            ),
            fake(
                "mb",
                "speed-shift",
                slope_last15=0.15 + 0.002 * e[2],
                loss_at_shift=0.01 + 0.005 * e[1],
            ),
            fake(
                "random",
                "speed-shift",
                slope_last15=0.17,
                loss_at_shift=0.0 + 0.002 * e[3],
                fraction_before_shift=0.8 + 0.01 * e[1],
                fraction_after_shift=0.8 + 0.01 * e[1] + 0.005 * e[2],
            ),
        ]
    groups: dict = {}
    for r in runs:
        groups.setdefault((r.controller, r.case), []).append(r)
    findings = evaluate_findings(groups)
    assert [f.reproduced for f in findings] == [True, True, True]
    assert all(f.p_value < 0.05 for f in findings)
    # swap MF and MB in the Regular case: finding 1 fails, finding 3 fails too
    groups[("mf", "regular")], groups[("mb", "regular")] = (
        groups[("mb", "regular")],
        groups[("mf", "regular")],
    )
    f1, _, f3 = evaluate_findings(groups)
    assert not f1.reproduced and not f3.reproduced and f1.p_value > 0.5
    assert f1.verdict == "contradicted"  # MF significantly *below* MB: the reverse


def test_the_spread_test_takes_its_direction_from_what_it_tests_not_from_the_sd():
    """One outlier gives ``a`` the larger sd but the smaller deviation from the median, which
    is what Brown-Forsythe compares: the claim "a spreads more" must not hold."""
    a = [0.0] * 19 + [10.0]
    b = [-1.5, 1.5] * 10
    assert np.std(a, ddof=1) > np.std(b, ddof=1)
    assert np.abs(np.subtract(a, np.median(a))).mean() < np.abs(np.subtract(b, 0.0)).mean()
    claim = more_spread(a, b, "a spreads more")
    assert not claim.holds and claim.p_value > 0.5
    assert more_spread(b, a, "b spreads more").p_value < 0.5


@pytest.mark.filterwarnings("error")  # scipy's division by zero must not be reached
def test_the_spread_test_needs_variation_of_the_deviations_it_compares():
    """Brown-Forsythe's F divides by the variation of the absolute deviations from the median
    within the groups. With two runs a side the two deviations are equal by construction:
    scipy gives F = inf and p = 0 whatever the data, which read as "spreads more, p = 0"
    (2-seed protocols did). Two a side is no data; groups whose deviations are all equal
    (0, 0, 2, 2: every one is 1) are no test; three a side is tested, F by hand."""
    assert more_spread([0.0, 1.0], [0.0, 5.0], "a spreads more").verdict == "no data"
    undefined = more_spread([0.0, 0.0, 2.0, 2.0], [0.0, 0.0, 4.0, 4.0], "b spreads more")
    assert undefined.verdict == "no data" and not undefined.holds
    assert math.isnan(undefined.p_value) and math.isnan(undefined.p_opposite)
    # deviations from the medians: (1, 0, 1) and (5, 0, 5); means 2/3 and 10/3, grand mean 2;
    # F = (N - k) * sum n_i (mean_i - 2)^2 / ((k - 1) * sum (z - mean_i)^2)
    #   = 4 * (3 * 16/9 + 3 * 16/9) / (2/9 + 4/9 + 50/9 + 100/9) = (128/3) / (52/3) = 32/13
    tested = more_spread([0.0, 5.0, 10.0], [0.0, 1.0, 2.0], "a spreads more")
    assert tested.statistic == pytest.approx(32 / 13, rel=1e-12)
    assert tested.p_value < 0.5 and tested.verdict != "no data"


def test_hardly_affected_fails_on_a_29_percent_rise_and_holds_on_noise():
    rng = np.random.default_rng(3)
    before = 0.6 + 0.02 * rng.standard_normal(20)
    rise = unchanged(before, before * 1.29, 0.10, "")
    assert not rise.holds and rise.verdict == "contradicted"  # beyond the margin
    same = unchanged(before, before + 0.01 * rng.standard_normal(20), 0.10, "")
    assert same.holds and same.verdict == "reproduced"


def test_a_reversed_effect_is_contradicted_not_merely_not_reproduced():
    rng = np.random.default_rng(4)
    low, high = 0.1 + 0.01 * rng.standard_normal(20), 0.2 + 0.01 * rng.standard_normal(20)
    assert greater(low, high, "").verdict == "contradicted"
    assert greater(high, low, "").verdict == "reproduced"
    assert greater(low, low + 0.0001 * rng.standard_normal(20), "").verdict == "not reproduced"
    assert mean_positive(-high, "").verdict == "contradicted"


def test_search_ranking_by_mean_then_sd():
    rows = [
        SearchRow("mf", {"a": 1}, 10.0, 2.0, 0.1, 5),
        SearchRow("mf", {"a": 2}, 12.0, 9.0, 0.1, 5),
        SearchRow("mf", {"a": 3}, 12.0, 1.0, 0.1, 5),
        SearchRow("mf", {"a": 4}, math.nan, math.nan, math.nan, 0),
    ]
    assert [r.point["a"] for r in rank_search(rows)["mf"]] == [3, 2, 1, 4]
    assert grid_points({"b": [1, 2], "a": [0.5]}) == [{"a": 0.5, "b": 1}, {"a": 0.5, "b": 2}]
    assert point_name({"tau": 0.05, "alpha": 0.1}) == "alpha=0.1,tau=0.05"


def test_mean_curve_band():
    mean, low, high = mean_curve([np.array([0.0, 1.0, 2.0]), np.array([2.0, 3.0, 4.0, 9.0])])
    assert mean.tolist() == [1.0, 2.0, 3.0]  # truncated to the shortest
    half = 12.706204736174707 * math.sqrt(2.0) / math.sqrt(2)  # t(0.975,1)·sd/√n
    assert (high - mean) == pytest.approx([half] * 3)
    assert (mean - low) == pytest.approx([half] * 3)


@pytest.fixture(scope="module")
def shift_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("an") / "run"
    spec = RunSpec(
        controller="random",
        case="speed-shift",
        decisions=160,
        seed=3,
        sets={"task.shift_decision": "80"},
    )
    run(spec, out)
    return out


def test_metrics_from_the_bag_equal_the_runners_summary(shift_run):
    summary = json.loads((shift_run / "summary.json").read_text())
    rec = read_record(shift_run)
    for key in (
        "decisions",
        "cumulative_reward",
        "slope_last15",
        "blocks_pushed",
        "blocks_missed",
        "slope_before_shift",
        "slope_after_shift",
        "loss_at_shift",
        "deciding_time_s",
        "planning_time_s",
        "expert_share",
        "sim_time_s",
    ):
        assert rec.summary[key] == pytest.approx(summary[key]), key
    assert rec.controller == "random" and rec.case == "speed-shift"
    assert len(rec.cumulative) == 160 and len(rec.slopes) == 160 // 70


def test_comparison_columns_are_the_runs_metrics_from_the_bag(shift_run):
    rec = read_record(shift_run)
    bag = read_run(shift_run / "run.bag")
    post = float(bag.rewards[80 : 80 + 250].mean())  # the shift is at 80, the run ends at 160
    assert rec.summary["post_shift_250"] == post
    row = comparison_row(rec)
    assert row == {
        "window_reward": post,  # a change case: the bar reads the 250 decisions after it
        "slope_last15": rec.summary["slope_last15"],
        "deciding_s": rec.summary["deciding_time_s"],
        "deciding_share": rec.summary["deciding_share"],
        "planning_s": rec.summary["planning_time_s"],
        "mb_share": float(np.mean([e == "mb" for e in bag.experts])),
        "post_shift_250": post,
        "slope_before_shift": rec.summary["slope_before_shift"],
        "loss_at_shift": rec.summary["loss_at_shift"],
        "shift_decision": 80.0,  # what the oracles are told
    }
    regular = RunResult(
        "r.bag",
        {"case": "regular"},
        {
            "slope_last15": 0.1,
            "decisions": 4,
            "cumulative_reward": 0.6,
            "deciding_share": 0.0,
            "planning_time_s": 0.0,
            "expert_share": {"mf": 1.0},
        },
        np.zeros(1),
        np.zeros(0),
    )
    row = comparison_row(regular)
    assert row["mb_share"] == 0.0
    assert row["window_reward"] == pytest.approx(0.15)  # no change: the whole run's mean
    assert math.isnan(row["post_shift_250"]) and math.isnan(row["loss_at_shift"])


def test_unreadable_bags_are_warnings_naming_the_file(shift_run, tmp_path):
    bad = tmp_path / "bad" / "run.bag"
    bad.parent.mkdir()
    bad.write_bytes((shift_run / "run.bag").read_bytes()[:5000])  # truncated
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"not a bag at all")
    assert find_bags([tmp_path]) == [bad, junk]
    results, warnings = read_records([shift_run, tmp_path])
    assert len(results) == 1
    assert len(warnings) == 2 and any(str(bad) in w for w in warnings)
    assert any(str(junk) in w for w in warnings)


def test_figures_are_byte_identical_for_identical_runs(shift_run, tmp_path):
    rec = read_record(shift_run)
    groups = {
        ("mf", "regular"): [rec, rec],
        ("mb", "regular"): [rec],
        ("random", "speed-shift"): [rec, rec],
    }
    a = plots.paper_figures(groups, tmp_path / "a", 80)
    b = plots.paper_figures(groups, tmp_path / "b", 80)
    assert [p.name for p in a] == [
        "fig4a_slope_histogram.png",
        "fig4b_slope_over_time.png",
        "fig5a_cr_regular.png",
        "fig5b_cr_speed_shift.png",
        "fig6_slope_per_seed.png",
    ]
    for pa, pb in zip(a, b, strict=True):
        assert pa.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert pa.read_bytes() == pb.read_bytes()
