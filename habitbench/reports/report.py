"""``report.md``: tables and tests of the paper's findings, made from bags only.

The text depends only on the runs and the protocol (no dates, no wall-clock times, fixed
float formats), so under the modelled time model the same command writes the same bytes.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from decision.experts.flexible import FlexibleParams
from habitbench.analysis.findings import (
    BREAK_THRESHOLD,
    CONTROLS,
    FRACTION,
    MARGIN,
    SPREAD_RATIO,
    Finding,
    evaluate_findings,
)
from habitbench.analysis.runs import RunResult, group_by, metric
from habitbench.analysis.stats import ALPHA_LEVEL, MIN_POWER, TARGET_POWER, Claim, describe
from habitbench.loop.episode import config_of
from habitbench.reports.plots import LABELS

if TYPE_CHECKING:  # types only: importing habitbench.studies.protocol at run time loads the runner
    from habitbench.studies.protocol import Protocol, ProtocolResult

#: columns of the per-group tables: (summary key, header)
COLUMNS: tuple[tuple[str, str], ...] = (
    ("slope_last15", "slope_last15"),
    ("slope_before_shift", "slope_before_shift"),
    ("loss_at_shift", "loss_at_shift"),
    ("blocks_pushed", "blocks pushed"),
    ("deciding_share", "deciding share"),
    ("states_seen", "states"),
)

#: MB settings the paper does not give, with the reason for our value
UNSTATED_MB = {
    "budget_s": "planning budget per decision; the paper bounds planning time without a value",
    "sigma": "σ of Eq. (9); not given in the paper",
    "tolerance": "convergence threshold of value iteration; not given",
    "max_sweeps": "hard cap on sweeps; not given",
    "warm_start": "planning starts from the previous Q; not stated",
    "backup": "Eq. (6) as printed (SPEC §3)",
    "focus": "focused planning, Eqs. (7)-(10), as in the paper",
}


def _p(p: float) -> str:
    if math.isnan(p):
        return "–"
    return f"{p:.2e}" if p < 1e-3 else f"{p:.4f}"


def _num(x: float, digits: int = 3) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def share_cell(runs: Sequence[RunResult]) -> str:
    """Mean expert share over runs, e.g. ``mb 0.50, mf 0.50``."""
    totals: dict[str, float] = {}
    for r in runs:
        for k, v in r.summary.get("expert_share", {}).items():
            totals[k] = totals.get(k, 0.0) + float(v)
    return ", ".join(f"{k} {v / len(runs):.3f}" for k, v in sorted(totals.items())) or "unknown"


def metrics_table(groups: Mapping[str, Sequence[RunResult]]) -> list[str]:
    """One row per group: mean ± sd [95 % CI] of each column, and the expert share."""
    head = "| run | n | " + " | ".join(h for _, h in COLUMNS) + " | expert share |"
    lines = [head, "|" + "---|" * (len(COLUMNS) + 3)]
    for label, runs in groups.items():
        cells = []
        for key, _ in COLUMNS:
            d = describe(metric(runs, key))
            digits = (
                1
                if key in ("blocks_pushed", "states_seen")
                else 5
                if key == "deciding_share"
                else 3
            )
            cell = d.cell(digits)
            if d.n == 0 and any(key in r.summary for r in runs):
                cell = "unknown"  # the runs have it, but their bags could not tell it
            elif 0 < d.n < len(runs) and all(key in r.summary for r in runs):
                cell += f" (n={d.n})"  # some runs could not tell it
            cells.append(cell)
        lines.append(f"| {label} | {len(runs)} | " + " | ".join(cells) + f" | {share_cell(runs)} |")
    return lines


def _seeds(n: float) -> str:
    if math.isnan(n):
        return "–"
    return "> 100,000" if math.isinf(n) else f"{int(n)}"


def _controls_cell(c: Claim) -> str:
    if not c.controls:
        return "–"
    held = c.controls_hold
    if not held:
        return "holds for no control"
    return "**holds for the control too**: " + ", ".join(CONTROLS.get(h, h) for h in held)


def findings_section(findings: Sequence[Finding]) -> list[str]:
    lines = []
    for f in findings:
        lines += [
            f"### Finding {f.number}: **{f.verdict}** (intersection-union p = {_p(f.p_value)})",
            "",
            f"> {f.text}",
            "",
            "| claim | source | test | p | p (opposite) | observed | power at the margin | "
            f"seeds for {TARGET_POWER:.0%} power | verdict | negative controls | "
            f"{FRACTION} (sensitivity) |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for c in f.claims:
            margin = "" if math.isnan(c.margin) else f" (margin {c.margin:.4g})"
            lines.append(
                f"| {c.text} | {c.source} | {c.test}{margin} | {_p(c.p_value)} | "
                f"{_p(c.p_opposite)} | {c.detail} | {_num(c.power, 2)} | "
                f"{_seeds(c.seeds_needed)} | {c.verdict} | {_controls_cell(c)} | "
                f"{c.sensitivity.get(FRACTION, '–')} |"
            )
        lines.append("")
        if f.breaks:
            cells = "; ".join(
                f"{CONTROLS.get(k, LABELS.get(k, k))} {v.cell()}" for k, v in f.breaks.items()
            )
            lines += [
                f"Per seed (a seed breaks when its loss_at_shift > {BREAK_THRESHOLD}; "
                f"Clopper-Pearson 95 % interval of the fraction): {cells}.",
                "",
            ]
    return lines


TESTS_TEXT = (
    "Tests on the `paper`-parameter runs, level {alpha}, as the claims table of "
    "docs/paper.md fixes them before the runs; one measure for every claim, the paper's "
    "(section 4.4): the slope of a least-squares line through raw CR over the last 15 % of "
    "decisions (`slope_last15`) and, in the Speed Shift case, over the same length just before "
    "and just after the shift; `loss_at_shift` is the drop from the one to the other. Welch "
    "t-tests one-sided in the claimed direction; spread by the Brown-Forsythe test, one-sided "
    'by the mean deviation from the median it compares; "alike" by two one-sided Welch tests '
    "(TOST) within ±{margin}; \"MF's loss more than twice MB's\" as loss(MF) > 2·max(loss(MB), "
    "0), i.e. both loss(MF) > 2·loss(MB) and loss(MF) > 0 (intersection-union; when MB gains, "
    'twice its loss is no loss); "hardly affected" as loss(MB+MF) < {margin} (one-sided '
    "one-sample t). The margin {margin} reward per decision is 5 % of the Regular case's best "
    "rate (0.194); a larger spread means an sd ratio of at least {ratio}. Power: statsmodels' "
    "t-test power at the margin with the observed sds and these seeds (TOST: both one-sided "
    "tests at a true difference of 0; spread: the F-test of variances, an upper bound of "
    "Brown-Forsythe's; intersection-union: the smallest part's, an upper bound). Verdicts: "
    "*reproduced* (the test is significant), *underpowered* (it is not, and its power at the "
    "margin is below {min_power}: it could not have come out reproduced at these seeds; the "
    "opposite's p still shows the lean), *contradicted* (the test of the opposite is "
    "significant), *not reproduced* (neither). A finding is contradicted when one of the "
    "paper's claims is, else not reproduced when one is, else underpowered when one is, else "
    "reproduced; claims we add (source `added`) decide nothing. **Negative controls** "
    "(always-PushArm, a uniformly random policy, both ignoring every input) are tested in the "
    "place of each claim's subject: a claim a control satisfies is flagged. The fraction "
    "reading (each slope as a fraction of the best rate the belt allows at its speed) is a "
    "sensitivity column, never the verdict."
)


def by_controller_case(runs: Sequence[RunResult]) -> dict[tuple[str, str], list[RunResult]]:
    return group_by(runs, lambda r: (r.controller, r.case))


def labelled(groups: Mapping[tuple[str, str], Sequence[RunResult]]) -> dict[str, list]:
    return {f"{LABELS.get(c, c)} {case}": list(v) for (c, case), v in groups.items()}


def differing_parameters(protocol: Protocol) -> list[str]:
    """The report's list of every setting that is not the paper's, with its reason."""
    lines = ["| parameter | value here | paper | reason |", "|---|---|---|---|"]
    for key, value in sorted(getattr(protocol, "sets", {}).items()):
        lines.append(
            f"| `{key}` | {value} | (paper default) | set for this protocol "
            "(`--set`): an investigation, not the paper's setting |"
        )
    defaults = {f.name: f.default for f in dataclasses.fields(FlexibleParams)}
    for name, why in UNSTATED_MB.items():
        lines.append(f"| `mb.{name}` | {defaults[name]} | not given | {why} |")
    if getattr(protocol, "time_model", "modelled") != "none":
        lines.append(
            f"| time model | {protocol.time_model} | real time (ROS) | decision time "
            "charged to sim time (`decision/timing.py`); the paper's machine is "
            "unknown |"
        )
    if getattr(protocol, "decisions", 2500) != 2500 or getattr(protocol, "quick", False):
        lines.append(f"| decisions | {protocol.decisions} | 2500 | --quick smoke protocol |")
    sets = dict(getattr(protocol, "sets", {}))
    cfg = config_of({"task": "conveyor", "case": "regular", "sets": sets})
    ms = "/".join(f"{d * 1e-6:g}" for d in cfg.action_durations_ns)
    reading = sets.get(
        "task.timing",
        "paper"
        if cfg
        == config_of({"task": "conveyor", "case": "regular", "sets": {"task.timing": "paper"}})
        else "custom",
    )
    lines.append(
        f"| action durations (DN/LC/PA), jitter | {ms} ms; transport "
        f"{cfg.latency_jitter_ns * 1e-6:g} ms, late end "
        f"{cfg.action_jitter_ns * 1e-6:g} ms on average (timing `{reading}`) | "
        "State Max Duration 0.1 s; durations not given; ROS | docs/paper.md, "
        '"Reading of time" |'
    )
    lines.append("| zones | C_c [1.5, 2.5), C_a [5.5, 6.5) | one space each | tasks/conveyor.py |")
    return lines


def write_report(
    result: ProtocolResult, path: Path, command: str | None, figures: Sequence[Path] = ()
) -> Path:
    """Write ``report.md`` for a :class:`habitbench.studies.protocol.ProtocolResult`."""
    p = result.protocol
    paper_runs = result.phases.get("paper", [])
    groups = by_controller_case(paper_runs)
    lines = ["# habitbench: reproduction of Renaudo et al. (2014)", ""]
    if command:
        lines += ["Made by:", "", "```", command, "```", ""]
    lines += [
        f"Backend `{p.backend}`, time model `{p.time_model}`, {p.seeds} seeds per "
        f"evaluation group, {p.decisions} decisions per run, speed shift at decision "
        f"{p.shift_decision} to BS = {p.shift_speed}; search: {p.search_seeds} seeds per "
        f"grid point." + (" **Quick smoke protocol.**" if p.quick else ""),
        "",
        f"Runs: {result.computed + result.reused} finished, {len(result.failures)} failed.",
        "",
    ]
    if result.warnings:
        lines += ["## Warnings", ""] + [f"- {w}" for w in result.warnings] + [""]
    if result.failures:
        lines += ["## Failed runs", ""] + [f"- `{d}`: {e}" for d, e in result.failures] + [""]
    lines += [
        "## The paper's findings",
        "",
        TESTS_TEXT.format(
            alpha=ALPHA_LEVEL, margin=MARGIN, ratio=SPREAD_RATIO, min_power=MIN_POWER
        ),
        "",
    ]
    lines += findings_section(evaluate_findings(groups))
    lines += [
        "## Runs with the paper's parameters",
        "",
        "MF: α=0.1, γ=0.9999, τ=0.05; MB: α=0.5, γ=0.5, τ=0.1; MB+MF: both, random "
        "meta-controller (p_MB = 0.5); the negative controls always-PushArm and uniform "
        "random ignore every input. Cells: mean ± sd [95 % CI of the mean].",
        "",
    ]
    lines += metrics_table(labelled(groups)) + [""]
    best_runs = result.phases.get("best", [])
    if best_runs:
        lines += ["## Runs with the best parameters of the search", ""]
        for e, point in sorted(result.best_params.items()):
            lines.append(
                f"- {LABELS.get(e, e)}: " + ", ".join(f"{k}={v}" for k, v in sorted(point.items()))
            )
        best_groups = by_controller_case(best_runs)
        lines += [""] + metrics_table(labelled(best_groups)) + [""]
        lines += [
            "Findings 1 and 2 on these runs (finding 3 needs MB+MF, which the paper "
            "ran with its own parameters only):",
            "",
        ]
        lines += [
            line.replace("### Finding", "#### Best parameters: finding")
            for line in findings_section(evaluate_findings(best_groups, numbers=(1, 2)))
        ]
    if result.search:
        lines += [
            "## Parameter search (Regular case)",
            "",
            "Ranked by mean cumulative reward, then by its sd (lower first); top 5 and "
            "the paper's point.",
            "",
        ]
        from habitbench.studies.protocol import PAPER_PARAMS, point_name

        for expert, rows in sorted(result.search.items()):
            paper_name = point_name(PAPER_PARAMS[expert]) if expert in PAPER_PARAMS else ""
            lines += [
                f"### {LABELS.get(expert, expert)} ({len(rows)} points)",
                "",
                "| rank | parameters | runs | CR mean | CR sd | slope_last15 |",
                "|---|---|---|---|---|---|",
            ]
            for rank, row in enumerate(rows, 1):
                name = point_name(row.point)
                if rank <= 5 or name == paper_name:
                    mark = " (paper)" if name == paper_name else ""
                    lines.append(
                        f"| {rank} | {name}{mark} | {row.runs} | {_num(row.cr_mean, 2)} "
                        f"| {_num(row.cr_sd, 2)} | {_num(row.slope_mean, 4)} |"
                    )
            lines.append("")
    lines += ["## Settings that differ from the paper or that it does not give", ""]
    lines += differing_parameters(p) + [""]
    if figures:
        lines += ["## Figures", ""]
        for f in figures:
            rel = f.relative_to(path.parent) if f.is_relative_to(path.parent) else f
            lines.append(f"![{f.stem}]({rel})")
        lines.append("")
    path.write_text("\n".join(lines))
    return path
