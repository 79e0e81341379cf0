"""``habitbench paper``: the paper's whole protocol -> runs, report.md and figures."""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

from habitbench.limits import MAX_DECISIONS, MAX_SEEDS
from habitbench_cli.commands.common import (
    add_executor_options,
    add_recording_options,
    add_set_option,
    add_timing_option,
    bounded_int,
    decisions_count,
    recording_of,
    sets_of,
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "paper",
        help="run the paper's protocol: search, experts alone, MB+MF; report",
        description="Run the protocol of Renaudo et al. (2014): (1) the grid search of each "
        "expert alone (Regular case), (2) MF, MB and MB+MF (random meta-controller) with the "
        "paper's parameters, Regular and Speed Shift, (3) MF and MB with the best searched "
        "parameters. Writes OUT/runs/... (bags, summaries), OUT/report.md and OUT/figures/. "
        "Finished runs in OUT are reused, so an interrupted protocol resumes.",
    )
    p.add_argument(
        "--backend",
        default="reference",
        choices=("reference", "bullet"),
        help="task backend (default: %(default)s)",
    )
    p.add_argument(
        "--seeds",
        type=bounded_int(MAX_SEEDS),
        default=None,
        help=f"seeds per evaluation group, at most {MAX_SEEDS} (default: 20; --quick: 3)",
    )
    p.add_argument(
        "--decisions",
        type=decisions_count,
        default=None,
        help=f"decisions per run, at most {MAX_DECISIONS:,} (default: 2500; --quick: 400)",
    )
    p.add_argument(
        "--search-seeds",
        type=bounded_int(MAX_SEEDS),
        default=None,
        help="seeds per grid point of the search (default: 5; --quick: 2)",
    )
    p.add_argument(
        "--shift-decision",
        type=decisions_count,
        default=None,
        help="speed-shift decision (default: 1250; --quick: 200)",
    )
    p.add_argument(
        "--phases",
        default="search,paper,best",
        help="comma-separated phases to run: search, paper, best (default: %(default)s)",
    )
    p.add_argument(
        "--time-model",
        default="modelled",
        choices=("modelled", "measured", "none"),
        help="decision time model (default: %(default)s; only modelled and none "
        "are reproducible bit for bit)",
    )
    add_set_option(
        p,
        "extra parameter for every run (e.g. mb.budget_s=0.05); listed in the "
        "report as a difference from the paper; repeatable",
    )
    add_timing_option(p)
    p.add_argument(
        "--quick",
        action="store_true",
        help="smoke version: 3 seeds, 400 decisions, a corner of the grid (~1 min)",
    )
    add_recording_options(p, record_default="decisions")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    add_executor_options(p)
    p.set_defaults(handler=main)


def canonical_command(args: argparse.Namespace) -> str:
    """The command line that reproduces this protocol, options in a fixed order."""
    words = ["habitbench", "paper", "--backend", args.backend]
    for opt, val in (
        ("--seeds", args.seeds),
        ("--decisions", args.decisions),
        ("--search-seeds", args.search_seeds),
        ("--shift-decision", args.shift_decision),
    ):
        if val is not None:
            words += [opt, str(val)]
    if args.phases != "search,paper,best":
        words += ["--phases", args.phases]
    if args.time_model != "modelled":
        words += ["--time-model", args.time_model]
    if args.timing:
        words += ["--timing", args.timing]
    for s in args.sets:
        words += ["--set", s]
    if args.quick:
        words.append("--quick")
    if args.record != "decisions":
        words += ["--record", args.record]
    if args.bag_compression != "lz4":
        words += ["--bag-compression", args.bag_compression]
    words += ["--jobs", str(args.jobs)]
    if args.executor != "local":
        words += ["--executor", args.executor]
    if args.address:
        words += ["--address", args.address]
    words += ["--out", args.out]
    return shlex.join(words)


def build_protocol(args: argparse.Namespace):  # -> habitbench.studies.protocol.Protocol
    from habitbench.studies.protocol import Protocol

    changes = {
        k: getattr(args, k)
        for k in ("seeds", "decisions", "search_seeds", "shift_decision")
        if getattr(args, k) is not None
    }
    phases = tuple(x.strip() for x in args.phases.split(",") if x.strip())
    changes.update(
        backend=args.backend,
        time_model=args.time_model,
        phases=phases,
        sets=sets_of(args),
        **recording_of(args),
    )
    if "decisions" in changes and "shift_decision" not in changes:
        changes["shift_decision"] = changes["decisions"] // 2
    proto = Protocol.quick_version(**changes) if args.quick else Protocol(**changes)
    proto.validate()
    return proto


def main(args: argparse.Namespace) -> int:
    from habitbench.reports.plots import paper_figures
    from habitbench.reports.report import by_controller_case, write_report
    from habitbench.studies.protocol import run_protocol

    protocol = build_protocol(args)
    out = Path(args.out)
    command = canonical_command(args)
    progress = sys.stderr.isatty() if args.progress is None else args.progress
    t0 = time.perf_counter()
    result = run_protocol(
        protocol,
        out,
        n_jobs=args.jobs,
        executor=args.executor,
        address=args.address,
        progress=progress,
        command=command,
    )
    for w in result.warnings:
        print(f"habitbench: warning: {w}", file=sys.stderr)
    for d, e in result.failures:
        print(f"habitbench: run failed: {d}: {e}", file=sys.stderr)
    groups = by_controller_case(result.phases.get("paper", []))
    figures = paper_figures(groups, out / "figures", protocol.shift_decision)
    report = write_report(result, out / "report.md", command, figures)
    print(
        f"wrote {report} and {len(figures)} figures: {result.computed} runs computed, "
        f"{result.reused} reused, {len(result.failures)} failed, "
        f"{time.perf_counter() - t0:.1f} s",
        file=sys.stderr,
    )
    return 1 if result.failures else 0
