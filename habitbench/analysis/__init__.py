"""Offline analysis: everything here reads ROS 1 bags only.

* :mod:`habitbench.analysis.runs`: a set of bags into per-run summaries
  (:func:`~habitbench.analysis.runs.read_record`, the one function that computes a run's
  metrics from its bag), and grouping of runs;
* :mod:`habitbench.analysis.stats`: descriptions, tests and CI bands on plain values;
* :mod:`habitbench.analysis.findings`: the paper's three findings, tested on runs.

The names below are re-exported so that ``from habitbench.analysis import ...`` keeps working.
"""

from habitbench.analysis.findings import ALIKE_MARGIN, Finding, evaluate_findings
from habitbench.analysis.runs import (
    ANALYSED_TOPICS,
    BAG_SUFFIX,
    METRICS,
    POST_SHIFT_WINDOW,
    SLOPE_EVERY,
    RunResult,
    find_bags,
    group_by,
    metric,
    read_record,
    read_records,
    spec_label,
)
from habitbench.analysis.stats import (
    ALPHA_LEVEL,
    Claim,
    Description,
    alike,
    describe,
    greater,
    mean_curve,
    mean_positive,
    more_spread,
    unchanged,
)

__all__ = [
    "ALIKE_MARGIN",
    "ALPHA_LEVEL",
    "ANALYSED_TOPICS",
    "BAG_SUFFIX",
    "METRICS",
    "POST_SHIFT_WINDOW",
    "SLOPE_EVERY",
    "Claim",
    "Description",
    "Finding",
    "RunResult",
    "alike",
    "describe",
    "evaluate_findings",
    "find_bags",
    "greater",
    "group_by",
    "unchanged",
    "mean_curve",
    "mean_positive",
    "metric",
    "more_spread",
    "read_record",
    "read_records",
    "spec_label",
]
