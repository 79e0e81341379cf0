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
from collections.abc import Sequence
from dataclasses import dataclass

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


@dataclass
class Claim:
    """One testable statement and its test.

    Attributes:
        p_value: of the claim's own test (small: the claim is supported).
        p_opposite: of the test of the opposite statement (small: contradicted).
        source: ``paper`` for a statement the paper makes, ``added`` for one of ours (kept
            apart: it does not enter a finding's verdict).
    """

    text: str
    test: str
    statistic: float
    p_value: float
    holds: bool
    detail: str = ""
    p_opposite: float = math.nan
    source: str = "paper"

    @property
    def verdict(self) -> str:
        if self.holds:
            return REPRODUCED
        if not math.isnan(self.p_opposite) and self.p_opposite < ALPHA_LEVEL:
            return CONTRADICTED
        return NOT_REPRODUCED


def _clean(x: Sequence[float]) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    return a[~np.isnan(a)]


def greater(a: Sequence[float], b: Sequence[float], text: str, b_factor: float = 1.0) -> Claim:
    """Claim ``mean(a) > b_factor·mean(b)``: one-sided Welch t-test."""
    xa, xb = _clean(a), b_factor * _clean(b)
    if len(xa) < 2 or len(xb) < 2:
        return Claim(text, "Welch t (one-sided)", math.nan, math.nan, False, "too few runs")
    res = stats.ttest_ind(xa, xb, equal_var=False, alternative="greater")
    t, p = float(res.statistic), float(res.pvalue)
    if math.isnan(p):  # both groups constant: decide on the means
        p = 0.0 if xa.mean() > xb.mean() else 1.0
        q = 0.0 if xa.mean() < xb.mean() else 1.0
    else:
        q = float(stats.ttest_ind(xa, xb, equal_var=False, alternative="less").pvalue)
    return Claim(
        text,
        "Welch t (one-sided)",
        t,
        p,
        p < ALPHA_LEVEL,
        f"{xa.mean():.4f} vs {xb.mean():.4f}",
        p_opposite=q,
    )


def alike(a: Sequence[float], b: Sequence[float], text: str, margin: float) -> Claim:
    """Claim ``|mean(a) − mean(b)| < margin``: equivalence by two one-sided Welch tests (TOST).

    The p-value is the larger of the two one-sided tests of H0: the difference is at least
    ``margin`` (in either direction); a small p supports "alike".
    """
    xa, xb = _clean(a), _clean(b)
    if len(xa) < 2 or len(xb) < 2:
        return Claim(
            text, f"TOST Welch, margin ±{margin}", math.nan, math.nan, False, "too few runs"
        )
    lo = stats.ttest_ind(xa + margin, xb, equal_var=False, alternative="greater")
    hi = stats.ttest_ind(xa - margin, xb, equal_var=False, alternative="less")
    p = max(float(lo.pvalue), float(hi.pvalue))
    diff = float(xa.mean() - xb.mean())
    # the opposite: the difference lies beyond the margin (one side or the other)
    out_hi = stats.ttest_ind(xa - margin, xb, equal_var=False, alternative="greater")
    out_lo = stats.ttest_ind(xa + margin, xb, equal_var=False, alternative="less")
    q = min(float(out_hi.pvalue), float(out_lo.pvalue))
    return Claim(
        text,
        f"TOST Welch, margin ±{margin}",
        diff,
        p,
        p < ALPHA_LEVEL,
        f"difference {diff:+.4f}",
        p_opposite=q,
    )


def more_spread(a: Sequence[float], b: Sequence[float], text: str) -> Claim:
    """Claim ``sd(a) > sd(b)``: Brown-Forsythe test, one-sided by the observed direction."""
    xa, xb = _clean(a), _clean(b)
    if len(xa) < 2 or len(xb) < 2:
        return Claim(text, "Brown-Forsythe (one-sided)", math.nan, math.nan, False, "too few runs")
    sa, sb = float(xa.std(ddof=1)), float(xb.std(ddof=1))
    if sa == 0 and sb == 0:
        return Claim(text, "Brown-Forsythe (one-sided)", math.nan, 1.0, False, "no spread")
    res = stats.levene(xa, xb, center="median")
    p2 = float(res.pvalue)
    # the direction of what the test compares: mean absolute deviations from the medians
    da = float(np.abs(xa - np.median(xa)).mean())
    db = float(np.abs(xb - np.median(xb)).mean())
    p = p2 / 2 if da > db else 1 - p2 / 2
    q = p2 / 2 if db > da else 1 - p2 / 2
    return Claim(
        text,
        "Brown-Forsythe (one-sided)",
        float(res.statistic),
        p,
        p < ALPHA_LEVEL,
        f"deviation from median {da:.4f} vs {db:.4f} (sd {sa:.4f} vs {sb:.4f})",
        p_opposite=q,
    )


def mean_positive(x: Sequence[float], text: str) -> Claim:
    """Claim ``mean(x) > 0``: one-sample t-test, one-sided."""
    a = _clean(x)
    if len(a) < 2:
        return Claim(text, "one-sample t (one-sided)", math.nan, math.nan, False, "too few runs")
    res = stats.ttest_1samp(a, 0.0, alternative="greater")
    p = float(res.pvalue)
    if math.isnan(p):
        p = 0.0 if a.mean() > 0 else 1.0
        q = 0.0 if a.mean() < 0 else 1.0
    else:
        q = float(stats.ttest_1samp(a, 0.0, alternative="less").pvalue)
    return Claim(
        text,
        "one-sample t (one-sided)",
        float(res.statistic),
        p,
        p < ALPHA_LEVEL,
        f"mean {a.mean():+.4f}",
        p_opposite=q,
    )


def unchanged(before: Sequence[float], after: Sequence[float], margin: float, text: str) -> Claim:
    """Claim that a measurement of the same runs is unchanged, within ``±margin``:
    paired two one-sided t-tests (TOST) on ``after − before``.

    Contradicted when the change is significantly beyond the margin (one side or the other).
    """
    b, a = np.asarray(before, dtype=float), np.asarray(after, dtype=float)
    keep = ~(np.isnan(a) | np.isnan(b))
    d = a[keep] - b[keep]
    name = f"paired TOST, margin ±{margin}"
    if len(d) < 2:
        return Claim(text, name, math.nan, math.nan, False, "too few runs")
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
        )
    p = max(
        float(stats.ttest_1samp(d, -margin, alternative="greater").pvalue),
        float(stats.ttest_1samp(d, margin, alternative="less").pvalue),
    )
    q = min(
        float(stats.ttest_1samp(d, margin, alternative="greater").pvalue),
        float(stats.ttest_1samp(d, -margin, alternative="less").pvalue),
    )
    return Claim(
        text,
        name,
        float(d.mean()),
        p,
        p < ALPHA_LEVEL,
        f"change {d.mean():+.4f} (before {b[keep].mean():.3f}, after {a[keep].mean():.3f})",
        p_opposite=q,
    )


def mean_curve(curves: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and 95 % CI band of equal-length curves (truncated to the shortest)."""
    n = min(len(c) for c in curves)
    a = np.vstack([c[:n] for c in curves])
    mean = a.mean(axis=0)
    if len(curves) < 2:
        return mean, mean, mean
    half = stats.t.ppf(0.975, len(curves) - 1) * a.std(axis=0, ddof=1) / math.sqrt(len(curves))
    return mean, mean - half, mean + half
