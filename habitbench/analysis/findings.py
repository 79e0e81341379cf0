"""The paper's three findings (Renaudo et al. 2014), as tests on runs grouped by
``(controller, case)``.

Every claim is tested as the paper words it, on the paper's own measure (section 4.4: the
slope of a linear fit of raw CR over the last 15 % of decisions; for the Speed Shift case the
same fit over the same length just before and just after the shift, "loss" being the drop
from the one to the other). The claims table of ``docs/paper.md`` fixes each test, margin and
power before the runs; this module is that table in code.

Each claim has a verdict (:data:`~habitbench.analysis.stats.VERDICTS`). Only the statements
the paper makes (``source="paper"``) decide a finding: *contradicted* when any is, else *not
reproduced* when any adequately powered one is not, else *underpowered* when any could not
have come out reproduced at these seeds, else *reproduced*; its p-value is the largest of
theirs (intersection-union test). Claims we add (``source="added"``) decide nothing.

Negative controls (a policy that ignores every input: always-PushArm; a uniformly random
one) are tested in the place of each claim's subject; a claim a control also satisfies is
flagged beside its verdict (it does not need what the paper says explains it). The reading of
the shift claims as a fraction of the best rate the belt allows at each speed is a
sensitivity column, never the verdict.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

from habitbench.analysis.runs import RunResult, metric
from habitbench.analysis.stats import (
    CONTRADICTED,
    NO_DATA,
    NOT_REPRODUCED,
    REPRODUCED,
    UNDERPOWERED,
    BreakView,
    Claim,
    alike,
    all_of,
    break_view,
    greater,
    mean_below,
    mean_positive,
    more_spread,
)

#: the smallest difference of CR slopes the claims count, reward per decision: 5 % of the
#: Regular case's best rate (0.194), for "better", "worse", "breaks", "alike", "hardly
#: affected" and the ratio claim alike (docs/paper.md, "The claims, fixed before the runs")
MARGIN = 0.01
ALIKE_MARGIN = MARGIN  # kept: the name earlier reports and docs use
#: the smallest ratio of sds that "a larger spread" counts (half again as wide)
SPREAD_RATIO = 1.5
#: the Regular case's best rate, the unit of the fraction reading's margin
REGULAR_OPTIMUM = 0.194
#: the negative controls, by the controller names the protocol runs them under
CONTROLS = {"always-push": "always-PushArm", "uniform": "uniform random policy"}
#: per-seed views: a seed "breaks" when its loss at the shift exceeds the margin
BREAK_THRESHOLD = MARGIN

Getter = Callable[[str, str, str], list[float]]


@dataclass
class Finding:
    """One of the paper's findings, its claims and its per-seed views."""

    number: int
    text: str
    claims: list[Claim] = field(default_factory=list)
    #: controller -> the seeds whose loss at the shift exceeds the margin (findings 2 and 3)
    breaks: dict[str, BreakView] = field(default_factory=dict)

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
            return NO_DATA
        for v in (CONTRADICTED, NOT_REPRODUCED, UNDERPOWERED, NO_DATA):
            if v in verdicts:
                return v
        return REPRODUCED

    @property
    def p_value(self) -> float:
        """Intersection-union p-value of the paper's claims."""
        ps = [c.p_value for c in self.paper_claims if not math.isnan(c.p_value)]
        return max(ps) if ps else math.nan


@dataclass(frozen=True)
class ClaimSpec:
    """One claim of the claims table: its finding, words, subject and test.

    ``subject`` is the controller the claim is about: a negative control takes its place.
    ``build`` makes the claim from a getter ``m(controller, case, key)``; ``sensitivity``
    maps another reading's name to a builder of the same claim on that reading's measure.
    """

    finding: int
    text: str
    subject: str
    build: Callable[[Getter], Claim]
    source: str = "paper"
    sensitivity: Mapping[str, Callable[[Getter], Claim]] = field(default_factory=dict)


REG, SHIFT = "regular", "speed-shift"


def _fraction_loss(m: Getter, ctl: str) -> list[float]:
    """Per run: the slope's drop across the shift as a fraction of each speed's best rate."""
    before = m(ctl, SHIFT, "fraction_before_shift")
    after = m(ctl, SHIFT, "fraction_after_shift")
    return [b - a for b, a in zip(before, after, strict=True)]


def _loss_twice(loss: Callable[[Getter, str], list[float]], margin: float) -> Callable:
    """ "MF's loss is more than twice MB's", defined for every sign: ``loss(MF) >
    2·max(loss(MB), 0)``, i.e. both ``loss(MF) > 2·loss(MB)`` and ``loss(MF) > 0`` (when MB
    gains, "twice MB's loss" is no loss at all, and MF must lose)."""

    def build(m: Getter) -> Claim:
        mf, mb = loss(m, "mf"), loss(m, "mb")
        return all_of(
            [
                greater(mf, mb, "loss MF > 2 × loss MB", b_factor=2.0, margin=margin),
                mean_positive(mf, "loss MF > 0", margin=margin),
            ],
            "loss_at_shift: MF > 2 × max(MB, 0)",
        )

    return build


def _raw_loss(m: Getter, ctl: str) -> list[float]:
    return m(ctl, SHIFT, "loss_at_shift")


FRACTION = "fraction of the belt's bound"
FRACTION_MARGIN = MARGIN / REGULAR_OPTIMUM

CLAIMS: tuple[ClaimSpec, ...] = (
    ClaimSpec(
        1,
        "mean slope_last15: MF > MB",
        "mf",
        lambda m: greater(
            m("mf", REG, "slope_last15"), m("mb", REG, "slope_last15"), "", margin=MARGIN
        ),
    ),
    ClaimSpec(
        1,
        "spread of slope_last15: MF > MB",
        "mf",
        lambda m: more_spread(
            m("mf", REG, "slope_last15"), m("mb", REG, "slope_last15"), "", ratio=SPREAD_RATIO
        ),
    ),
    ClaimSpec(
        2,
        "the loss at the shift is more than twice as large for MF as for MB: "
        "loss MF > 2 × max(loss MB, 0)",
        "mf",
        _loss_twice(_raw_loss, MARGIN),
        sensitivity={FRACTION: _loss_twice(_fraction_loss, FRACTION_MARGIN)},
    ),
    ClaimSpec(
        2,
        "MF's CR breaks at the shift: mean loss_at_shift(MF) > 0",
        "mf",
        lambda m: mean_positive(_raw_loss(m, "mf"), "", margin=MARGIN),
        sensitivity={
            FRACTION: lambda m: mean_positive(_fraction_loss(m, "mf"), "", FRACTION_MARGIN)
        },
    ),
    ClaimSpec(
        2,
        "after the shift, alike until the end: slope_last15 MF ≈ MB (±0.01)",
        "mf",
        lambda m: alike(m("mf", SHIFT, "slope_last15"), m("mb", SHIFT, "slope_last15"), "", MARGIN),
    ),
    ClaimSpec(
        3,
        "Regular slope_last15: MB+MF > MB",
        "random",
        lambda m: greater(
            m("random", REG, "slope_last15"), m("mb", REG, "slope_last15"), "", margin=MARGIN
        ),
    ),
    ClaimSpec(
        3,
        "Regular slope_last15: MF > MB+MF",
        "random",
        lambda m: greater(
            m("mf", REG, "slope_last15"), m("random", REG, "slope_last15"), "", margin=MARGIN
        ),
    ),
    ClaimSpec(
        3,
        "Speed Shift, hardly affected: loss_at_shift(MB+MF) < 0.01",
        "random",
        lambda m: mean_below(_raw_loss(m, "random"), MARGIN, "", at=0.0),
        sensitivity={
            FRACTION: lambda m: mean_below(_fraction_loss(m, "random"), FRACTION_MARGIN, "", at=0.0)
        },
    ),
    ClaimSpec(
        3,
        "Speed Shift loss_at_shift: MF > MB+MF",
        "random",
        lambda m: greater(_raw_loss(m, "mf"), _raw_loss(m, "random"), "", margin=MARGIN),
        source="added",
    ),
)

FINDING_TEXTS = {
    1: "Regular case: MF reaches better policies on average than MB, with a larger spread "
    "of slopes.",
    2: "Speed Shift case: MF's CR breaks at the shift; the loss caused by the change is more "
    "than twice as large for MF as for MB; after the shift both perform alike until the end.",
    3: "MB+MF (random meta-controller): in the Regular case better than MB alone and worse "
    "than MF alone; in the Speed Shift case hardly affected by the shift.",
}


def getter(groups: Mapping[tuple[str, str], Sequence[RunResult]]) -> Getter:
    """``m(controller, case, key)``: the values of a summary field in one group."""

    def m(ctl: str, case: str, key: str) -> list[float]:
        return metric(groups.get((ctl, case), []), key)

    return m


def substituted(m: Getter, subject: str, control: str) -> Getter:
    """``m`` with ``control``'s runs in the place of ``subject``'s."""

    def sub(ctl: str, case: str, key: str) -> list[float]:
        return m(control if ctl == subject else ctl, case, key)

    return sub


def evaluate_claim(spec: ClaimSpec, m: Getter, controls: Sequence[str]) -> Claim:
    """One claim, with its negative controls and sensitivity readings."""
    claim = spec.build(m)
    claim.text, claim.source = spec.text, spec.source
    for control in controls:
        claim.controls[control] = spec.build(substituted(m, spec.subject, control)).holds
    for name, build in spec.sensitivity.items():
        claim.sensitivity[name] = build(m).verdict
    return claim


def evaluate_findings(
    groups: Mapping[tuple[str, str], Sequence[RunResult]],
    numbers: Sequence[int] = (1, 2, 3),
) -> list[Finding]:
    """The paper's findings ``numbers``, tested on runs grouped by ``(controller, case)``.

    Negative controls are those of :data:`CONTROLS` that have runs in both cases.
    """
    m = getter(groups)
    controls = [c for c in CONTROLS if all(groups.get((c, k)) for k in (REG, SHIFT))]
    findings = {n: Finding(n, FINDING_TEXTS[n]) for n in numbers}
    for spec in CLAIMS:
        if spec.finding in findings:
            findings[spec.finding].claims.append(evaluate_claim(spec, m, controls))
    for n, ctls in ((2, ("mf", "mb")), (3, ("random",))):
        if n in findings:
            for ctl in (*ctls, *controls):
                if groups.get((ctl, SHIFT)):
                    findings[n].breaks[ctl] = break_view(_raw_loss(m, ctl), BREAK_THRESHOLD)
    return [findings[n] for n in numbers]
