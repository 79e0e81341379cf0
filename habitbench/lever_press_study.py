"""The lever-press study (Keramati et al. 2011): a controller on both cases, read from the bags.

``python -m habitbench.lever_press_study --seeds 20 --out DIR``: p(press), the trial at which
control passes to the habit, and the devaluation test, as JSON and a figure.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from tasks.lever_press import CASES, PL, devaluation_report, trial_table


def main(argv: list[str] | None = None) -> int:
    """``python -m habitbench.lever_press_study``: keramati on both cases, from the bags."""
    import argparse
    import json
    from pathlib import Path

    from habitbench.config import parse_assignments
    from habitbench.episode import config_of
    from habitbench.parallel import run_many
    from habitbench.runner import RunSpec
    from recording import read_run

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
            rec = read_run(out / case / f"seed{s}" / "run.bag")
            rule = config_of(rec.info.get("spec", {})).empty_magazine_ends_trial
            tables.append(trial_table(rec.actions, rec.experts, rule))
        report[case] = devaluation_report(tables, case_params["devaluation_trial"])
        n = min(t.trials for t in tables)
        curves[case] = (
            np.array([t.first_action[:n] == PL for t in tables]).mean(0),
            np.array([[e == "mb" for e in t.first_expert[:n]] for t in tables]).mean(0),
        )
    (out / "lever_press.json").write_text(
        json.dumps({"sets": sets, "report": report}, indent=2) + "\n"
    )
    _figure(curves, out / "lever_press.png", f"{args.controller} {sets}")
    print(json.dumps(report, indent=2))
    return 0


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
