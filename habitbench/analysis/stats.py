"""Statistics (scipy.stats) on plain sequences of values: descriptions, tests, CI bands.

* :func:`describe`: mean, sample sd, and the 95 % confidence interval of the mean
  (Student t, n − 1 degrees of freedom).
* Comparisons of two groups: Welch's t-test (unequal variances), one-sided in the claimed
  direction (:func:`greater`); equivalence within a margin by two one-sided Welch tests
  (:func:`alike`); spread by the Brown-Forsythe test (Levene, centre = median), made
  one-sided by halving p when the observed sd ratio goes the claimed way
  (:func:`more_spread`).
* One group against a constant: one-sample t-tests, one-sided (:func:`mean_positive`,
  :func:`mean_below`).

Every test returns a :class:`Claim`; NaN values are ignored, and fewer than two values make
a claim that does not hold ("too few runs").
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
        return (f"{f.format(self.mean)} ± {f.format(self.sd)} "
                f"[{f.format(self.ci_low)}, {f.format(self.ci_high)}]")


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


@dataclass
class Claim:
    """One testable statement and its test."""

    text: str
    test: str
    statistic: float
    p_value: float
    holds: bool
    detail: str = ""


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
    return Claim(text, "Welch t (one-sided)", t, p, p < ALPHA_LEVEL,
                 f"{xa.mean():.4f} vs {xb.mean():.4f}")


def alike(a: Sequence[float], b: Sequence[float], text: str, margin: float) -> Claim:
    """Claim ``|mean(a) − mean(b)| < margin``: equivalence by two one-sided Welch tests (TOST).

    The p-value is the larger of the two one-sided tests of H0: the difference is at least
    ``margin`` (in either direction); a small p supports "alike".
    """
    xa, xb = _clean(a), _clean(b)
    if len(xa) < 2 or len(xb) < 2:
        return Claim(text, f"TOST Welch, margin ±{margin}", math.nan, math.nan, False,
                     "too few runs")
    lo = stats.ttest_ind(xa + margin, xb, equal_var=False, alternative="greater")
    hi = stats.ttest_ind(xa - margin, xb, equal_var=False, alternative="less")
    p = max(float(lo.pvalue), float(hi.pvalue))
    diff = float(xa.mean() - xb.mean())
    return Claim(text, f"TOST Welch, margin ±{margin}", diff, p, p < ALPHA_LEVEL,
                 f"difference {diff:+.4f}")


def more_spread(a: Sequence[float], b: Sequence[float], text: str) -> Claim:
    """Claim ``sd(a) > sd(b)``: Brown-Forsythe test, one-sided by the observed direction."""
    xa, xb = _clean(a), _clean(b)
    if len(xa) < 2 or len(xb) < 2:
        return Claim(text, "Brown-Forsythe (one-sided)", math.nan, math.nan, False,
                     "too few runs")
    sa, sb = float(xa.std(ddof=1)), float(xb.std(ddof=1))
    if sa == 0 and sb == 0:
        return Claim(text, "Brown-Forsythe (one-sided)", math.nan, 1.0, False, "no spread")
    res = stats.levene(xa, xb, center="median")
    p2 = float(res.pvalue)
    p = p2 / 2 if sa > sb else 1 - p2 / 2
    return Claim(text, "Brown-Forsythe (one-sided)", float(res.statistic), p, p < ALPHA_LEVEL,
                 f"sd {sa:.4f} vs {sb:.4f}")


def mean_positive(x: Sequence[float], text: str) -> Claim:
    """Claim ``mean(x) > 0``: one-sample t-test, one-sided."""
    a = _clean(x)
    if len(a) < 2:
        return Claim(text, "one-sample t (one-sided)", math.nan, math.nan, False, "too few runs")
    res = stats.ttest_1samp(a, 0.0, alternative="greater")
    p = float(res.pvalue)
    if math.isnan(p):
        p = 0.0 if a.mean() > 0 else 1.0
    return Claim(text, "one-sample t (one-sided)", float(res.statistic), p, p < ALPHA_LEVEL,
                 f"mean {a.mean():+.4f}")


def mean_below(x: Sequence[float], margin: float, text: str) -> Claim:
    """Claim ``mean(x) < margin``: one-sample t-test, one-sided (``margin`` ends the text)."""
    a = _clean(x)
    if len(a) < 2:
        return Claim(text, "one-sample t (one-sided)", math.nan, math.nan, False, "too few runs")
    res = stats.ttest_1samp(a, margin, alternative="less")
    p = float(res.pvalue)
    if math.isnan(p):
        p = 0.0 if a.mean() < margin else 1.0
    return Claim(f"{text} ({margin})", "one-sample t (one-sided)", float(res.statistic), p,
                 p < ALPHA_LEVEL, f"mean {a.mean():+.4f}")


def mean_curve(curves: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and 95 % CI band of equal-length curves (truncated to the shortest)."""
    n = min(len(c) for c in curves)
    a = np.vstack([c[:n] for c in curves])
    mean = a.mean(axis=0)
    if len(curves) < 2:
        return mean, mean, mean
    half = stats.t.ppf(0.975, len(curves) - 1) * a.std(axis=0, ddof=1) / math.sqrt(len(curves))
    return mean, mean - half, mean + half
