"""``habitbench two-step``: the two-step task's signature (Daw et al. 2011) per controller.

Runs each controller's agents (seeds 0..N-1) on the two-step task, then reports the stay
probabilities by the previous trial's reward × transition and the logistic regression of
the original (per agent, then across agents): :mod:`habitbench.studies.two_step`.
"""

from __future__ import annotations

import argparse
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
        "two-step",
        help="the two-step task's signature per controller (Daw et al. 2011)",
        description="Run N agents of each controller on the two-step task, then write "
        "two_step_<case>.md/.json/.png: stay probabilities by previous reward × transition "
        "and the logistic regression stay ~ reward × transition (per agent, then across "
        "agents, statsmodels). Finished runs in --out are reused.",
    )
    p.add_argument(
        "--controllers",
        default="mf,mb,random,lee",
        help="comma-separated meta-controllers (default: %(default)s)",
    )
    p.add_argument(
        "--agents",
        type=bounded_int(MAX_SEEDS),
        default=20,
        help=f"agents (seeds) per controller, at most {MAX_SEEDS:,} (default: %(default)s)",
    )
    p.add_argument(
        "--case",
        default="regular",
        choices=("regular", "long"),
        help="regular: 201 trials (the original's); long: 1000 (default: %(default)s)",
    )
    add_set_option(p, "override a parameter (as for habitbench run); repeatable")
    add_executor_options(p)
    p.add_argument("--out", required=True, metavar="DIR", help="directory for runs and results")
    p.set_defaults(handler=main)


def main(args: argparse.Namespace) -> int:
    from habitbench.errors import ConfigError
    from habitbench.loop.runner import RunSpec
    from habitbench.studies.two_step import run_study

    controllers = [c.strip() for c in args.controllers.split(",") if c.strip()]
    if not controllers or len(set(controllers)) != len(controllers):
        raise ConfigError(f"--controllers must name distinct controllers, got {args.controllers!r}")
    sets = sets_of(args)
    for c in controllers:  # unknown controllers and bad settings, before any run
        RunSpec(controller=c, task="two-step", case=args.case, sets=sets).check()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    progress = sys.stderr.isatty() if args.progress is None else args.progress
    command = (
        "habitbench " + " ".join(sys.argv[1:])
        if sys.argv[0].endswith(("habitbench", "habitbench_cli/__main__.py"))
        else "habitbench two-step ..."
    )
    return run_study(
        controllers,
        args.agents,
        args.case,
        sets,
        out,
        args.jobs,
        progress,
        command,
        executor=args.executor,
        address=args.address,
    )
