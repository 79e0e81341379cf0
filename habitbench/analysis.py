"""Offline analysis: everything here reads ROS 1 bags only.

A bag written by the headless runner and a bag recorded live with ``rosbag record`` over the
ROS bridge carry the same topics, so they analyse the same way: :func:`read_record` turns a
bag into a :class:`RunResult` (the run's metrics recomputed with :mod:`habitbench.metrics`
from the recorded rewards, experts and latencies, plus the curves the figures need), and the
rest of the module aggregates results over seeds and tests the paper's three findings.

Statistics (scipy.stats):

* ``describe``: mean, sample sd, and the 95 % confidence interval of the mean
  (Student t, n − 1 degrees of freedom).
* Comparisons of two groups of runs: Welch's t-test (unequal variances), one-sided in the
  direction the paper claims. Spread: the Brown-Forsythe test (Levene, centre = median),
  made one-sided by halving p when the observed sd ratio goes the claimed way.
* A finding made of several claims is reproduced when every claim is; its p-value is the
  largest of the claims' p-values (intersection-union test).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from habitbench.episode import shift_of
from habitbench.metrics import slope_over_time, summarize
from recording import BagError, read_run
from recording import topics as T

BAG_SUFFIX = ".bag"
SLOPE_EVERY = 70  # decisions per window of Fig. 4b, as in the paper
ALPHA_LEVEL = 0.05

#: metrics tabulated in reports (key, label)
METRICS: tuple[tuple[str, str], ...] = (
    ("slope_last15", "slope_last15"),
    ("slope_before_shift", "slope_before_shift"),
    ("loss_at_shift", "loss_at_shift"),
    ("cumulative_reward", "CR"),
    ("blocks_pushed", "blocks pushed"),
    ("deciding_share", "deciding share"),
)


@dataclass
class RunResult:
    """One run, as read back from its bag."""

    path: str
    spec: dict[str, Any]
    summary: dict[str, Any]
    cumulative: np.ndarray  # CR after each decision
    slopes: np.ndarray  # CR slope in consecutive windows of SLOPE_EVERY decisions

    @property
    def controller(self) -> str:
        return str(self.spec.get("controller", "?"))

    @property
    def case(self) -> str:
        return str(self.spec.get("case", "?"))


#: what the analysis reads of a bag (actions and belt speed it does not need)
ANALYSED_TOPICS = (T.REWARD, T.EXPERT, T.LATENCY, T.BLOCKS, T.EXPERT_COST)


def find_bags(paths: Iterable[str | Path]) -> list[Path]:
    """Every ``.bag`` file given or found (recursively) under the given directories, sorted."""
    found: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found.extend(sorted(p.rglob(f"*{BAG_SUFFIX}")))
        else:
            found.append(p)
    return found


def read_record(path: str | Path) -> RunResult:
    """Read a run's bag (a ``.bag`` file or a run directory holding ``run.bag``).

    Raises:
        BagError: the bag is missing, truncated, corrupt, or not a habitbench run.
    """
    path = Path(path)
    bag = path / "run.bag" if path.is_dir() else path
    rec = read_run(bag, topics=ANALYSED_TOPICS)
    spec = dict(rec.info.get("spec", {}))
    n = rec.decisions
    shift = shift_of(spec)
    if rec.clock_ns.size:
        sim_time_s = float(rec.clock_ns.max()) * 1e-9
    else:
        sim_time_s = float(rec.decision_times_ns.max()) * 1e-9 if n else 0.0
    planning = 0.0
    if "mb" in rec.cost_roles and n:
        costs = rec.expert_cost[:, rec.cost_roles.index("mb")]
        planning = float(costs[costs >= 0].sum())
    blocks = (int(rec.blocks[-1, 0]), int(rec.blocks[-1, 1])) if n else None
    summary = summarize(rec.rewards, rec.experts, rec.latencies, sim_time_s, blocks,
                        shift, planning)
    _, slopes = slope_over_time(rec.rewards, SLOPE_EVERY)
    return RunResult(str(bag), spec, summary, np.cumsum(rec.rewards), slopes)


def read_records(paths: Iterable[str | Path]) -> tuple[list[RunResult], list[str]]:
    """Read many bags; unreadable ones become warnings (``path: reason``), never a crash."""
    results: list[RunResult] = []
    warnings: list[str] = []
    for bag in find_bags(paths):
        try:
            results.append(read_record(bag))
        except BagError as exc:
            warnings.append(str(exc))
    return results, warnings


# -- statistics -----------------------------------------------------------------------------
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


def metric(results: Sequence[RunResult], key: str) -> list[float]:
    """The values of summary ``key`` over ``results`` (NaN where a run lacks it)."""
    return [float(r.summary.get(key, math.nan)) for r in results]


@dataclass
class Claim:
    """One testable statement of a finding and its test."""

    text: str
    test: str
    statistic: float
    p_value: float
    holds: bool
    detail: str = ""


@dataclass
class Finding:
    """One of the paper's findings: reproduced when every claim holds."""

    number: int
    text: str
    claims: list[Claim] = field(default_factory=list)

    @property
    def reproduced(self) -> bool:
        return bool(self.claims) and all(c.holds for c in self.claims)

    @property
    def p_value(self) -> float:
        """Intersection-union p-value of the claims that are tests of a difference."""
        ps = [c.p_value for c in self.claims if not math.isnan(c.p_value)]
        return max(ps) if ps else math.nan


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


#: equivalence margin of "alike" claims, reward per decision (5 % of the regular optimum 0.194)
ALIKE_MARGIN = 0.01


def evaluate_findings(groups: dict[tuple[str, str], Sequence[RunResult]]) -> list[Finding]:
    """The paper's three findings, tested on runs grouped by ``(controller, case)``."""

    def m(ctl: str, case: str, key: str) -> list[float]:
        return metric(groups.get((ctl, case), []), key)

    reg, shift = "regular", "speed-shift"
    f1 = Finding(1, "Regular case: MF reaches better policies on average than MB, with a "
                    "larger spread of slopes.")
    f1.claims = [
        greater(m("mf", reg, "slope_last15"), m("mb", reg, "slope_last15"),
                "mean slope_last15: MF > MB"),
        more_spread(m("mf", reg, "slope_last15"), m("mb", reg, "slope_last15"),
                    "sd of slope_last15: MF > MB"),
    ]
    f2 = Finding(2, "Speed Shift case: the loss caused by the shift is more than twice as "
                    "large for MF as for MB; after the shift both perform alike until the end.")
    f2.claims = [
        greater(m("mf", shift, "loss_at_shift"), m("mb", shift, "loss_at_shift"),
                "loss_at_shift: MF > 2 × MB", b_factor=2.0),
        _positive(m("mf", shift, "loss_at_shift"),
                  "MF's CR breaks at the shift: loss_at_shift(MF) > 0"),
        alike(m("mf", shift, "slope_last15"), m("mb", shift, "slope_last15"),
              "after the shift, alike until the end: slope_last15 MF ≈ MB", ALIKE_MARGIN),
    ]
    f3 = Finding(3, "MB+MF (random meta-controller): in the Regular case better than MB alone "
                    "and worse than MF alone; in the Speed Shift case hardly affected by the "
                    "shift.")
    f3.claims = [
        greater(m("random", reg, "slope_last15"), m("mb", reg, "slope_last15"),
                "Regular slope_last15: MB+MF > MB"),
        greater(m("mf", reg, "slope_last15"), m("random", reg, "slope_last15"),
                "Regular slope_last15: MF > MB+MF"),
        greater(m("mf", shift, "loss_at_shift"), m("random", shift, "loss_at_shift"),
                "Speed Shift loss_at_shift: MF > MB+MF"),
        _not_positive(m("random", shift, "loss_at_shift"), ALIKE_MARGIN,
                      "hardly affected: loss_at_shift(MB+MF) < margin"),
    ]
    return [f1, f2, f3]


def _positive(x: Sequence[float], text: str) -> Claim:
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


def _not_positive(x: Sequence[float], margin: float, text: str) -> Claim:
    """Claim ``mean(x) < margin``: one-sample t-test, one-sided."""
    a = _clean(x)
    if len(a) < 2:
        return Claim(text, "one-sample t (one-sided)", math.nan, math.nan, False, "too few runs")
    res = stats.ttest_1samp(a, margin, alternative="less")
    p = float(res.pvalue)
    if math.isnan(p):
        p = 0.0 if a.mean() < margin else 1.0
    return Claim(f"{text} ({margin})", "one-sample t (one-sided)", float(res.statistic), p,
                 p < ALPHA_LEVEL, f"mean {a.mean():+.4f}")


def group_by(results: Iterable[RunResult], key: Any) -> dict[Any, list[RunResult]]:
    """Results grouped by ``key(result)``, groups and members in first-seen order."""
    out: dict[Any, list[RunResult]] = {}
    for r in results:
        out.setdefault(key(r), []).append(r)
    return out


def spec_label(r: RunResult) -> tuple[str, str, str]:
    """(controller, case, parameters) of a run, from the spec in its bag."""
    sets = r.spec.get("sets", {}) or {}
    params = ",".join(f"{k}={v}" for k, v in sorted(sets.items()))
    return r.controller, r.case, params


def mean_curve(curves: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and 95 % CI band of equal-length curves (truncated to the shortest)."""
    n = min(len(c) for c in curves)
    a = np.vstack([c[:n] for c in curves])
    mean = a.mean(axis=0)
    if len(curves) < 2:
        return mean, mean, mean
    half = stats.t.ppf(0.975, len(curves) - 1) * a.std(axis=0, ddof=1) / math.sqrt(len(curves))
    return mean, mean - half, mean + half
