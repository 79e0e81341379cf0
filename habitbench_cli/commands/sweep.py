"""``habitbench sweep``: a grid search of any controller's parameters, on its own."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from habitbench.limits import MAX_SEEDS
from habitbench.outputs import json_ready
from habitbench_cli.commands.common import (
    add_executor_options,
    add_recording_options,
    add_world_options,
    bounded_int,
    nonneg_int,
    recording_of,
    sets_of,
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sweep",
        help="grid search of a controller's parameters",
        description="Run CONTROLLER on every point of the grid (the product of the --grid "
        "values) for --seeds seeds, then rank the points by mean cumulative reward, then by "
        "its sd (the paper's criterion). Writes OUT/<point>/seed-<s>/ (bags, summaries), "
        "OUT/sweep.md and OUT/sweep.json. Finished runs in OUT are reused.",
    )
    p.add_argument(
        "--controller",
        default="mf",
        help="meta-controller: mf, mb, random or a plugin (default: %(default)s)",
    )
    p.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="KEY=V1,V2,...",
        required=True,
        help="a parameter and its values, KEY as in --set (alpha, mb.tau, "
        "task.belt_speed); repeatable: the grid is the product",
    )
    p.add_argument(
        "--seeds",
        type=bounded_int(MAX_SEEDS),
        default=5,
        help=f"seeds per grid point, at most {MAX_SEEDS} (default: %(default)s)",
    )
    p.add_argument(
        "--first-seed",
        type=nonneg_int,
        default=0,
        help="seeds are FIRST-SEED, FIRST-SEED+1, ... (default: %(default)s)",
    )
    add_world_options(p)
    add_recording_options(p, record_default="decisions")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    add_executor_options(p)
    p.set_defaults(handler=main)


def parse_grid(items: list[str]) -> dict[str, list[str]]:
    """``["alpha=0.1,0.5"]`` -> ``{"alpha": ["0.1", "0.5"]}``; refuses malformed items."""
    from habitbench.errors import ConfigError

    grid: dict[str, list[str]] = {}
    for item in items:
        key, sep, values = item.partition("=")
        vals = [v.strip() for v in values.split(",") if v.strip()]
        if not sep or not key.strip() or not vals:
            raise ConfigError(f"--grid expects KEY=V1,V2,..., got {item!r}")
        if key.strip() in grid:
            raise ConfigError(f"--grid {key.strip()} given twice")
        grid[key.strip()] = vals
    return grid


def main(args: argparse.Namespace) -> int:
    from habitbench.analysis import describe, metric
    from habitbench.loop.runner import RunSpec
    from habitbench.studies.parallel import run_many
    from habitbench.studies.protocol import SearchRow, grid_points, point_name, rank_search

    grid = parse_grid(args.grid)
    base = sets_of(args)
    points = grid_points(grid)
    out = Path(args.out)
    jobs, keys = [], []
    for point in points:
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            spec = RunSpec(
                controller=args.controller,
                task=args.task,
                backend=args.backend,
                case=args.case,
                decisions=args.decisions,
                seed=seed,
                sets={**base, **point},
                time_model=args.time_model,
                time_scale=args.time_scale,
                decision_timeout_s=args.decision_timeout,
                camera_images=False,
                **recording_of(args),
            )
            if seed == args.first_seed:  # each point's settings, before any run starts
                spec.check()
            jobs.append((spec, out / point_name(point) / f"seed-{seed}"))
            keys.append(point_name(point))
    progress = sys.stderr.isatty() if args.progress is None else args.progress
    outcomes = run_many(
        jobs,
        n_jobs=args.jobs,
        executor=args.executor,
        address=args.address,
        progress=progress,
        desc="sweep",
    )
    by_point: dict[str, list] = {point_name(p): [] for p in points}
    failed = 0
    for key, o in zip(keys, outcomes, strict=True):
        for w in o.warnings:
            print(f"habitbench: warning: {w}", file=sys.stderr)
        if o.ok:
            by_point[key].append(o.result)
        else:
            failed += 1
            print(f"habitbench: run failed: {o.run_dir}: {o.error}", file=sys.stderr)
    rows = []
    for p in points:
        runs = by_point[point_name(p)]
        cr, sl = describe(metric(runs, "cumulative_reward")), describe(metric(runs, "slope_last15"))
        rows.append(SearchRow(args.controller, p, cr.mean, cr.sd, sl.mean, cr.n))
    ranked = rank_search(rows).get(args.controller, [])
    lines = [
        f"# sweep of {args.controller} ({args.case}, {args.decisions} decisions, "
        f"{args.seeds} seeds per point)",
        "",
        "| rank | point | runs | CR mean | CR sd | slope_last15 |",
        "|---|---|---|---|---|---|",
    ]
    for i, r in enumerate(ranked, 1):
        lines.append(
            f"| {i} | {point_name(r.point)} | {r.runs} | {r.cr_mean:.2f} | "
            f"{r.cr_sd:.2f} | {r.slope_mean:.4f} |"
        )
    (out / "sweep.md").write_text("\n".join(lines) + "\n")
    (out / "sweep.json").write_text(
        json.dumps(
            json_ready(
                [
                    {
                        "point": r.point,
                        "runs": r.runs,
                        "cr_mean": r.cr_mean,
                        "cr_sd": r.cr_sd,
                        "slope_last15_mean": r.slope_mean,
                    }
                    for r in ranked
                ]
            ),
            indent=2,
        )
        + "\n"
    )
    print("\n".join(lines))
    return 1 if failed else 0
