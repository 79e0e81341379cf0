"""``habitbench compare``: every controller on the same cases and seeds, reward against cost.

Runs go through :func:`habitbench.studies.parallel.run_many` (finished runs are skipped, so an
interrupted comparison resumes) into ``OUT/runs/<case>/<controller>/seed<k>/``. The table is
computed from the bags alone (the runs' metrics as :func:`habitbench.analysis.runs.read_record`
computes them), so bags recorded live with ``rosbag record`` compare the same way.

The columns and the bar are :mod:`habitbench.studies.comparison`'s: per case, each controller's
reward over the bar's window relative to the best single expert in that case, and its
deliberation relative to MB alone; a criterion meets the bar when it keeps ≥ 95 % of the best
single expert's reward in every case at ≤ 50 % of MB's deliberation; the table marks a
criterion that beats both single experts in a case (one-sided Welch tests over the seeds).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from habitbench.errors import ConfigError
from habitbench.limits import MAX_SEEDS
from habitbench.loop.config import parse_assignments
from habitbench.studies.comparison import (
    METRICS,
    ORACLES,
    SINGLE_EXPERTS,
    bar_power,
    check_bar,
    comparison_row,
    figure,
    markdown,
    tabulate,
)
from habitbench_cli.commands.common import (
    add_executor_options,
    add_recording_options,
    add_world_options,
    bounded_int,
    recording_of,
    sets_of,
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "compare",
        help="compare controllers: reward against deliberation cost",
        description="Run every controller on every case for N seeds, then write a table "
        "(compare.md, compare.csv, compare.json) and a figure (compare.png) of reward "
        "against deliberation cost, computed from the run bags.",
    )
    p.add_argument(
        "--controllers",
        default="mf,mb,random,keramati,uncertainty,entropy-cost,entropy,gating,change-aware,lee,"
        "oracle,oracle-switch",
        help="comma-separated meta-controllers (registered names or module:Class) "
        "(default: %(default)s)",
    )
    add_world_options(p)
    add_recording_options(p, record_default="decisions")
    # --case takes a comma-separated list here
    p.set_defaults(case="regular,speed-shift,devaluation,push-cost,camera-shift")
    p.add_argument(
        "--floor",
        default="always-push",
        help="the floor row, a policy that ignores every input, added to --controllers "
        "('none' to leave it out) (default: %(default)s)",
    )
    p.add_argument(
        "--seeds",
        type=bounded_int(MAX_SEEDS),
        default=20,
        help="seeds 0..N-1 per controller and case (default: %(default)s)",
    )
    p.add_argument(
        "--controller-set",
        dest="controller_sets",
        action="append",
        default=[],
        metavar="CONTROLLER:KEY=VALUE",
        help="like --set, for one controller only (e.g. keramati:meta.beta=20); repeatable",
    )
    add_executor_options(p)
    p.add_argument(
        "--out",
        required=True,
        metavar="DIR",
        help="directory for runs/ and the table and figure (reused runs are kept)",
    )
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


def collect(
    specs: list,
    outcomes: list,
    rows: dict[tuple[str, str], list[dict[str, float]]],
    failed: list[str],
) -> None:
    """The comparison's rows of finished runs (with their seed, for pairing); failures named."""
    for (spec, _), outcome in zip(specs, outcomes, strict=True):
        if not outcome.ok:
            failed.append(
                f"{spec.case}/{spec.controller}/seed{spec.seed}: {outcome.error or 'failed'}"
            )
            continue
        row = comparison_row(outcome.result)
        row["seed"] = spec.seed
        rows.setdefault((spec.case, spec.controller), []).append(row)


def oracle_settings(
    table: dict, rows: dict[tuple[str, str], list[dict[str, float]]], cases: list[str]
) -> dict[tuple[str, str], dict[str, str]]:
    """Per (case, oracle): what the oracle is told. The change's decision (from the single
    experts' runs of the case; -1 without one); for ``oracle`` the better single expert before
    it (by ``slope_before_shift``, the CR slope over the window just before) and after it (by
    the bar's window reward), or the better over the whole run without a change."""
    out: dict[tuple[str, str], dict[str, str]] = {}
    for case in cases:
        ctrls = table.get(case, {})
        if not all(e in ctrls for e in SINGLE_EXPERTS):
            continue
        shifts = {
            r.get("shift_decision", math.nan) for e in SINGLE_EXPERTS for r in rows[(case, e)]
        }
        shifts.discard(math.nan)
        change = int(shifts.pop()) if len(shifts) == 1 else -1
        after = max(SINGLE_EXPERTS, key=lambda e: ctrls[e]["window_reward"])
        before = (
            max(SINGLE_EXPERTS, key=lambda e: ctrls[e]["slope_before_shift"])
            if change >= 0
            else after
        )
        out[(case, "oracle")] = {
            "meta.change_decision": str(change),
            "meta.before": before,
            "meta.after": after,
        }
        out[(case, "oracle-switch")] = {"meta.change_decision": str(change)}
    return out


def run_dir(out: Path, case: str, controller: str, seed: int) -> Path:
    return out / "runs" / case / controller.replace(":", "_") / f"seed{seed}"


def main(args: argparse.Namespace) -> int:
    from habitbench.loop.runner import RunSpec
    from habitbench.studies.parallel import run_many
    from tasks.registry import get_case, get_task

    controllers = _split(args.controllers, "controllers")
    if args.floor != "none" and args.floor not in controllers:
        controllers.append(args.floor)  # the floor row of every table
    oracles = [c for c in controllers if c in ORACLES]
    if oracles and not all(e in controllers for e in SINGLE_EXPERTS):
        raise ConfigError(
            f"--controllers {','.join(oracles)} needs mf and mb beside it: the oracles take "
            "their phases from the single experts' runs"
        )
    cases = _split(args.case, "case")
    for case in cases:
        get_case(get_task(args.task), case)
    common = sets_of(args)
    per_ctrl = _controller_sets(args.controller_sets, controllers)
    out = Path(args.out)

    def specs_for(names: list[str], extra: dict[tuple[str, str], dict[str, str]]) -> list:
        specs = []
        for case in cases:
            for c in names:
                for seed in range(args.seeds):
                    spec = RunSpec(
                        controller=c,
                        task=args.task,
                        backend=args.backend,
                        case=case,
                        decisions=args.decisions,
                        seed=seed,
                        sets={**common, **extra.get((case, c), {}), **per_ctrl[c]},
                        time_model=args.time_model,
                        time_scale=args.time_scale,
                        decision_timeout_s=args.decision_timeout,
                        camera_images=False,
                        **recording_of(args),
                    )
                    if seed == 0:  # every controller's and case's settings, before any run
                        spec.check()
                    specs.append((spec, run_dir(out, case, c, seed)))
        return specs

    first = [c for c in controllers if c not in ORACLES]
    specs = specs_for(first, {})
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"cannot create --out {out}: {exc.strerror}") from None
    progress = sys.stderr.isatty() if args.progress is None else args.progress
    outcomes = run_many(
        specs, args.jobs, progress, executor=args.executor, address=args.address, desc="compare"
    )
    rows: dict[tuple[str, str], list[dict[str, float]]] = {}
    failed: list[str] = []
    collect(specs, outcomes, rows, failed)
    if oracles:  # second stage: the oracles, told each case's change by the experts' runs
        extra = oracle_settings(tabulate(rows), rows, cases)
        more = specs_for(oracles, extra)
        collect(
            more,
            run_many(
                more,
                args.jobs,
                progress,
                executor=args.executor,
                address=args.address,
                desc="oracles",
            ),
            rows,
            failed,
        )
        rows = {(k, c): rows[(k, c)] for k in cases for c in controllers if (k, c) in rows}
    table = tabulate(rows)
    verdict = check_bar(table, rows)
    power = bar_power(table, args.seeds)
    command = (
        "habitbench " + " ".join(sys.argv[1:])
        if sys.argv[0].endswith(("habitbench", "habitbench_cli/__main__.py"))
        else "habitbench compare ..."
    )
    (out / "compare.json").write_text(
        json.dumps(
            {
                "table": table,
                "bar": verdict,
                "bar_power": power,
                "failed": failed,
                "command": command,
            },
            indent=2,
            sort_keys=True,
        )
        + "\n"
    )
    (out / "compare.md").write_text(markdown(table, verdict, command, power, args.seeds))
    with (out / "compare.csv").open("w") as f:
        f.write("case,controller,runs," + ",".join(f"{m},{m}_sd" for m in METRICS) + "\n")
        for case, ctrls in table.items():
            for c, e in ctrls.items():
                f.write(
                    f"{case},{c},{e['runs']},"
                    + ",".join(f"{e[m]},{e[m + '_sd']}" for m in METRICS)
                    + "\n"
                )
    if table:
        figure(
            table,
            out / "compare.png",
            f"{args.task} / {args.backend} backend / {args.seeds} seeds / {args.time_model} time",
        )
    print(markdown(table, verdict, command, power, args.seeds))
    for line in failed:
        print(f"habitbench: run failed: {line}", file=sys.stderr)
    return 1 if failed else 0
