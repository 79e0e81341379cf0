"""``habitbench compare``: every controller on the same cases and seeds, reward against cost.

Runs go through :func:`habitbench.parallel.run_many` (finished runs are skipped, so an
interrupted comparison resumes) into ``OUT/runs/<case>/<controller>/seed<k>/``. The table is
computed from the bags alone (the runs' metrics as :func:`habitbench.analysis.runs.read_record`
computes them), so bags recorded live with ``rosbag record`` compare the same way.

Columns, mean ± sd over seeds:

* ``slope_last15``: reward per decision at the end of the run (the paper's policy quality);
* ``post_shift_250`` (speed-shift): mean reward per decision over the 250 decisions from the
  shift on; ``loss_at_shift``: see :mod:`habitbench.metrics`;
* ``deciding_share``: share of sim time spent deciding (sum of decision latencies / sim time);
* ``planning_s``: total planning time, the sum of MB's latencies over the run (sim s);
* ``mb_share``: share of decisions MB controlled.

``--bar`` checks the issue's bar against the single experts (``mf``, ``mb``, when present):
regular ``slope_last15`` ≥ 95 % of the best single expert's, speed-shift ``post_shift_250``
≥ 95 % of MB's, and ``planning_s`` ≤ 50 % of MB's in every case.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from habitbench.commands.common import add_world_options, positive_int
from habitbench.config import parse_assignments
from habitbench.errors import ConfigError

if TYPE_CHECKING:
    from habitbench.analysis.runs import RunResult

METRICS = ("slope_last15", "post_shift_250", "loss_at_shift", "deciding_share", "planning_s",
           "mb_share")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "compare", help="compare controllers: reward against deliberation cost",
        description="Run every controller on every case for N seeds, then write a table "
        "(compare.md, compare.csv, compare.json) and a figure (compare.png) of reward "
        "against deliberation cost, computed from the run bags.",
    )
    p.add_argument("--controllers", default="mf,mb,random,keramati,uncertainty,entropy-cost,"
                   "entropy,gating,change-aware",
                   help="comma-separated meta-controllers (registered names or module:Class) "
                   "(default: %(default)s)")
    add_world_options(p)
    p.set_defaults(case="regular,speed-shift")  # --case takes a comma-separated list here
    p.add_argument("--seeds", type=positive_int, default=20,
                   help="seeds 0..N-1 per controller and case (default: %(default)s)")
    p.add_argument("--controller-set", dest="controller_sets", action="append", default=[],
                   metavar="CONTROLLER:KEY=VALUE",
                   help="like --set, for one controller only (e.g. keramati:meta.beta=20); "
                   "repeatable")
    p.add_argument("--jobs", type=positive_int, default=1,
                   help="parallel runs (default: %(default)s)")
    p.add_argument("--executor", default="local", choices=("local", "ray"),
                   help="local processes or a Ray instance (default: %(default)s)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="directory for runs/ and the table and figure (reused runs are kept)")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar (default: when stderr is a terminal)")
    p.set_defaults(handler=main)


def _split(text: str, what: str) -> list[str]:
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise ConfigError(f"--{what} is empty")
    if len(set(items)) != len(items):
        raise ConfigError(f"--{what} names an item twice: {text}")
    return items


def _controller_sets(items: list[str], controllers: list[str]) -> dict[str, dict[str, str]]:
    out: dict[str, dict[str, str]] = {c: {} for c in controllers}
    for item in items:
        name, sep, assignment = item.partition(":")
        if ":" in assignment.split("=", 1)[0]:  # module:Class controller names
            extra, _, assignment = assignment.partition(":")
            name = f"{name}:{extra}"
        if not sep or name not in out:
            raise ConfigError(
                f"--controller-set expects CONTROLLER:KEY=VALUE with a controller of "
                f"--controllers, got {item!r}"
            )
        out[name].update(parse_assignments([assignment], "--controller-set"))
    return out


def run_dir(out: Path, case: str, controller: str, seed: int) -> Path:
    return out / "runs" / case / controller.replace(":", "_") / f"seed{seed}"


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
        entry = {"runs": len(runs)}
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
        ratios = [table[k][c]["planning_s"] / table[k]["mb"]["planning_s"]
                  for k in table if c in table[k] and "mb" in table[k]
                  and table[k]["mb"]["planning_s"] > 0]
        if ratios:
            v["planning_vs_mb"] = max(ratios)
        if len(v) == 3:
            v["meets_bar"] = bool(v["regular_vs_best"] >= 0.95 and v["post_shift_vs_mb"] >= 0.95
                                  and v["planning_vs_mb"] <= 0.5)
        verdict[c] = v
    return verdict


def _fmt(mean: float, sd: float, digits: int = 3) -> str:
    if math.isnan(mean):
        return "–"
    return f"{mean:.{digits}f} ± {sd:.{digits}f}"


def markdown(table: dict[str, Any], verdict: dict[str, dict[str, Any]], command: str) -> str:
    lines = [f"Command: `{command}`", ""]
    for case, ctrls in table.items():
        lines += [f"### {case}", "",
                  "| controller | runs | slope_last15 | post_shift_250 | loss_at_shift | "
                  "deciding_share (%) | planning_s | mb_share |",
                  "|---|---|---|---|---|---|---|---|"]
        for c, e in ctrls.items():
            lines.append(
                f"| {c} | {e['runs']} | {_fmt(e['slope_last15'], e['slope_last15_sd'])} | "
                f"{_fmt(e['post_shift_250'], e['post_shift_250_sd'])} | "
                f"{_fmt(e['loss_at_shift'], e['loss_at_shift_sd'])} | "
                f"{_fmt(100 * e['deciding_share'], 100 * e['deciding_share_sd'], 4)} | "
                f"{_fmt(e['planning_s'], e['planning_s_sd'])} | "
                f"{_fmt(e['mb_share'], e['mb_share_sd'], 2)} |")
        lines.append("")
    if any("meets_bar" in v for v in verdict.values()):
        lines += ["### The bar", "",
                  "regular slope_last15 ≥ 95 % of the best single expert's; speed-shift "
                  "post_shift_250 ≥ 95 % of MB's; planning_s ≤ 50 % of MB's in every case.", "",
                  "| controller | regular / best | post-shift / MB | planning / MB | meets |",
                  "|---|---|---|---|---|"]
        for c, v in verdict.items():
            if "meets_bar" in v:
                lines.append(f"| {c} | {v['regular_vs_best']:.2f} | {v['post_shift_vs_mb']:.2f}"
                             f" | {v['planning_vs_mb']:.2f} | "
                             f"{'yes' if v['meets_bar'] else 'no'} |")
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
            ax.errorbar(e["planning_s"], e[metric], xerr=e["planning_s_sd"],
                        yerr=e[metric + "_sd"], fmt="o", capsize=3, label=c)
            ax.annotate(c, (e["planning_s"], e[metric]), textcoords="offset points",
                        xytext=(4, 4), fontsize=8)
        ax.set_xlabel("total planning time (sim s, MB latencies)")
        ax.set_ylabel(metric.replace("_", " ") + " (reward / decision)")
        ax.set_title(f"{case}: {metric}")
        ax.grid(alpha=0.3)
    axes[0][-1].legend(fontsize=7, loc="best")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(args: argparse.Namespace) -> int:
    from habitbench.parallel import run_many
    from habitbench.runner import RunSpec
    from tasks.registry import get_task

    controllers = _split(args.controllers, "controllers")
    cases = _split(args.case, "case")
    entry = get_task(args.task)
    for case in cases:
        if case not in entry.cases:
            raise ConfigError(f"task {args.task!r} has no case {case!r}; "
                              f"choose {', '.join(entry.cases)}")
    common = parse_assignments(args.sets)
    per_ctrl = _controller_sets(args.controller_sets, controllers)
    out = Path(args.out)
    specs = []
    for case in cases:
        for c in controllers:
            for seed in range(args.seeds):
                spec = RunSpec(
                    controller=c, task=args.task, backend=args.backend, case=case,
                    decisions=args.decisions, seed=seed, sets={**common, **per_ctrl[c]},
                    time_model=args.time_model, time_scale=args.time_scale,
                    shift_decision=args.shift_decision, shift_speed=args.shift_speed,
                    decision_timeout_s=args.decision_timeout, camera_images=False,
                )
                spec.validate()
                specs.append((spec, run_dir(out, case, c, seed)))
    from habitbench.config import resolve

    for c in controllers:  # refuse bad controllers or options before any run starts
        resolve(c, {**common, **per_ctrl[c]})
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"cannot create --out {out}: {exc.strerror}") from None
    progress = sys.stderr.isatty() if args.progress is None else args.progress
    outcomes = run_many(specs, args.jobs, progress, executor=args.executor, desc="compare")
    rows: dict[tuple[str, str], list[dict[str, float]]] = {}
    failed = []
    for (spec, _), outcome in zip(specs, outcomes, strict=True):
        if not outcome.ok:
            failed.append(f"{spec.case}/{spec.controller}/seed{spec.seed}: "
                          f"{outcome.error or 'failed'}")
            continue
        rows.setdefault((spec.case, spec.controller), []).append(comparison_row(outcome.result))
    table = tabulate(rows)
    verdict = check_bar(table)
    command = "habitbench " + " ".join(sys.argv[1:]) if sys.argv[0].endswith("habitbench") \
        else "habitbench compare ..."
    (out / "compare.json").write_text(json.dumps(
        {"table": table, "bar": verdict, "failed": failed, "command": command}, indent=2,
        sort_keys=True) + "\n")
    (out / "compare.md").write_text(markdown(table, verdict, command))
    with (out / "compare.csv").open("w") as f:
        f.write("case,controller,runs," + ",".join(f"{m},{m}_sd" for m in METRICS) + "\n")
        for case, ctrls in table.items():
            for c, e in ctrls.items():
                f.write(f"{case},{c},{e['runs']},"
                        + ",".join(f"{e[m]},{e[m + '_sd']}" for m in METRICS) + "\n")
    if table:
        figure(table, out / "compare.png",
               f"{args.task} / {args.backend} backend / {args.seeds} seeds / "
               f"{args.time_model} time")
    print(markdown(table, verdict, command))
    for line in failed:
        print(f"habitbench: run failed: {line}", file=sys.stderr)
    return 1 if failed else 0
