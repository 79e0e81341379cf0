"""The lever-press study (Keramati et al. 2011): a controller on both cases, read from the bags.

``habitbench lever-press --seeds 20 --out DIR`` (:mod:`habitbench_cli.commands.lever_press`):
p(press), the trial at which control passes to the habit, and the devaluation test, as JSON,
a markdown table beside the published numbers (``lever_press.md``, its command in its first
line) and a figure.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from tasks.lever_press import CASES, PL, devaluation_report, trial_table_of

#: what the original (Keramati et al. 2011) and the replication (gviejo/Gohal, ReScience)
#: report, in words: ARBITRATION.md §2
PUBLISHED: dict[str, Any] = {
    "shift_trial": "original ≈ 100, replication ≈ 50",
    "p_pl_before": "≈ 0.6-0.7",
    "after": {"moderate": "abandoned quickly", "extensive": "persists (habit)"},
}


def run_study(
    controller: str,
    seeds: int,
    sets: Mapping[str, str],
    out: Path,
    jobs: int = 1,
    command: str = "habitbench lever-press ...",
    **executor: Any,
) -> int:
    """``controller`` on both lever-press cases, seeds 0..``seeds``-1, read from the bags:
    ``out/lever_press.json``, ``.md`` and ``.png``. Returns the exit status (1: a run
    failed). ``executor``: :func:`habitbench.studies.parallel.run_many`'s executor options."""
    from habitbench.loop.episode import config_of
    from habitbench.loop.runner import RunSpec
    from habitbench.studies.parallel import run_many
    from recording import read_whole_run

    specs = [
        RunSpec(controller=controller, task="lever-press", case=case, seed=s, sets=sets)
        for case in CASES
        for s in range(seeds)
    ]
    specs[0].check()  # the controller and settings, before any run starts
    jobs_ = [(spec, out / spec.case / f"seed{spec.seed}") for spec in specs]
    outcomes = run_many(jobs_, jobs, **executor)
    failed = [o.error for o in outcomes if not o.ok]
    if failed:
        print(f"habitbench: lever-press: {len(failed)} runs failed: {failed[0]}", file=sys.stderr)
        return 1
    report: dict[str, dict] = {}
    curves: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for case, case_params in CASES.items():
        tables = []
        for s in range(seeds):
            rec = read_whole_run(out / case / f"seed{s}" / "run.bag")
            config = config_of(rec.info.get("spec", {}))
            tables.append(trial_table_of(rec.actions, rec.experts, config))
        report[case] = devaluation_report(
            tables, case_params["devaluation_trial"], case_params["devalued_trials"]
        )
        report[case].update(abandonment(report[case]["p_pl_after_per_run"]))
        n = min(t.trials for t in tables)
        curves[case] = (
            np.array([t.first_action[:n] == PL for t in tables]).mean(0),
            np.array([[e == "mb" for e in t.first_expert[:n]] for t in tables]).mean(0),
        )
    (out / "lever_press.json").write_text(
        json.dumps(
            {"command": command, "sets": dict(sets), "report": report, "published": PUBLISHED},
            indent=2,
        )
        + "\n"
    )
    (out / "lever_press.md").write_text(markdown(report, command, controller))
    _figure(curves, out / "lever_press.png", f"{controller} {dict(sets)}")
    print(json.dumps(report, indent=2))
    return 0


def abandonment(p_after_per_run: list[float]) -> dict[str, Any]:
    """The one-sided one-sample t-test that p(press) is below indifference (0.5) over the
    runs: "abandoned" only when p < 0.01, i.e. clearly below indifference."""
    from scipy.stats import ttest_1samp

    after = np.asarray(p_after_per_run, dtype=float)
    if len(after) > 1 and np.ptp(after) > 0:
        p_below = float(ttest_1samp(after, 0.5, alternative="less").pvalue)
    else:
        p_below = 0.0 if len(after) and after.mean() < 0.5 else 1.0
    return {"p_below_half": p_below, "abandoned": bool(p_below < 0.01)}


def markdown(report: dict[str, dict[str, Any]], command: str, controller: str) -> str:
    """The readouts beside the published numbers."""
    lines = [
        f"Command: `{command}`",
        "",
        f"Controller `{controller}`, {next(iter(report.values()))['runs']} seeds per case.",
        "",
        "| readout | moderate | extensive | published |",
        "|---|---|---|---|",
    ]
    m, e = report["moderate"], report["extensive"]

    def shift(r: dict[str, Any]) -> str:
        return "never" if r["shift_trial"] is None else str(r["shift_trial"])

    def after(r: dict[str, Any]) -> str:
        word = "**abandoned**" if r["abandoned"] else "not abandoned"
        return f"{r['p_pl_after']:.2f} ({word}; p(< 0.5) = {r['p_below_half']:.2g})"

    lines += [
        f"| trial at which control passes to the habit | {shift(m)} | {shift(e)} | "
        f"{PUBLISHED['shift_trial']} |",
        f"| p(press) before devaluation (20 trials) | {m['p_pl_before']:.2f} | "
        f"{e['p_pl_before']:.2f} | {PUBLISHED['p_pl_before']} |",
        f"| goal-directed share around devaluation (±5 trials) | {m['mb_at_devaluation']:.2f} | "
        f"{e['mb_at_devaluation']:.2f} | moderate: goal-directed; extensive: habitual |",
        f"| p(press) in extinction after devaluation (10 trials) | {after(m)} | {after(e)} | "
        f"moderate: {PUBLISHED['after']['moderate']}; "
        f"extensive: {PUBLISHED['after']['extensive']} |",
        "",
        "p(press): share of trials whose first action (in S0) is a press. Control passes to "
        "the habit at the first trial from which, over 10 trials, fewer than half of the "
        'runs\' trial starts were goal-directed. "abandoned": p(press) below indifference '
        "by a one-sided one-sample t-test over the seeds at p < 0.01.",
        "",
    ]
    return "\n".join(lines)


def _figure(curves: dict[str, tuple[np.ndarray, np.ndarray]], path: Any, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(curves), figsize=(5.5 * len(curves), 3.6), squeeze=False)
    for ax, (case, (pl, mb)) in zip(axes[0], curves.items(), strict=True):
        k = 10
        x = np.arange(len(pl) - k + 1) + k / 2
        smooth = np.ones(k) / k
        ax.plot(x, np.convolve(pl, smooth, "valid"), label="p(press) at trial start")
        ax.plot(x, np.convolve(mb, smooth, "valid"), label="goal-directed share")
        ax.axvline(CASES[case]["devaluation_trial"], color="k", ls="--", lw=1, label="devaluation")
        ax.set_ylim(0, 1.05)
        ax.set_xlabel("trial")
        ax.set_title(case)
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.suptitle(title, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
