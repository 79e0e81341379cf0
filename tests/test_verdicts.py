"""The verdict machinery on synthetic groups whose verdict is known (issue "Verdicts a
statistician would sign"): true, false, opposite, underpowered, control-satisfied, the ratio
claim when MB gains, a bound that moves at the shift; power, intervals and Holm's correction
against values computed by hand (scipy's distributions, not the code under test)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from habitbench.analysis.findings import CLAIMS, evaluate_findings
from habitbench.analysis.runs import RunResult
from habitbench.analysis.stats import (
    alike,
    break_view,
    greater,
    mean_below,
    power_equivalence,
    power_greater,
    power_one_sample,
    power_spread,
    seeds_needed,
)
from habitbench.reports.report import findings_section
from habitbench.studies.comparison import bar_power, check_bar, holm, tabulate


def run(controller: str, case: str, **summary: float) -> RunResult:
    return RunResult("x.bag", {"controller": controller, "case": case}, dict(summary), None, None)


def normal(mean: float, sd: float, n: int = 20, seed: int = 0) -> np.ndarray:
    """``n`` values with exactly this sample mean and sd (so a test's outcome is known)."""
    z = np.random.default_rng(seed).standard_normal(n)
    z = (z - z.mean()) / z.std(ddof=1)
    return mean + sd * z


def groups_like_the_audit(n: int = 20) -> dict:
    """The reference run the audit reran: MF loss ≈ 0 (bimodal in truth), MB *gains* at the
    shift, MB+MF's raw slope rises while its fraction of the rising bound falls."""
    g: dict = {}
    add = g.setdefault
    for a, b, c in zip(
        normal(0.176, 0.006, n, 1),
        normal(0.106, 0.028, n, 2),
        normal(0.157, 0.017, n, 3),
        strict=True,
    ):
        add(("mf", "regular"), []).append(run("mf", "regular", slope_last15=a))
        add(("mb", "regular"), []).append(run("mb", "regular", slope_last15=b))
        add(("random", "regular"), []).append(run("random", "regular", slope_last15=c))
    mf_loss, mb_loss, rnd_loss = (
        normal(-0.002, 0.060, n, 4),
        normal(-0.040, 0.037, n, 5),
        normal(-0.015, 0.030, n, 6),
    )
    mf_end, mb_end = normal(0.182, 0.056, n, 7), normal(0.143, 0.020, n, 8)
    for i in range(n):
        add(("mf", "speed-shift"), []).append(
            run("mf", "speed-shift", slope_last15=mf_end[i], loss_at_shift=mf_loss[i])
        )
        add(("mb", "speed-shift"), []).append(
            run("mb", "speed-shift", slope_last15=mb_end[i], loss_at_shift=mb_loss[i])
        )
        before = 0.160 + 0.01 * math.sin(i)
        after = before - rnd_loss[i]
        add(("random", "speed-shift"), []).append(
            run(
                "random",
                "speed-shift",
                slope_last15=0.19,
                loss_at_shift=rnd_loss[i],
                fraction_before_shift=before / 0.194,
                fraction_after_shift=after / 0.320,
            )
        )
    return g


def claim(findings, text_start: str):
    return next(c for f in findings for c in f.claims if c.text.startswith(text_start))


# -- the two cases the audit found ----------------------------------------------------------
def test_the_ratio_claim_does_not_pass_because_mb_gains():
    """MF −0.002 is "more than twice" MB's −0.040 only as numbers: MB gains, so twice its
    loss is no loss and MF must lose. The earlier test scored this reproduced."""
    f = evaluate_findings(groups_like_the_audit())
    c = claim(f, "the loss at the shift is more than twice")
    assert not c.holds and c.verdict != "reproduced"
    assert "vs 2 × -0.0400" in c.detail  # MB's own mean, not twice it, beside the factor
    # flooring MB's loss at 0 is what the claim reads: MF's loss alone against 0
    mf = [r.summary["loss_at_shift"] for r in groups_like_the_audit()[("mf", "speed-shift")]]
    p_floor = stats.ttest_1samp(mf, 0.0, alternative="greater").pvalue
    assert c.p_value == pytest.approx(max(p_floor, c.p_value))
    assert c.p_value >= p_floor


def test_hardly_affected_is_tested_on_raw_slopes_not_on_a_bound_that_moves():
    """MB+MF's raw slope rises at the shift (loss −0.015) while its fraction of the belt's
    bound falls (the bound rises 0.194 → 0.320): the claim holds on the paper's measure; the
    fraction reading is only a sensitivity column. The earlier test said contradicted."""
    f = evaluate_findings(groups_like_the_audit())
    c = claim(f, "Speed Shift, hardly affected")
    assert c.verdict == "reproduced"
    assert c.sensitivity["fraction of the belt's bound"] in ("contradicted", "not reproduced")


def test_alike_at_twenty_seeds_is_underpowered_not_contradicted():
    f = evaluate_findings(groups_like_the_audit())
    c = claim(f, "after the shift, alike")
    assert c.power < 0.5 and c.verdict == "underpowered"
    assert c.p_opposite < 0.05  # the data lean away from "alike"; the verdict says why not
    assert c.seeds_needed > 100


# -- each verdict on constructed groups -----------------------------------------------------
def test_true_false_and_opposite_claims():
    hi, lo = normal(0.18, 0.01, 20, 1), normal(0.14, 0.01, 20, 2)
    assert greater(hi, lo, "", margin=0.01).verdict == "reproduced"
    assert greater(lo, hi, "", margin=0.01).verdict == "contradicted"
    same = normal(0.18, 0.01, 20, 3)
    false = greater(hi, same + (same.mean() - hi.mean()) * 0, "", margin=0.01)
    assert false.power >= 0.5 and false.verdict == "not reproduced"


def test_a_test_with_too_little_power_says_underpowered():
    a, b = normal(0.15, 0.05, 5, 1), normal(0.15, 0.05, 5, 2)
    c = greater(a, b, "", margin=0.01)
    assert c.power < 0.5 and c.verdict == "underpowered"
    assert greater([0.1], [0.2], "").verdict == "no data"


def test_a_claim_a_negative_control_satisfies_is_flagged():
    g = groups_like_the_audit()
    for case in ("regular", "speed-shift"):  # always-PushArm gains at the shift
        g[("always-push", case)] = [
            run("always-push", case, slope_last15=0.176, loss_at_shift=-0.045 + 0.001 * i)
            for i in range(20)
        ]
    f = evaluate_findings(g)
    hardly = claim(f, "Speed Shift, hardly affected")
    assert hardly.controls == {"always-push": True}
    breaks = claim(f, "MF's CR breaks")
    assert breaks.controls == {"always-push": False}
    text = "\n".join(findings_section(f))
    assert "holds for the control too" in text and "always-PushArm" in text


def test_a_finding_is_underpowered_only_when_nothing_adequately_powered_failed():
    g = groups_like_the_audit()
    f2 = evaluate_findings(g)[1]
    assert f2.verdict == "underpowered"  # at sd 0.06 no claim of finding 2 has the power
    # a precise MF that does not break: "MF breaks" is powered and fails, "alike" is not
    for loss, want in ((0.0, "not reproduced"), (-0.01, "contradicted")):
        for r, x in zip(g[("mf", "speed-shift")], normal(loss, 0.01, 20, 9), strict=True):
            r.summary["loss_at_shift"] = float(x)
        f2 = evaluate_findings(g)[1]
        verdicts = {c.text[:12]: c.verdict for c in f2.paper_claims}
        assert verdicts["MF's CR brea"] == want and verdicts["after the sh"] == "underpowered"
        assert f2.verdict == want


def test_every_paper_claim_is_in_the_table_once():
    texts = [c.text for c in CLAIMS if c.source == "paper"]
    assert len(texts) == 8 and len(set(texts)) == 8


# -- power, intervals, corrections against hand computations --------------------------------
def test_one_sample_power_is_the_noncentral_t():
    n, sd, delta = 20, 0.06, 0.01
    crit = stats.t.ppf(0.95, n - 1)
    want = stats.nct.sf(crit, n - 1, delta / sd * math.sqrt(n))
    assert power_one_sample(sd, n, delta) == pytest.approx(want, rel=1e-6)


def test_two_sample_power_is_the_noncentral_t_on_the_pooled_sd():
    n, sa, sb, delta = 20, 0.006, 0.028, 0.01
    sp = math.sqrt((sa**2 + sb**2) / 2)
    crit = stats.t.ppf(0.95, 2 * n - 2)
    want = stats.nct.sf(crit, 2 * n - 2, delta / sp * math.sqrt(n / 2))
    assert power_greater(sa, sb, n, n, delta) == pytest.approx(want, rel=1e-6)
    one = power_greater(0.02, 0.02, 20, 20, 0.015)
    assert power_equivalence(0.02, 0.02, 20, 20, 0.015) == pytest.approx(2 * one - 1)


def test_spread_power_is_the_f_test_of_variances():
    crit = stats.f.ppf(0.95, 19, 19)
    assert power_spread(20, 20, 1.5) == pytest.approx(stats.f.sf(crit / 2.25, 19, 19))


def test_seeds_needed_is_the_smallest_n_reaching_80_percent():
    n = seeds_needed(lambda k: power_one_sample(0.06, k, 0.01))
    assert power_one_sample(0.06, int(n), 0.01) >= 0.8 > power_one_sample(0.06, int(n) - 1, 0.01)
    assert n == 224


def test_break_view_is_clopper_pearson():
    losses = [0.08] * 7 + [-0.03] * 13
    v = break_view(losses, 0.01)
    assert (v.breaks, v.n) == (7, 20)
    assert v.low == pytest.approx(stats.beta.ppf(0.025, 7, 14))
    assert v.high == pytest.approx(stats.beta.ppf(0.975, 8, 13))


def test_holm_by_hand():
    # sorted 0.01, 0.03, 0.04 -> 3·0.01, max(0.03, 2·0.03), max(0.06, 1·0.04)
    assert holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert math.isnan(holm([math.nan, 0.01])[0])


# -- the compare bar ------------------------------------------------------------------------
def rows_of(values: dict) -> dict:
    return {
        key: [
            {
                "window_reward": float(w),
                "slope_last15": float(w),
                "slope_before_shift": math.nan,
                "deciding_s": d,
                "deciding_share": 0.0,
                "planning_s": d,
                "mb_share": 0.0,
                "post_shift_250": math.nan,
                "loss_at_shift": math.nan,
                "seed": i,
            }
            for i, w in enumerate(ws)
        ]
        for key, (ws, d) in values.items()
    }


def test_the_bar_is_a_paired_noninferiority_test_not_a_point_comparison():
    mf = normal(0.18, 0.02, 20, 1)
    noise = normal(0.0, 0.002, 20, 2)
    rows = rows_of(
        {
            ("regular", "mf"): (mf, 0.001),
            ("regular", "mb"): (normal(0.11, 0.02, 20, 3), 0.2),
            # the same as MF on every seed, give or take 0.002 (common random numbers)
            ("regular", "twin"): (mf - 0.003 + noise, 0.01),
            # as good on average, but unpaired noise as large as MF's own
            ("regular", "noisy"): (normal(0.18, 0.02, 20, 4), 0.01),
        }
    )
    v = check_bar(tabulate(rows), rows)
    assert v["twin"]["cases"]["regular"]["noninferior"] and v["twin"]["meets_bar"]
    # its point estimate keeps > 95 %, but 20 unpaired seeds cannot show it
    assert v["noisy"]["cases"]["regular"]["kept"] > 0.95
    assert v["noisy"]["meets_bar"] is False


def test_beats_both_is_holm_corrected_across_cases():
    values = {}
    for k, case in enumerate(("a", "b", "c", "d", "e")):
        values[(case, "mf")] = (normal(0.10, 0.02, 20, 10 + k), 0.001)
        values[(case, "mb")] = (normal(0.05, 0.02, 20, 20 + k), 0.2)
        # in case "a" only, a lead over MF that one test finds at p ≈ 0.02
        lead = 0.0085 if case == "a" else -0.02
        values[(case, "crit")] = (values[(case, "mf")][0] + lead + normal(0, 0.02, 20, 30), 0.01)
    rows = rows_of(values)
    v = check_bar(tabulate(rows), rows)["crit"]["cases"]
    raw = max(v["a"]["p_vs_mf"], v["a"]["p_vs_mb"])
    assert 0.01 < raw < 0.05  # uncorrected, it would beat both in case a
    assert v["a"]["p_beats_both"] > 0.05 and not v["a"]["beats_both"]


def test_the_bar_states_its_power():
    rows = rows_of(
        {
            ("regular", "mf"): (normal(0.18, 0.006, 20, 1), 0.001),
            ("regular", "mb"): (normal(0.11, 0.02, 20, 2), 0.2),
        }
    )
    p = bar_power(tabulate(rows), 20)
    want = power_one_sample(math.sqrt(2) * 0.006, 20, 0.05 * 0.18)
    assert p["regular"] == pytest.approx(want) and p["all"] == pytest.approx(want)


def test_mean_below_is_noninferiority_with_power_at_zero():
    x = normal(-0.015, 0.03, 20, 1)
    c = mean_below(x, 0.01, "")
    assert c.verdict == "reproduced"
    assert c.power == pytest.approx(power_one_sample(0.03, 20, 0.01))
    assert mean_below(normal(0.08, 0.01, 20, 2), 0.01, "").verdict == "contradicted"


def test_alike_power_is_near_zero_when_the_margin_is_inside_the_noise():
    c = alike(normal(0.18, 0.056, 20, 1), normal(0.18, 0.020, 20, 2), "", 0.01)
    assert c.power < 0.05
