"""Statistics (scipy.stats) on plain sequences of values: descriptions, tests, CI bands.

* :func:`describe`: mean, sample sd, and the 95 % confidence interval of the mean
  (Student t, n − 1 degrees of freedom).
* Comparisons of two groups: Welch's t-test (unequal variances), one-sided in the claimed
  direction (:func:`greater`); equivalence within a margin by two one-sided Welch tests
  (:func:`alike`); spread by the Brown-Forsythe test (Levene, centre = median), made
  one-sided by the direction of the quantity it tests, the mean absolute deviation from the
  median (:func:`more_spread`; not the sd, which can point the other way).
* One group against a constant: one-sample t-tests, one-sided (:func:`mean_positive`);
  paired equivalence of two measurements of the same runs (:func:`unchanged`, TOST).

Every test returns a :class:`Claim` with a verdict: *reproduced* (the claim's test is
significant), *contradicted* (the same test in the opposite direction is significant: the
data say the reverse) or *not reproduced* (neither). NaN values are ignored, and fewer than
two values make a claim that is not reproduced ("too few runs").
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import stats

ALPHA_LEVEL = 0.05


@dataclass(frozen=True)
class Description:
    """Mean, sd and 95 % CI of the mean of one metric over runs."""

    n: int
    mean: float
    sd: float
    ci_low: float
    ci_high: float

    def cell(self, digits: int = 3) -> str:
        """``mean ± sd [lo, hi]`` for a markdown table."""
        if self.n == 0:
            return "–"
        f = f"{{:.{digits}f}}"
        if self.n == 1:
            return f.format(self.mean)
        return (
            f"{f.format(self.mean)} ± {f.format(self.sd)} "
            f"[{f.format(self.ci_low)}, {f.format(self.ci_high)}]"
        )


def describe(values: Sequence[float]) -> Description:
    """Mean, sample sd and t-based 95 % CI of the mean, ignoring NaN."""
    x = np.asarray([v for v in values if v is not None and not math.isnan(v)], dtype=float)
    n = len(x)
    if n == 0:
        return Description(0, math.nan, math.nan, math.nan, math.nan)
    mean = float(x.mean())
    if n == 1:
        return Description(1, mean, math.nan, math.nan, math.nan)
    sd = float(x.std(ddof=1))
    half = float(stats.t.ppf(0.975, n - 1)) * sd / math.sqrt(n)
    return Description(n, mean, sd, mean - half, mean + half)


REPRODUCED, NOT_REPRODUCED, CONTRADICTED = "reproduced", "not reproduced", "contradicted"
#: the test could not have come out "reproduced" at these seeds (power < :data:`MIN_POWER`)
UNDERPOWERED = "underpowered"
#: fewer than two runs on a side (three for a spread), or a test undefined on the data: no
#: test, no verdict
NO_DATA = "no data"
VERDICTS = (REPRODUCED, NOT_REPRODUCED, CONTRADICTED, UNDERPOWERED, NO_DATA)
#: below this power at the claim's margin a test that did not reproduce is "underpowered"
MIN_POWER = 0.5
#: the power the "seeds needed" column solves for
TARGET_POWER = 0.8
#: the largest number of seeds the "seeds needed" column searches
MAX_SEEDS_SEARCHED = 100_000


@dataclass
class Claim:
    """One testable statement and its test.

    Attributes:
        p_value: of the claim's own test (small: the claim is supported).
        p_opposite: of the test of the opposite statement (small: contradicted).
        source: ``paper`` for a statement the paper makes, ``added`` for one of ours (kept
            apart: it does not enter a finding's verdict).
        margin: the smallest effect the claim counts (its test's margin, or the effect its
            power is computed at), in the measure's units.
        power: the test's power at ``margin`` with the seeds used and the observed spread
            (statsmodels' t-test power; see each test), NaN when it cannot be computed.
        seeds_needed: seeds per group for :data:`TARGET_POWER` at the same spread.
        controls: negative control name -> does the claim hold with the control in the
            place of the claim's subject (filled by :mod:`habitbench.analysis.findings`).
        sensitivity: another reading's name -> its verdict (never the claim's verdict).
    """

    text: str
    test: str
    statistic: float
    p_value: float
    holds: bool
    detail: str = ""
    p_opposite: float = math.nan
    source: str = "paper"
    margin: float = math.nan
    power: float = math.nan
    seeds_needed: float = math.nan
    controls: dict[str, bool] = field(default_factory=dict)
    sensitivity: dict[str, str] = field(default_factory=dict)

    @property
    def verdict(self) -> str:
        """reproduced > underpowered > contradicted > not reproduced.

        A test that could not have come out reproduced (power < :data:`MIN_POWER` at its
        margin) says so even when its opposite is significant: the detail and ``p_opposite``
        still show which way the data lean.
        """
        if self.holds:
            return REPRODUCED
        if math.isnan(self.p_value) and self.detail in (TOO_FEW, SPREAD_UNDEFINED):
            return NO_DATA  # no test could be made
        if not math.isnan(self.power) and self.power < MIN_POWER:
            return UNDERPOWERED
        if not math.isnan(self.p_opposite) and self.p_opposite < ALPHA_LEVEL:
            return CONTRADICTED
        return NOT_REPRODUCED

    @property
    def controls_hold(self) -> list[str]:
        """The negative controls that satisfy the claim too."""
        return [name for name, holds in self.controls.items() if holds]


TOO_FEW = "too few runs"


def _clean(x: Sequence[float]) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    return a[~np.isnan(a)]


def _too_few(text: str, test: str, margin: float = math.nan) -> Claim:
    return Claim(text, test, math.nan, math.nan, False, TOO_FEW, margin=margin)


# -- power (statsmodels), at the claim's margin, with the observed spread -----------------
def _sd(x: np.ndarray) -> float:
    return float(x.std(ddof=1)) if len(x) > 1 else math.nan


def _effect(delta: float, sd: float) -> float:
    """Cohen's d of ``delta`` at ``sd``; a spread of 0 makes any positive effect certain."""
    if math.isnan(sd) or math.isnan(delta):
        return math.nan
    if sd == 0:
        return math.inf if delta > 0 else 0.0
    return delta / sd


def _tt_power(d: float, n: float, two_sample: bool, ratio: float = 1.0) -> float:
    """One-sided t-test power (statsmodels) for effect ``d`` at ``n`` (per group)."""
    from statsmodels.stats.power import TTestIndPower, TTestPower

    if math.isnan(d) or n < 2:
        return math.nan
    if math.isinf(d):
        return 1.0
    if d <= 0:
        return ALPHA_LEVEL if d == 0 else 0.0
    if two_sample:
        return float(TTestIndPower().power(d, n, ALPHA_LEVEL, ratio=ratio, alternative="larger"))
    return float(TTestPower().power(d, n, ALPHA_LEVEL, alternative="larger"))


def power_greater(sd_a: float, sd_b: float, n_a: int, n_b: int, delta: float) -> float:
    """Power of the one-sided two-sample t-test to find ``mean(a) − mean(b) > 0`` when the
    true difference is ``delta`` (statsmodels ``TTestIndPower``, the pooled sd of the two:
    Welch's test at equal n has nearly the same power)."""
    pooled = math.sqrt((sd_a**2 + sd_b**2) / 2)
    return _tt_power(_effect(delta, pooled), n_a, True, n_b / n_a if n_a else 1.0)


def power_one_sample(sd: float, n: int, delta: float) -> float:
    """Power of a one-sided one-sample (or paired) t-test when the true mean lies ``delta``
    inside the claimed side of its bound (statsmodels ``TTestPower``)."""
    return _tt_power(_effect(delta, sd), n, False)


def power_equivalence(sd_a: float, sd_b: float, n_a: int, n_b: int, margin: float) -> float:
    """Power of the two-sample TOST at margin ±``margin`` when the true difference is 0:
    ``2·power_one − 1`` with ``power_one`` the one-sided test's power at ``margin`` (both
    one-sided tests must reject: ``|D| < margin − crit·se``; exact for a known spread, the
    t-distribution's version of it otherwise)."""
    one = power_greater(sd_a, sd_b, n_a, n_b, margin)
    return math.nan if math.isnan(one) else max(0.0, 2.0 * one - 1.0)


def power_spread(n_a: int, n_b: int, ratio: float) -> float:
    """Power to find ``sd(a) > sd(b)`` when the true ratio of sds is ``ratio``: the one-sided
    F-test of variances under normality (scipy), an upper bound of the Brown-Forsythe test's
    power there (Brown-Forsythe trades power for robustness)."""
    if n_a < 2 or n_b < 2:
        return math.nan
    crit = stats.f.ppf(1 - ALPHA_LEVEL, n_a - 1, n_b - 1)
    return float(stats.f.sf(crit / ratio**2, n_a - 1, n_b - 1))


def seeds_needed(power_at: Callable[[int], float], target: float = TARGET_POWER) -> float:
    """The smallest n (seeds per group) with ``power_at(n) ≥ target``; inf past
    :data:`MAX_SEEDS_SEARCHED` or when the effect is nil. ``power_at`` must rise with n.

    Doubling, then bisection: the power functions lose precision (NaN) far beyond the n
    that reaches the target, so the search never goes much past it.
    """
    lo, hi = 1, 2
    while True:
        p = power_at(hi)
        if math.isnan(p):
            return math.nan
        if p >= target:
            break
        if hi >= MAX_SEEDS_SEARCHED:
            return math.inf
        lo, hi = hi, min(2 * hi, MAX_SEEDS_SEARCHED)
    while hi - lo > 1:  # power_at(lo) < target <= power_at(hi)
        mid = (lo + hi) // 2
        if power_at(mid) >= target:
            hi = mid
        else:
            lo = mid
    return float(hi)


def _powered(claim: Claim, power_at: Callable[[int], float], n: int) -> Claim:
    claim.power = power_at(n)
    claim.seeds_needed = seeds_needed(power_at)
    return claim


# -- the tests ---------------------------------------------------------------------------
def greater(
    a: Sequence[float],
    b: Sequence[float],
    text: str,
    b_factor: float = 1.0,
    margin: float = math.nan,
) -> Claim:
    """Claim ``mean(a) > b_factor·mean(b)``: one-sided Welch t-test; its power is computed
    at a true difference of ``margin`` (the smallest difference the claim counts)."""
    xa, xb = _clean(a), b_factor * _clean(b)
    test = "Welch t (one-sided)"
    if len(xa) < 2 or len(xb) < 2:
        return _too_few(text, test, margin)
    res = stats.ttest_ind(xa, xb, equal_var=False, alternative="greater")
    t, p = float(res.statistic), float(res.pvalue)
    if math.isnan(p):  # both groups constant: decide on the means
        p = 0.0 if xa.mean() > xb.mean() else 1.0
        q = 0.0 if xa.mean() < xb.mean() else 1.0
    else:
        q = float(stats.ttest_ind(xa, xb, equal_var=False, alternative="less").pvalue)
    claim = Claim(
        text,
        test,
        t,
        p,
        p < ALPHA_LEVEL,
        f"{xa.mean():.4f} vs {xb.mean():.4f}"
        if b_factor == 1
        else f"{xa.mean():.4f} vs {b_factor:g} × {xb.mean() / b_factor:.4f}",
        p_opposite=q,
        margin=margin,
    )
    sa, sb = _sd(xa), _sd(xb)
    return _powered(claim, lambda n: power_greater(sa, sb, n, n, margin), min(len(xa), len(xb)))


def alike(a: Sequence[float], b: Sequence[float], text: str, margin: float) -> Claim:
    """Claim ``|mean(a) − mean(b)| < margin``: equivalence by two one-sided Welch tests (TOST).

    The p-value is the larger of the two one-sided tests of H0: the difference is at least
    ``margin`` (in either direction); a small p supports "alike". Power: at a true
    difference of 0 (:func:`power_equivalence`).
    """
    xa, xb = _clean(a), _clean(b)
    test = f"TOST Welch, margin ±{margin}"
    if len(xa) < 2 or len(xb) < 2:
        return _too_few(text, test, margin)
    lo = stats.ttest_ind(xa + margin, xb, equal_var=False, alternative="greater")
    hi = stats.ttest_ind(xa - margin, xb, equal_var=False, alternative="less")
    p = max(float(lo.pvalue), float(hi.pvalue))
    diff = float(xa.mean() - xb.mean())
    # the opposite: the difference lies beyond the margin (one side or the other)
    out_hi = stats.ttest_ind(xa - margin, xb, equal_var=False, alternative="greater")
    out_lo = stats.ttest_ind(xa + margin, xb, equal_var=False, alternative="less")
    q = min(1.0, 2 * min(float(out_hi.pvalue), float(out_lo.pvalue)))
    claim = Claim(
        text, test, diff, p, p < ALPHA_LEVEL, f"difference {diff:+.4f}", p_opposite=q, margin=margin
    )
    sa, sb = _sd(xa), _sd(xb)
    return _powered(claim, lambda n: power_equivalence(sa, sb, n, n, margin), min(len(xa), len(xb)))


#: Brown-Forsythe compares each group's absolute deviations from its median: with two runs
#: a side those are equal by construction, the test's denominator is 0 and its p-value 0 (or
#: NaN) whatever the data, so it needs three runs a side
SPREAD_MIN_RUNS = 3
SPREAD_UNDEFINED = "Brown-Forsythe undefined: all deviations from the median equal in each group"


def more_spread(
    a: Sequence[float], b: Sequence[float], text: str, ratio: float = math.nan
) -> Claim:
    """Claim ``sd(a) > sd(b)``: Brown-Forsythe test, one-sided by the observed direction;
    power at a true sd ratio of ``ratio`` (:func:`power_spread`). Fewer than
    :data:`SPREAD_MIN_RUNS` runs a side: no data; no variation of the deviations within
    either group (the test's F is 0/0 or x/0): no test, not a p-value of 0."""
    xa, xb = _clean(a), _clean(b)
    test = "Brown-Forsythe (one-sided)"
    if len(xa) < SPREAD_MIN_RUNS or len(xb) < SPREAD_MIN_RUNS:
        return _too_few(text, test, ratio)
    sa, sb = float(xa.std(ddof=1)), float(xb.std(ddof=1))
    if sa == 0 and sb == 0:
        return Claim(text, test, math.nan, 1.0, False, "no spread", margin=ratio)
    za, zb = np.abs(xa - np.median(xa)), np.abs(xb - np.median(xb))
    if np.all(za == za[0]) and np.all(zb == zb[0]):
        # the test's F divides by the deviations' variation within the groups: none, and
        # scipy's statistic is inf (p = 0) or NaN, whatever the data say
        return Claim(text, test, math.nan, math.nan, False, SPREAD_UNDEFINED, margin=ratio)
    res = stats.levene(xa, xb, center="median")
    p2 = float(res.pvalue)
    # the direction of what the test compares: mean absolute deviations from the medians
    da, db = float(za.mean()), float(zb.mean())
    p = p2 / 2 if da > db else 1 - p2 / 2
    q = p2 / 2 if db > da else 1 - p2 / 2
    claim = Claim(
        text,
        test,
        float(res.statistic),
        p,
        p < ALPHA_LEVEL,
        f"deviation from median {da:.4f} vs {db:.4f} (sd {sa:.4f} vs {sb:.4f})",
        p_opposite=q,
        margin=ratio,
    )
    if math.isnan(ratio):
        return claim
    return _powered(claim, lambda n: power_spread(n, n, ratio), min(len(xa), len(xb)))


def _one_sample(
    x: Sequence[float], bound: float, side: str, text: str, test: str, margin: float
) -> Claim:
    """Claim ``mean(x) > bound`` (``side="greater"``) or ``< bound`` (``"less"``): the
    one-sided one-sample t-test, its opposite, and its power at a true mean ``margin`` inside
    the claimed side of ``bound``."""
    a = _clean(x)
    if len(a) < 2:
        return _too_few(text, test, margin)
    other = "less" if side == "greater" else "greater"
    res = stats.ttest_1samp(a, bound, alternative=side)
    p = float(res.pvalue)
    if math.isnan(p):  # no spread: decide on the mean
        above = a.mean() > bound
        below = a.mean() < bound
        p = 0.0 if (above if side == "greater" else below) else 1.0
        q = 0.0 if (below if side == "greater" else above) else 1.0
    else:
        q = float(stats.ttest_1samp(a, bound, alternative=other).pvalue)
    claim = Claim(
        text,
        test,
        float(res.statistic),
        p,
        p < ALPHA_LEVEL,
        f"mean {a.mean():+.4f}",
        p_opposite=q,
        margin=margin,
    )
    sd = _sd(a)
    return _powered(claim, lambda n: power_one_sample(sd, n, margin), len(a))


def mean_above(x: Sequence[float], bound: float, text: str, margin: float = math.nan) -> Claim:
    """Claim ``mean(x) > bound``: one-sample t-test, one-sided; power when the true mean is
    ``bound + margin``."""
    return _one_sample(x, bound, "greater", text, "one-sample t (one-sided)", margin)


def mean_positive(x: Sequence[float], text: str, margin: float = math.nan) -> Claim:
    """Claim ``mean(x) > 0`` (:func:`mean_above` with bound 0)."""
    return mean_above(x, 0.0, text, margin)


def mean_below(x: Sequence[float], bound: float, text: str, at: float = 0.0) -> Claim:
    """Claim ``mean(x) < bound`` (non-inferiority: H0 ``mean ≥ bound``): one-sample t-test,
    one-sided; power when the true mean is ``at``. Contradicted when ``mean > bound`` is
    significant."""
    test = f"one-sample t (one-sided), bound {bound}"
    return _one_sample(x, bound, "less", text, test, bound - at)


def all_of(parts: Sequence[Claim], text: str) -> Claim:
    """A claim that holds when every part does (intersection-union test).

    p = the largest part's p; power ≤ the smallest part's (reported as that bound: the
    verdict "underpowered" is then sure when it is given); the opposite (some part's
    opposite) by Bonferroni over the parts: ``min(1, k·min p_opposite)``.
    """
    if any(c.detail == TOO_FEW for c in parts):
        return _too_few(text, "intersection-union of " + "; ".join(c.test for c in parts))
    p = max(c.p_value for c in parts)
    qs = [c.p_opposite for c in parts if not math.isnan(c.p_opposite)]
    q = min(1.0, len(parts) * min(qs)) if qs else math.nan
    powers = [c.power for c in parts if not math.isnan(c.power)]
    needed = [c.seeds_needed for c in parts if not math.isnan(c.seeds_needed)]
    return Claim(
        text,
        "intersection-union: " + "; ".join(f"{c.test} [{c.text}]" for c in parts),
        math.nan,
        p,
        all(c.holds for c in parts),
        "; ".join(f"{c.text}: {c.detail}" for c in parts),
        p_opposite=q,
        margin=max((c.margin for c in parts if not math.isnan(c.margin)), default=math.nan),
        power=min(powers) if powers else math.nan,
        seeds_needed=max(needed) if needed else math.nan,
    )


def unchanged(before: Sequence[float], after: Sequence[float], margin: float, text: str) -> Claim:
    """Claim that a measurement of the same runs is unchanged, within ``±margin``:
    paired two one-sided t-tests (TOST) on ``after − before``; power at no change.

    Contradicted when the change is significantly beyond the margin (one side or the other).
    """
    b, a = np.asarray(before, dtype=float), np.asarray(after, dtype=float)
    keep = ~(np.isnan(a) | np.isnan(b))
    d = a[keep] - b[keep]
    name = f"paired TOST, margin ±{margin}"
    if len(d) < 2:
        return _too_few(text, name, margin)
    if float(d.std(ddof=1)) == 0.0:
        inside = abs(float(d.mean())) < margin
        return Claim(
            text,
            name,
            float(d.mean()),
            0.0 if inside else 1.0,
            inside,
            f"change {d.mean():+.4f}",
            p_opposite=1.0 if inside else 0.0,
            margin=margin,
        )
    p = max(
        float(stats.ttest_1samp(d, -margin, alternative="greater").pvalue),
        float(stats.ttest_1samp(d, margin, alternative="less").pvalue),
    )
    q = min(
        1.0,
        2
        * min(
            float(stats.ttest_1samp(d, margin, alternative="greater").pvalue),
            float(stats.ttest_1samp(d, -margin, alternative="less").pvalue),
        ),
    )
    claim = Claim(
        text,
        name,
        float(d.mean()),
        p,
        p < ALPHA_LEVEL,
        f"change {d.mean():+.4f} (before {b[keep].mean():.3f}, after {a[keep].mean():.3f})",
        p_opposite=q,
        margin=margin,
    )
    sd = _sd(d)

    def power_at(n: int) -> float:
        one = power_one_sample(sd, n, margin)
        return max(0.0, 2 * one - 1) if not math.isnan(one) else math.nan

    return _powered(claim, power_at, len(d))


@dataclass(frozen=True)
class BreakView:
    """How many seeds break: a per-seed view of a claim about a break (a mean hides a
    bimodal outcome). ``low``/``high``: the Clopper-Pearson 95 % interval of the fraction."""

    n: int
    breaks: int
    threshold: float
    low: float
    high: float

    @property
    def fraction(self) -> float:
        return self.breaks / self.n if self.n else math.nan

    def cell(self) -> str:
        if not self.n:
            return "–"
        return f"{self.breaks} of {self.n} ({self.fraction:.2f} [{self.low:.2f}, {self.high:.2f}])"


def break_view(losses: Sequence[float], threshold: float) -> BreakView:
    """The seeds whose loss exceeds ``threshold``, with the exact (Clopper-Pearson) 95 %
    interval of their fraction (statsmodels ``proportion_confint``, method ``beta``)."""
    from statsmodels.stats.proportion import proportion_confint

    x = _clean(losses)
    k = int((x > threshold).sum())
    if len(x) == 0:
        return BreakView(0, 0, threshold, math.nan, math.nan)
    lo, hi = proportion_confint(k, len(x), alpha=1 - 0.95, method="beta")
    return BreakView(len(x), k, threshold, float(lo), float(hi))


def mean_curve(curves: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and 95 % CI band of equal-length curves (truncated to the shortest)."""
    n = min(len(c) for c in curves)
    a = np.vstack([c[:n] for c in curves])
    mean = a.mean(axis=0)
    if len(curves) < 2:
        return mean, mean, mean
    half = stats.t.ppf(0.975, len(curves) - 1) * a.std(axis=0, ddof=1) / math.sqrt(len(curves))
    return mean, mean - half, mean + half
