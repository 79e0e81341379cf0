"""The paper's three findings (Renaudo et al. 2014), as tests on runs grouped by
``(controller, case)``.

Each claim has a verdict (reproduced, not reproduced, contradicted: see
:mod:`habitbench.analysis.stats`). Only the statements the paper makes (``source="paper"``)
decide a finding: it is *reproduced* when every one of them is, *contradicted* when any is,
else *not reproduced*; its p-value is the largest of theirs (intersection-union test).
Claims we add (``source="added"``) are reported beside them and decide nothing.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from habitbench.analysis.runs import RunResult, metric
from habitbench.analysis.stats import (
    CONTRADICTED,
    NOT_REPRODUCED,
    REPRODUCED,
    Claim,
    alike,
    greater,
    mean_positive,
    more_spread,
    unchanged,
)

#: equivalence margin of "alike" claims, reward per decision (5 % of the regular optimum 0.194)
ALIKE_MARGIN = 0.01
#: equivalence margin of "hardly affected": the slope as a fraction of the optimum may change
#: by less than 10 percentage points across the shift
HARDLY_MARGIN = 0.10


@dataclass
class Finding:
    """One of the paper's findings: reproduced when every claim holds."""

    number: int
    text: str
    claims: list[Claim] = field(default_factory=list)

    @property
    def paper_claims(self) -> list[Claim]:
        return [c for c in self.claims if c.source == "paper"]

    @property
    def reproduced(self) -> bool:
        return self.verdict == REPRODUCED

    @property
    def verdict(self) -> str:
        verdicts = [c.verdict for c in self.paper_claims]
        if not verdicts:
            return NOT_REPRODUCED
        if CONTRADICTED in verdicts:
            return CONTRADICTED
        return REPRODUCED if all(v == REPRODUCED for v in verdicts) else NOT_REPRODUCED

    @property
    def p_value(self) -> float:
        """Intersection-union p-value of the paper's claims."""
        ps = [c.p_value for c in self.paper_claims if not math.isnan(c.p_value)]
        return max(ps) if ps else math.nan


def added(claim: Claim) -> Claim:
    """Mark a claim as ours: reported, but it decides no finding."""
    claim.source = "added"
    return claim


def evaluate_findings(groups: Mapping[tuple[str, str], Sequence[RunResult]]) -> list[Finding]:
    """The paper's three findings, tested on runs grouped by ``(controller, case)``."""

    def m(ctl: str, case: str, key: str) -> list[float]:
        return metric(groups.get((ctl, case), []), key)

    reg, shift = "regular", "speed-shift"
    f1 = Finding(
        1,
        "Regular case: MF reaches better policies on average than MB, with a "
        "larger spread of slopes.",
    )
    f1.claims = [
        greater(
            m("mf", reg, "slope_last15"), m("mb", reg, "slope_last15"), "mean slope_last15: MF > MB"
        ),
        more_spread(
            m("mf", reg, "slope_last15"),
            m("mb", reg, "slope_last15"),
            "sd of slope_last15: MF > MB",
        ),
    ]
    f2 = Finding(
        2,
        "Speed Shift case: the loss caused by the shift is more than twice as "
        "large for MF as for MB; after the shift both perform alike until the end.",
    )
    f2.claims = [
        greater(
            m("mf", shift, "loss_at_shift"),
            m("mb", shift, "loss_at_shift"),
            "loss_at_shift: MF > 2 × MB",
            b_factor=2.0,
        ),
        mean_positive(
            m("mf", shift, "loss_at_shift"), "MF's CR breaks at the shift: loss_at_shift(MF) > 0"
        ),
        alike(
            m("mf", shift, "slope_last15"),
            m("mb", shift, "slope_last15"),
            "after the shift, alike until the end: slope_last15 MF ≈ MB",
            ALIKE_MARGIN,
        ),
    ]
    f3 = Finding(
        3,
        "MB+MF (random meta-controller): in the Regular case better than MB alone "
        "and worse than MF alone; in the Speed Shift case hardly affected by the "
        "shift.",
    )
    f3.claims = [
        greater(
            m("random", reg, "slope_last15"),
            m("mb", reg, "slope_last15"),
            "Regular slope_last15: MB+MF > MB",
        ),
        greater(
            m("mf", reg, "slope_last15"),
            m("random", reg, "slope_last15"),
            "Regular slope_last15: MF > MB+MF",
        ),
        unchanged(
            m("random", shift, "fraction_before_shift"),
            m("random", shift, "fraction_after_shift"),
            HARDLY_MARGIN,
            "Speed Shift, hardly affected: MB+MF's slope as a fraction of the optimum, "
            "just after vs just before the shift",
        ),
        added(
            greater(
                m("mf", shift, "loss_at_shift"),
                m("random", shift, "loss_at_shift"),
                "Speed Shift loss_at_shift: MF > MB+MF",
            )
        ),
    ]
    return [f1, f2, f3]
