"""The arbitration comparison's table, its bar and its figure, from the runs' metrics.

Columns, mean ± sd over seeds:

* ``window_reward``: mean reward per decision over the window the bar reads: the whole run
  in a case without a change (``regular``), the 250 decisions from the change on in a change
  case (``speed-shift``, ``devaluation``, ...);
* ``slope_last15``: reward per decision at the end of the run (the paper's policy quality);
* ``post_shift_250`` (change cases): mean reward per decision over the 250 decisions from
  the change on; ``loss_at_shift``: see :mod:`habitbench.loop.metrics`;
* ``deciding_s``: deliberation, the total decision latency over the run (sim s);
* ``deciding_share``: share of sim time spent deciding (``deciding_s`` / sim time);
* ``planning_s``: total planning time, the sum of MB's latencies over the run (sim s);
* ``mb_share``: share of decisions MB controlled.

The bar (:func:`check_bar`), per case against the best single expert *in that case* (the
better of ``mf`` and ``mb`` by ``window_reward``): a controller **keeps** ``1 + (W − B)/|B|``
of the best single expert's reward B (``W/B`` when B > 0; rewards can be negative after a
devaluation, where keeping 95 % means at most 5 % worse), and spends ``deciding_s`` relative
to MB alone's. It is **non-inferior** in a case when a one-sided paired t-test over the seeds
(every expert draws from a stream of the seed and its role, so runs of one seed are paired)
rejects "it keeps less than 95 %": H0 ``mean(W − B) ≤ −0.05·|mean B|``. It **meets the bar**
when it is non-inferior in every case (an intersection-union test: no correction) at ≤ 50 %
of MB's deliberation in every case. It **beats both single experts** in a case when paired
one-sided t-tests find its ``window_reward`` greater than each one's (the larger p of the
two), Holm-corrected across the cases (statsmodels ``multipletests``).

Ceiling and floor: the oracles (:mod:`decision.meta.oracle`; ``oracle`` knows each case's
change and the better expert on each side of it, ``oracle-switch`` gives MB the ``k``
decisions from the change on) and the floor (``always-push``, a policy that ignores every
input) are marked in every table and are not criteria. The **normalised score** of a case is
``(W − worse)/(oracle − worse)``: 0 at the worse single expert, 1 at the oracle. The bar's
**power** per case: that of the non-inferiority test for a criterion whose mean equals the
best expert's, as variable as it and independent of it (sd of the differences √2·sd(B));
across cases, the product (the chance such a criterion meets the reward part everywhere).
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
    "slope_before_shift",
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
#: the level of the non-inferiority tests and of "beats both single experts" (Holm)
ALPHA = 0.05
SINGLE_EXPERTS = ("mf", "mb")
#: the ceiling: oracles, not criteria (decision/meta/oracle.py)
ORACLES = ("oracle", "oracle-switch")
#: the floor: a policy that ignores every input (tasks/controls.py)
FLOOR = "always-push"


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
        "slope_before_shift": s.get("slope_before_shift", math.nan),
        "loss_at_shift": s.get("loss_at_shift", math.nan),
        "shift_decision": float(s.get("shift_decision", math.nan)),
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
            mean, sd = _mean_sd([r.get(m, math.nan) for r in runs])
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


def role_of(controller: str) -> str:
    """``single expert``, ``oracle``, ``floor`` or ``criterion``: how tables mark a row."""
    if controller in SINGLE_EXPERTS:
        return "single expert"
    if controller in ORACLES:
        return "oracle"
    if controller == FLOOR:
        return "floor"
    return "criterion"


def paired(
    mine: list[dict[str, float]], theirs: list[dict[str, float]], key: str = "window_reward"
) -> tuple[np.ndarray, np.ndarray]:
    """The two controllers' values on the seeds both have (by ``seed``; by position when the
    rows carry no seed), NaN pairs dropped."""
    if mine and "seed" in mine[0] and theirs and "seed" in theirs[0]:
        by_seed = {r["seed"]: r[key] for r in theirs}
        pairs = [(r[key], by_seed[r["seed"]]) for r in mine if r["seed"] in by_seed]
    else:
        pairs = [(a[key], b[key]) for a, b in zip(mine, theirs, strict=False)]
    pairs = [(a, b) for a, b in pairs if not (math.isnan(a) or math.isnan(b))]
    x = np.array([a for a, _ in pairs], dtype=float)
    y = np.array([b for _, b in pairs], dtype=float)
    return x, y


def paired_greater(x: np.ndarray, y: np.ndarray, shift: float = 0.0) -> float:
    """p of the one-sided paired t-test ``mean(x − y) > shift`` (NaN with < 2 pairs; with no
    spread of the differences, 0 or 1 by their mean)."""
    from scipy.stats import ttest_1samp

    if len(x) < 2:
        return math.nan
    d = x - y
    if np.ptp(d) == 0:
        return 0.0 if d[0] > shift else 1.0
    return float(ttest_1samp(d, shift, alternative="greater").pvalue)


def noninferiority_power(sd_best: float, n: int, margin: float) -> float:
    """Power of the paired non-inferiority test at ``margin`` for a criterion equal in mean to
    the best expert, as variable and independent (statsmodels ``TTestPower``)."""
    from habitbench.analysis.stats import power_one_sample

    return power_one_sample(math.sqrt(2) * sd_best, n, margin)


def holm(ps: list[float]) -> list[float]:
    """Holm-adjusted p-values (statsmodels ``multipletests``); NaN stays NaN."""
    from statsmodels.stats.multitest import multipletests

    idx = [i for i, p in enumerate(ps) if not math.isnan(p)]
    out = [math.nan] * len(ps)
    if idx:
        adjusted = multipletests([ps[i] for i in idx], alpha=ALPHA, method="holm")[1]
        for i, q in zip(idx, adjusted, strict=True):
            out[i] = float(q)
    return out


def check_bar(
    table: dict[str, Any], rows: dict[tuple[str, str], list[dict[str, float]]] | None = None
) -> dict[str, dict[str, Any]]:
    """The bar for every controller, case by case against the single experts mf and mb.

    Per case: ``best`` (which single expert), ``kept`` (share of its reward kept),
    ``deliberation_vs_mb``, ``score`` (normalised: 0 at the worse single expert, 1 at the
    oracle; NaN without an oracle), and with the per-seed ``rows`` the paired
    non-inferiority test (``p_noninferior``, ``noninferior``), the paired tests against each
    single expert (``p_vs_mf``, ``p_vs_mb``) and, Holm-corrected across the cases,
    ``p_beats_both`` and ``beats_both``. Overall: ``role``; ``meets_bar`` (only when every
    case has both single experts); ``worst_kept``, ``max_deliberation_vs_mb``,
    ``beats_both_in``. ``bar_power``: per case and overall (see the module's docstring).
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
            worse = min(SINGLE_EXPERTS, key=lambda e: ctrls[e]["window_reward"])
            b = ctrls[best]["window_reward"]
            v: dict[str, Any] = {
                "best": best,
                "kept": kept(ctrls[c]["window_reward"], b),
            }
            mb_deliberation = ctrls["mb"]["deciding_s"]
            v["deliberation_vs_mb"] = (
                ctrls[c]["deciding_s"] / mb_deliberation if mb_deliberation > 0 else math.nan
            )
            w0 = ctrls[worse]["window_reward"]
            top = ctrls.get("oracle", {}).get("window_reward", math.nan)
            v["score"] = (
                (ctrls[c]["window_reward"] - w0) / (top - w0)
                if not math.isnan(top) and top != w0
                else math.nan
            )
            if rows is not None:
                mine = rows.get((case, c), [])
                margin = (1 - KEEP_BAR) * abs(b)
                x, y = paired(mine, rows.get((case, best), []))
                v["p_noninferior"] = (
                    0.0 if c == best else paired_greater(x, y, -margin)
                )  # the best expert keeps all of its own reward
                v["noninferior"] = bool(v["p_noninferior"] < ALPHA)
                if c not in SINGLE_EXPERTS:
                    for e in SINGLE_EXPERTS:
                        v[f"p_vs_{e}"] = paired_greater(*paired(mine, rows.get((case, e), [])))
            cases[case] = v
        if rows is not None and c not in SINGLE_EXPERTS and cases:
            names = list(cases)
            raw = [max(cases[k]["p_vs_mf"], cases[k]["p_vs_mb"]) for k in names]
            for k, p in zip(names, holm(raw), strict=True):
                cases[k]["p_beats_both"] = p
                cases[k]["beats_both"] = bool(p < ALPHA)
        out: dict[str, Any] = {"cases": cases, "role": role_of(c)}
        out["single_expert"] = out["role"] == "single expert"
        if cases:
            out["worst_kept"] = min(v["kept"] for v in cases.values())
            out["max_deliberation_vs_mb"] = max(v["deliberation_vs_mb"] for v in cases.values())
            out["beats_both_in"] = [k for k, v in cases.items() if v.get("beats_both")]
        if complete and cases:
            reward_part = (
                all(v["noninferior"] for v in cases.values())
                if rows is not None
                else all(v["kept"] >= KEEP_BAR for v in cases.values())
            )
            out["meets_bar"] = bool(
                reward_part
                and all(v["deliberation_vs_mb"] <= DELIBERATION_BAR for v in cases.values())
            )
        verdict[c] = out
    return verdict


def bar_power(table: dict[str, Any], seeds: int) -> dict[str, float]:
    """Per case, and ``all`` over the cases (their product), the power of the bar's reward
    part at ``seeds`` for a criterion equal in mean to the best expert, as variable as it and
    independent of it."""
    out: dict[str, float] = {}
    for case, ctrls in table.items():
        if not all(e in ctrls for e in SINGLE_EXPERTS):
            continue
        best = max(SINGLE_EXPERTS, key=lambda e: ctrls[e]["window_reward"])
        e = ctrls[best]
        out[case] = noninferiority_power(
            e["window_reward_sd"], seeds, (1 - KEEP_BAR) * abs(e["window_reward"])
        )
    if out:
        out["all"] = float(np.prod(list(out.values())))
    return out


def _fmt(mean: float, sd: float, digits: int = 3) -> str:
    if math.isnan(mean):
        return "–"
    return f"{mean:.{digits}f} ± {sd:.{digits}f}"


def _label(c: str) -> str:
    role = role_of(c)
    return {
        "single expert": f"({c} alone)",
        "oracle": f"{c} (oracle)",
        "floor": f"{c} (floor)",
    }.get(role, c)


def _pv(p: float) -> str:
    return "–" if math.isnan(p) else f"{p:.2g}"


def markdown(
    table: dict[str, Any],
    verdict: dict[str, dict[str, Any]],
    command: str,
    power: dict[str, float] | None = None,
    seeds: int | None = None,
) -> str:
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
                f"| {_label(c)} | {e['runs']} | "
                f"{_fmt(e['window_reward'], e['window_reward_sd'])} | "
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
    if not cases:
        return "\n".join(lines)
    lines += [
        "### The bar",
        "",
        "Per case: the share of the best single expert's reward kept over the bar's window "
        "(the whole run without a change, the 250 decisions from the change on otherwise; "
        "`1 + (W − B)/|B|`, = W/B for B > 0) / deliberation (total decision latency) "
        "relative to MB alone's / normalised score (0 at the worse single expert, 1 at the "
        "oracle) / p of the paired non-inferiority test (H0: it keeps less than "
        f"{KEEP_BAR:.0%}; ✓ when p < {ALPHA}). **Meets the bar**: non-inferior in every "
        f"case at ≤ {DELIBERATION_BAR:.0%} of MB's deliberation in every case. Oracles and "
        "the floor are marked: they are the ceiling and the floor, not criteria.",
        "",
        "| controller | "
        + " | ".join(f"{k} (best: {_best(verdict, k)})" for k in cases)
        + " | meets |",
        "|---|" + "---|" * len(cases) + "---|",
    ]
    for c, v in verdict.items():
        cells = []
        for k in cases:
            cv = v.get("cases", {}).get(k)
            if cv is None:
                cells.append("–")
                continue
            cell = f"{cv['kept']:.2f} / {cv['deliberation_vs_mb']:.2f} / {_num(cv['score'])}"
            if "p_noninferior" in cv:
                cell += f" / {_pv(cv['p_noninferior'])}{' ✓' if cv['noninferior'] else ''}"
            cells.append(cell)
        meets = "–" if "meets_bar" not in v else ("**yes**" if v["meets_bar"] else "no")
        if v["role"] != "criterion":
            meets += f" ({v['role']})"
        lines.append(f"| {_label(c)} | " + " | ".join(cells) + f" | {meets} |")
    lines.append("")
    if power:
        lines += [
            f"**The bar's power** at {seeds} seeds: the chance that a criterion equal in mean "
            "to the best single expert, as variable as it and independent of it, is found "
            "non-inferior: "
            + ", ".join(f"{k} {_num(power[k], 2)}" for k in cases if k in power)
            + f"; in every case at once {_num(power.get('all', math.nan), 2)}. A criterion "
            "that misses the bar where this is low has not been shown worse.",
            "",
        ]
    if any("p_beats_both" in cv for v in verdict.values() for cv in v.get("cases", {}).values()):
        lines += [
            "**Beats both single experts**: window reward greater than MF's and than MB's "
            "(paired one-sided t-tests over the seeds, the larger p of the two), "
            f"Holm-corrected across the {len(cases)} cases; bold when the corrected p < {ALPHA}.",
            "",
            "| controller | " + " | ".join(cases) + " |",
            "|---|" + "---|" * len(cases),
        ]
        for c, v in verdict.items():
            if v["role"] == "single expert":
                continue
            cells = []
            for k in cases:
                cv = v.get("cases", {}).get(k, {})
                p = cv.get("p_beats_both", math.nan)
                cells.append(f"**{_pv(p)}**" if cv.get("beats_both") else _pv(p))
            lines.append(f"| {_label(c)} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def _num(x: float, digits: int = 2) -> str:
    return "–" if math.isnan(x) else f"{x:.{digits}f}"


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
