"""``habitbench lever-press``: the lever-press study (Keramati et al. 2011) of a controller.

Runs the controller on both lever-press cases (moderate and extensive training), seeds
0..N-1, then reports p(press), the trial at which control passes to the habit and the
devaluation test from the bags: :mod:`habitbench.studies.lever_press`.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from habitbench.limits import MAX_SEEDS
from habitbench_cli.commands.common import (
    add_executor_options,
    add_set_option,
    bounded_int,
    sets_of,
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "lever-press",
        help="the lever-press study: habit and devaluation (Keramati et al. 2011)",
        description="Run a controller on both lever-press cases (moderate, extensive) for "
        "--seeds seeds, then write OUT/lever_press.json, .md (beside the published numbers) "
        "and .png: p(press), the trial at which control passes to the habit, and p(press) "
        "after devaluation. Finished runs in OUT are reused.",
    )
    p.add_argument(
        "--controller",
        default="keramati",
        help="meta-controller: any registered plugin or module:Class (default: %(default)s)",
    )
    p.add_argument(
        "--seeds",
        type=bounded_int(MAX_SEEDS),
        default=20,
        help=f"seeds 0..N-1 per case, at most {MAX_SEEDS:,} (default: %(default)s)",
    )
    add_set_option(p, "override a parameter (as for habitbench run); repeatable")
    p.add_argument("--out", required=True, metavar="DIR", help="directory for runs and results")
    add_executor_options(p)
    p.set_defaults(handler=main)


def main(args: argparse.Namespace) -> int:
    from habitbench.studies.lever_press import run_study

    progress = sys.stderr.isatty() if args.progress is None else args.progress
    argv = sys.argv[2:] if len(sys.argv) > 2 else []
    return run_study(
        args.controller,
        args.seeds,
        sets_of(args),
        Path(args.out),
        args.jobs,
        "habitbench lever-press " + shlex.join(argv),
        executor=args.executor,
        address=args.address,
        progress=progress,
    )
