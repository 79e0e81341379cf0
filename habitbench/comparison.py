"""The arbitration comparison's table, its bar and its figure, from the runs' metrics.

Columns, mean ± sd over seeds:

* ``slope_last15``: reward per decision at the end of the run (the paper's policy quality);
* ``post_shift_250`` (speed-shift): mean reward per decision over the 250 decisions from the
  shift on; ``loss_at_shift``: see :mod:`habitbench.metrics`;
* ``deciding_share``: share of sim time spent deciding (sum of decision latencies / sim time);
* ``planning_s``: total planning time, the sum of MB's latencies over the run (sim s);
* ``mb_share``: share of decisions MB controlled.

The bar, checked against the single experts (``mf``, ``mb``, when present): regular
``slope_last15`` ≥ 95 % of the best single expert's, speed-shift ``post_shift_250`` ≥ 95 % of
MB's, and ``planning_s`` ≤ 50 % of MB's in every case.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from habitbench.analysis.runs import RunResult

METRICS = (
    "slope_last15",
    "post_shift_250",
    "loss_at_shift",
    "deciding_share",
    "planning_s",
    "mb_share",
)


def comparison_row(result: RunResult) -> dict[str, float]:
    """The comparison's columns of one run, picked from its metrics (NaN where they do not
    apply: no shift within the run)."""
    s = result.summary
    return {
        "slope_last15": s["slope_last15"],
        "deciding_share": s["deciding_share"],
        "planning_s": s["planning_time_s"],
        "mb_share": float(s["expert_share"].get("mb", 0.0)),
        "post_shift_250": s.get("post_shift_250", math.nan),
        "loss_at_shift": s.get("loss_at_shift", math.nan),
    }


def _mean_sd(values: list[float]) -> tuple[float, float]:
    arr = np.array([v for v in values if not math.isnan(v)], dtype=float)
    if arr.size == 0:
        return math.nan, math.nan
    return float(arr.mean()), float(arr.std(ddof=1)) if arr.size > 1 else 0.0


def tabulate(rows: dict[tuple[str, str], list[dict[str, float]]]) -> dict[str, Any]:
    """Mean and sd of every metric per (case, controller)."""
    table: dict[str, Any] = {}
    for (case, ctrl), runs in rows.items():
        entry: dict[str, float] = {"runs": len(runs)}
        for m in METRICS:
            mean, sd = _mean_sd([r[m] for r in runs])
            entry[m] = mean
            entry[m + "_sd"] = sd
        table.setdefault(case, {})[ctrl] = entry
    return table


def check_bar(table: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The issue's bar for every controller, against the single experts mf and mb."""
    reg, shift = table.get("regular", {}), table.get("speed-shift", {})
    verdict: dict[str, dict[str, Any]] = {}
    controllers = sorted({c for case in table.values() for c in case})
    for c in controllers:
        v: dict[str, Any] = {}
        if "mf" in reg and "mb" in reg and c in reg:
            best = max(reg["mf"]["slope_last15"], reg["mb"]["slope_last15"])
            v["regular_vs_best"] = reg[c]["slope_last15"] / best
        if "mb" in shift and c in shift:
            v["post_shift_vs_mb"] = shift[c]["post_shift_250"] / shift["mb"]["post_shift_250"]
        ratios = [
            table[k][c]["planning_s"] / table[k]["mb"]["planning_s"]
            for k in table
            if c in table[k] and "mb" in table[k] and table[k]["mb"]["planning_s"] > 0
        ]
        if ratios:
            v["planning_vs_mb"] = max(ratios)
        if len(v) == 3:
            v["meets_bar"] = bool(
                v["regular_vs_best"] >= 0.95
                and v["post_shift_vs_mb"] >= 0.95
                and v["planning_vs_mb"] <= 0.5
            )
        verdict[c] = v
    return verdict


def _fmt(mean: float, sd: float, digits: int = 3) -> str:
    if math.isnan(mean):
        return "–"
    return f"{mean:.{digits}f} ± {sd:.{digits}f}"


def markdown(table: dict[str, Any], verdict: dict[str, dict[str, Any]], command: str) -> str:
    lines = [f"Command: `{command}`", ""]
    for case, ctrls in table.items():
        lines += [
            f"### {case}",
            "",
            "| controller | runs | slope_last15 | post_shift_250 | loss_at_shift | "
            "deciding_share (%) | planning_s | mb_share |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for c, e in ctrls.items():
            lines.append(
                f"| {c} | {e['runs']} | {_fmt(e['slope_last15'], e['slope_last15_sd'])} | "
                f"{_fmt(e['post_shift_250'], e['post_shift_250_sd'])} | "
                f"{_fmt(e['loss_at_shift'], e['loss_at_shift_sd'])} | "
                f"{_fmt(100 * e['deciding_share'], 100 * e['deciding_share_sd'], 4)} | "
                f"{_fmt(e['planning_s'], e['planning_s_sd'])} | "
                f"{_fmt(e['mb_share'], e['mb_share_sd'], 2)} |"
            )
        lines.append("")
    if any("meets_bar" in v for v in verdict.values()):
        lines += [
            "### The bar",
            "",
            "regular slope_last15 ≥ 95 % of the best single expert's; speed-shift "
            "post_shift_250 ≥ 95 % of MB's; planning_s ≤ 50 % of MB's in every case.",
            "",
            "| controller | regular / best | post-shift / MB | planning / MB | meets |",
            "|---|---|---|---|---|",
        ]
        for c, v in verdict.items():
            if "meets_bar" in v:
                lines.append(
                    f"| {c} | {v['regular_vs_best']:.2f} | {v['post_shift_vs_mb']:.2f}"
                    f" | {v['planning_vs_mb']:.2f} | "
                    f"{'yes' if v['meets_bar'] else 'no'} |"
                )
        lines.append("")
    return "\n".join(lines)


def figure(table: dict[str, Any], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [(case, "slope_last15") for case in table]
    if "speed-shift" in table:
        panels.append(("speed-shift", "post_shift_250"))
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 4.2), squeeze=False)
    for ax, (case, metric) in zip(axes[0], panels, strict=True):
        for c, e in table[case].items():
            ax.errorbar(
                e["planning_s"],
                e[metric],
                xerr=e["planning_s_sd"],
                yerr=e[metric + "_sd"],
                fmt="o",
                capsize=3,
                label=c,
            )
            ax.annotate(
                c,
                (e["planning_s"], e[metric]),
                textcoords="offset points",
                xytext=(4, 4),
                fontsize=8,
            )
        ax.set_xlabel("total planning time (sim s, MB latencies)")
        ax.set_ylabel(metric.replace("_", " ") + " (reward / decision)")
        ax.set_title(f"{case}: {metric}")
        ax.grid(alpha=0.3)
    axes[0][-1].legend(fontsize=7, loc="best")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
