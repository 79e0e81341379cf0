"""The lever-press study (Keramati et al. 2011): a controller on both cases, read from the bags.

``python -m habitbench.lever_press_study --seeds 20 --out DIR``: p(press), the trial at which
control passes to the habit, and the devaluation test, as JSON, a markdown table beside the
published numbers (``lever_press.md``, its command in its first line) and a figure.
"""

from __future__ import annotations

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


def main(argv: list[str] | None = None) -> int:
    """``python -m habitbench.lever_press_study``: keramati on both cases, from the bags."""
    import argparse
    import json
    from pathlib import Path

    from habitbench.config import parse_assignments
    from habitbench.episode import config_of
    from habitbench.parallel import run_many
    from habitbench.runner import RunSpec
    from recording import read_whole_run

    p = argparse.ArgumentParser(
        prog="python -m habitbench.lever_press_study",
        description="Run a controller on both lever-press cases and "
        "report p(press), the control shift and devaluation.",
    )
    p.add_argument("--controller", default="keramati")
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--jobs", type=int, default=1)
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)
    out = Path(args.out)
    sets = parse_assignments(args.sets)
    jobs = [
        (
            RunSpec(controller=args.controller, task="lever-press", case=case, seed=s, sets=sets),
            out / case / f"seed{s}",
        )
        for case in CASES
        for s in range(args.seeds)
    ]
    outcomes = run_many(jobs, args.jobs)
    failed = [o.error for o in outcomes if not o.ok]
    if failed:
        print(f"lever-press: {len(failed)} runs failed: {failed[0]}")
        return 1
    report: dict[str, dict] = {}
    curves: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for case, case_params in CASES.items():
        tables = []
        for s in range(args.seeds):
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
    import sys

    command = "python -m habitbench.lever_press_study " + " ".join(
        argv if argv is not None else sys.argv[1:]
    )
    (out / "lever_press.json").write_text(
        json.dumps(
            {"command": command, "sets": sets, "report": report, "published": PUBLISHED},
            indent=2,
        )
        + "\n"
    )
    (out / "lever_press.md").write_text(markdown(report, command, args.controller))
    _figure(curves, out / "lever_press.png", f"{args.controller} {sets}")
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


if __name__ == "__main__":
    raise SystemExit(main())
