"""The arbitration comparison's table, its bar and its figure, from the runs' metrics.

Columns, mean ± sd over seeds:

* ``window_reward``: mean reward per decision over the window the bar reads: the whole run
  in a case without a change (``regular``), the 250 decisions from the change on in a change
  case (``speed-shift``, ``devaluation``, ...);
* ``slope_last15``: reward per decision at the end of the run (the paper's policy quality);
* ``post_shift_250`` (change cases): mean reward per decision over the 250 decisions from
  the change on; ``loss_at_shift``: see :mod:`habitbench.metrics`;
* ``deciding_s``: deliberation, the total decision latency over the run (sim s);
* ``deciding_share``: share of sim time spent deciding (``deciding_s`` / sim time);
* ``planning_s``: total planning time, the sum of MB's latencies over the run (sim s);
* ``mb_share``: share of decisions MB controlled.

The bar (:func:`check_bar`), per case against the best single expert *in that case* (the
better of ``mf`` and ``mb`` by ``window_reward``): a controller **keeps** ``1 + (W − B)/|B|``
of the best single expert's reward B (``W/B`` when B > 0; rewards can be negative after a
devaluation, where keeping 95 % means at most 5 % worse), and spends ``deciding_s`` relative
to MB alone's. It **meets the bar** when it keeps ≥ 95 % in every case at ≤ 50 % of MB's
deliberation in every case. It **beats both single experts** in a case when its
``window_reward`` is greater than each one's by a one-sided Welch test
(``scipy.stats.ttest_ind(equal_var=False, alternative="greater")``) at p < 0.05 over the
seeds (20 by default).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from habitbench.analysis.runs import RunResult

METRICS = (
    "window_reward",
    "slope_last15",
    "post_shift_250",
    "loss_at_shift",
    "deciding_s",
    "deciding_share",
    "planning_s",
    "mb_share",
)
#: the bar: share of the best single expert's reward kept, in every case ...
KEEP_BAR = 0.95
#: ... at most this share of MB alone's deliberation, in every case
DELIBERATION_BAR = 0.5
#: the one-sided Welch test's level for "beats both single experts"
ALPHA = 0.05
SINGLE_EXPERTS = ("mf", "mb")


def comparison_row(result: RunResult) -> dict[str, float]:
    """The comparison's columns of one run, picked from its metrics (NaN where they do not
    apply: no change within the run). ``window_reward`` is the bar's: the post-change 250
    decisions when the run has a change, else the whole run."""
    s = result.summary
    post = s.get("post_shift_250", math.nan)
    n = s.get("decisions", 0)
    whole = s["cumulative_reward"] / n if n and "cumulative_reward" in s else math.nan
    return {
        "window_reward": whole if math.isnan(post) else post,
        "slope_last15": s["slope_last15"],
        "deciding_s": s.get("deciding_time_s", math.nan),
        "deciding_share": s["deciding_share"],
        "planning_s": s["planning_time_s"],
        "mb_share": float(s["expert_share"].get("mb", 0.0)),
        "post_shift_250": post,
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


def kept(value: float, best: float) -> float:
    """The share of the best single expert's reward ``best`` that ``value`` keeps:
    ``1 + (value − best)/|best|`` (``value/best`` for a positive best; NaN for a best of 0)."""
    if best == 0 or math.isnan(best) or math.isnan(value):
        return math.nan
    return 1.0 + (value - best) / abs(best)


def welch_greater(a: list[float], b: list[float]) -> float:
    """p-value of the one-sided Welch test that mean(a) > mean(b) (NaN with < 2 values)."""
    from scipy.stats import ttest_ind

    x = np.array([v for v in a if not math.isnan(v)], dtype=float)
    y = np.array([v for v in b if not math.isnan(v)], dtype=float)
    if len(x) < 2 or len(y) < 2:
        return math.nan
    if np.ptp(x) == 0 and np.ptp(y) == 0:  # no spread: the test is undefined, the means say
        return 0.0 if x[0] > y[0] else 1.0
    return float(ttest_ind(x, y, equal_var=False, alternative="greater").pvalue)


def check_bar(
    table: dict[str, Any], rows: dict[tuple[str, str], list[dict[str, float]]] | None = None
) -> dict[str, dict[str, Any]]:
    """The bar for every controller, case by case against the single experts mf and mb.

    Per case: ``best`` (which single expert), ``kept`` (share of its reward kept),
    ``deliberation_vs_mb``, and with the per-seed ``rows`` the Welch p-values against each
    single expert and ``beats_both``. Overall: ``meets_bar`` (only when every case has both
    single experts), ``worst_kept``, ``max_deliberation_vs_mb``, ``beats_both_in``.
    """
    verdict: dict[str, dict[str, Any]] = {}
    controllers = list(dict.fromkeys(c for case in table.values() for c in case))
    for c in controllers:
        cases: dict[str, dict[str, Any]] = {}
        complete = True
        for case, ctrls in table.items():
            if c not in ctrls or not all(e in ctrls for e in SINGLE_EXPERTS):
                complete = False
                continue
            best = max(SINGLE_EXPERTS, key=lambda e: ctrls[e]["window_reward"])
            v: dict[str, Any] = {
                "best": best,
                "kept": kept(ctrls[c]["window_reward"], ctrls[best]["window_reward"]),
            }
            mb_deliberation = ctrls["mb"]["deciding_s"]
            v["deliberation_vs_mb"] = (
                ctrls[c]["deciding_s"] / mb_deliberation if mb_deliberation > 0 else math.nan
            )
            if rows is not None and c not in SINGLE_EXPERTS:
                mine = [r["window_reward"] for r in rows.get((case, c), [])]
                for e in SINGLE_EXPERTS:
                    v[f"p_vs_{e}"] = welch_greater(
                        mine, [r["window_reward"] for r in rows.get((case, e), [])]
                    )
                v["beats_both"] = bool(all(v[f"p_vs_{e}"] < ALPHA for e in SINGLE_EXPERTS))
            cases[case] = v
        out: dict[str, Any] = {"cases": cases, "single_expert": c in SINGLE_EXPERTS}
        if cases:
            out["worst_kept"] = min(v["kept"] for v in cases.values())
            out["max_deliberation_vs_mb"] = max(v["deliberation_vs_mb"] for v in cases.values())
            out["beats_both_in"] = [k for k, v in cases.items() if v.get("beats_both")]
        if complete and cases:
            out["meets_bar"] = bool(
                all(v["kept"] >= KEEP_BAR for v in cases.values())
                and all(v["deliberation_vs_mb"] <= DELIBERATION_BAR for v in cases.values())
            )
        verdict[c] = out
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
            "| controller | runs | window_reward | slope_last15 | post_shift_250 | loss_at_shift | "
            "deciding_s | deciding_share (%) | planning_s | mb_share |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for c, e in ctrls.items():
            lines.append(
                f"| {c} | {e['runs']} | {_fmt(e['window_reward'], e['window_reward_sd'])} | "
                f"{_fmt(e['slope_last15'], e['slope_last15_sd'])} | "
                f"{_fmt(e['post_shift_250'], e['post_shift_250_sd'])} | "
                f"{_fmt(e['loss_at_shift'], e['loss_at_shift_sd'])} | "
                f"{_fmt(e['deciding_s'], e['deciding_s_sd'])} | "
                f"{_fmt(100 * e['deciding_share'], 100 * e['deciding_share_sd'], 4)} | "
                f"{_fmt(e['planning_s'], e['planning_s_sd'])} | "
                f"{_fmt(e['mb_share'], e['mb_share_sd'], 2)} |"
            )
        lines.append("")
    cases = [k for k in table if any(k in v.get("cases", {}) for v in verdict.values())]
    if cases:
        lines += [
            "### The bar",
            "",
            "Per case, the share of the best single expert's reward kept over the bar's window "
            "(the whole run without a change, the 250 decisions from the change on otherwise; "
            "`1 + (W − B)/|B|`, = W/B for B > 0) / deliberation (total decision latency) "
            f"relative to MB alone's. Meets the bar: kept ≥ {KEEP_BAR:.0%} in every case at ≤ "
            f"{DELIBERATION_BAR:.0%} of MB's deliberation in every case. **beats both**: "
            "window reward greater than MF's and than MB's, one-sided Welch test p < "
            f"{ALPHA} against each (p-values: the larger of the two).",
            "",
            "| controller | "
            + " | ".join(f"{k} (best: {_best(verdict, k)})" for k in cases)
            + " | meets | beats both single experts in |",
            "|---|" + "---|" * len(cases) + "---|---|",
        ]
        for c, v in verdict.items():
            cells = []
            for k in cases:
                cv = v.get("cases", {}).get(k)
                if cv is None:
                    cells.append("–")
                    continue
                cell = f"{cv['kept']:.2f} / {cv['deliberation_vs_mb']:.2f}"
                if "p_vs_mf" in cv:
                    p = max(cv["p_vs_mf"], cv["p_vs_mb"])
                    cell += f" {'**beats both**' if cv['beats_both'] else ''} (p {p:.2g})"
                cells.append(cell.replace("  ", " "))
            meets = "–" if "meets_bar" not in v else ("**yes**" if v["meets_bar"] else "no")
            if v.get("single_expert"):
                meets += " (single expert)"
            beats = ", ".join(v.get("beats_both_in", [])) or "–"
            name = f"({c} alone)" if v.get("single_expert") else c
            lines.append(f"| {name} | " + " | ".join(cells) + f" | {meets} | {beats} |")
        lines.append("")
    return "\n".join(lines)


def _best(verdict: dict[str, dict[str, Any]], case: str) -> str:
    for v in verdict.values():
        if case in v.get("cases", {}):
            return str(v["cases"][case]["best"]).upper()
    return "?"


def figure(table: dict[str, Any], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [(case, "window_reward") for case in table]
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 4.2), squeeze=False)
    for ax, (case, metric) in zip(axes[0], panels, strict=True):
        for c, e in table[case].items():
            ax.errorbar(
                e["deciding_s"],
                e[metric],
                xerr=e["deciding_s_sd"],
                yerr=e[metric + "_sd"],
                fmt="o",
                capsize=3,
                label=c,
            )
            ax.annotate(
                c,
                (e["deciding_s"], e[metric]),
                textcoords="offset points",
                xytext=(4, 4),
                fontsize=8,
            )
        ax.set_xlabel("deliberation (sim s, total decision latency)")
        ax.set_xscale("symlog", linthresh=1e-3)
        ax.set_ylabel(metric.replace("_", " ") + " (reward / decision)")
        ax.set_title(f"{case}: {metric}")
        ax.grid(alpha=0.3)
    axes[0][-1].legend(fontsize=7, loc="best")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
