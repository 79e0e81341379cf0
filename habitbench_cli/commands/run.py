"""``habitbench run``: one controller, one case, one seed -> run.bag + summary.json."""

from __future__ import annotations

import argparse
import json
import sys
import time

from habitbench.outputs import json_ready
from habitbench_cli.commands.common import (
    add_recording_options,
    add_world_options,
    nonneg_int,
    recording_of,
    sets_of,
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "run",
        help="run one controller on one case and record it",
        description="Run a controller (meta-controller plugin) on the task and write "
        "OUT/run.bag (ROS 1 bag, topics in the README) and OUT/summary.json.",
    )
    p.add_argument(
        "--controller",
        default="mf",
        help="meta-controller: mf, mb, random, or any registered plugin or "
        "module:Class (default: %(default)s)",
    )
    add_world_options(p)
    p.add_argument("--seed", type=nonneg_int, default=0, help="random seed (default: %(default)s)")
    add_recording_options(p)
    p.add_argument(
        "--out",
        required=True,
        metavar="DIR",
        help="new or empty directory for run.bag and summary.json",
    )
    p.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar (default: when stderr is a terminal)",
    )
    p.set_defaults(handler=main)


def main(args: argparse.Namespace) -> int:
    from habitbench.loop.runner import RunSpec, run

    spec = RunSpec(
        controller=args.controller,
        task=args.task,
        backend=args.backend,
        case=args.case,
        decisions=args.decisions,
        seed=args.seed,
        sets=sets_of(args),
        time_model=args.time_model,
        time_scale=args.time_scale,
        decision_timeout_s=args.decision_timeout,
        **recording_of(args),
    )
    progress = sys.stderr.isatty() if args.progress is None else args.progress
    t0 = time.perf_counter()
    summary = run(spec, args.out, progress=progress, stop_on_signals=True)
    keys = (
        "decisions",
        "cumulative_reward",
        "slope_last15",
        "blocks_pushed",
        "blocks_missed",
        "expert_share",
        "deciding_share",
        "slope_before_shift",
        "loss_at_shift",
    )
    shown = {k: summary[k] for k in keys if k in summary}
    print(json.dumps(json_ready(shown), sort_keys=True))
    print(
        f"wrote {args.out}/run.bag and summary.json in {time.perf_counter() - t0:.2f} s",
        file=sys.stderr,
    )
    return 0
