"""``habitbench map``: the paper's evaluation at every reading of its unstated timing."""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import time
from pathlib import Path

from decision.base import parse_number
from decision.errors import ParameterError
from habitbench.limits import MAX_DECISIONS, MAX_SEEDS
from habitbench_cli.commands.common import (
    add_executor_options,
    add_recording_options,
    add_set_option,
    bounded_int,
    decisions_count,
    recording_of,
    sets_of,
)


def _floats(text: str) -> tuple[float, ...]:
    try:
        values = tuple(parse_number("value", x.strip()) for x in text.split(",") if x.strip())
    except ParameterError:
        raise argparse.ArgumentTypeError(f"expects comma-separated numbers, got {text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError("expects at least one number")
    return values


def register(sub: argparse._SubParsersAction) -> None:
    from habitbench.studies.map_axes import DURATIONS_MS, JITTERS, LATENCY_SCALES

    p = sub.add_parser(
        "map",
        help="the findings at every reading of the paper's unstated timing",
        description="For every cell of action duration x timing jitter x decision-latency "
        "scale, run the paper protocol's evaluation groups (MF, MB, MB+MF; Regular and Speed "
        "Shift; the paper's parameters) and test the paper's findings. Writes OUT/map.md, "
        "OUT/map.json and a heat map per finding (OUT/figures/). Finished runs are reused, "
        "so an interrupted map resumes.",
    )
    fmt = ",".join
    p.add_argument(
        "--durations-ms",
        type=_floats,
        default=DURATIONS_MS,
        metavar="LIST",
        help=f"every action's duration, ms (default: {fmt(f'{d:g}' for d in DURATIONS_MS)})",
    )
    p.add_argument(
        "--jitters",
        type=_floats,
        default=JITTERS,
        metavar="LIST",
        help="ROS timing jitter as multiples of the paper preset's (default: "
        f"{fmt(f'{j:g}' for j in JITTERS)})",
    )
    p.add_argument(
        "--latency-scales",
        type=_floats,
        default=LATENCY_SCALES,
        metavar="LIST",
        help="multiples of every decision's charged time (default: "
        f"{fmt(f'{s:g}' for s in LATENCY_SCALES)})",
    )
    p.add_argument(
        "--seeds",
        type=bounded_int(MAX_SEEDS),
        default=20,
        help="seeds per evaluation group (default: %(default)s)",
    )
    p.add_argument(
        "--decisions",
        type=decisions_count,
        default=2500,
        help=f"decisions per run, at most {MAX_DECISIONS:,}; the shift is at half "
        "(default: %(default)s)",
    )
    p.add_argument("--backend", default="reference", help="task backend (default: %(default)s)")
    add_set_option(p, "extra parameter for every run; repeatable")
    add_recording_options(p, record_default="decisions")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    add_executor_options(p)
    p.set_defaults(handler=main)


def main(args: argparse.Namespace) -> int:
    from habitbench.reports.map_report import heat_maps, markdown
    from habitbench.studies.findings_map import FindingsMap, run_map, verdict_of

    spec = FindingsMap(
        tuple(args.durations_ms),
        tuple(args.jitters),
        tuple(args.latency_scales),
        args.seeds,
        args.decisions,
        args.backend,
        sets_of(args),
        **recording_of(args),
    )
    spec.validate()
    out = Path(args.out)  # checked by the command line, with every command's --out
    command = "habitbench map " + shlex.join(sys.argv[2:]) if len(sys.argv) > 2 else None
    progress = sys.stderr.isatty() if args.progress is None else args.progress
    t0 = time.perf_counter()
    results = run_map(spec, out, args.jobs, args.executor, args.address, progress, command)
    wall = time.perf_counter() - t0
    figures = heat_maps(spec, results, out / "figures")
    (out / "map.md").write_text(markdown(spec, results, command, wall))
    cells = [
        {
            "cell": r.cell.name,
            "duration_ms": r.cell.duration_ms,
            "jitter": r.cell.jitter,
            "latency_scale": r.cell.latency_scale,
            "mb_states": None if math.isnan(r.mb_states) else r.mb_states,
            "runs": r.runs,
            "failed": r.failed,
            # a finding without data has no verdict and no p (null, never JSON-less NaN)
            "findings": {
                f.number: {
                    "verdict": verdict_of(f),
                    "p": None if verdict_of(f) is None else f.p_value,
                }
                for f in r.findings
            },
        }
        for r in results
    ]
    (out / "cells.json").write_text(json.dumps(cells, indent=1, sort_keys=True) + "\n")
    failed = sum(r.failed for r in results)
    print(
        f"wrote {out}/map.md, cells.json and {len(figures)} figures: {len(results)} cells, "
        f"{failed} runs failed, {wall:.0f} s",
        file=sys.stderr,
    )
    return 1 if failed else 0
