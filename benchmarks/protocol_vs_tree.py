"""The paper's protocol on the reference backend, this tree against another, side by side.

Runs ``habitbench paper`` (the grid search, the paper's runs, the best parameters) in this
tree and in a baseline source tree (e.g. a ``git worktree`` of main before a change), each in
a fresh process with its tree first on ``PYTHONPATH``, alternating ``--repeats`` times so
that both see the same machine load. Prints one JSON object: each run's wall time and CPU
time (the process and its workers), the medians, this tree's speed-up over the baseline,
the load average and the host's steal over each run, and whether both trees' runs gave
byte-identical ``summary.json`` files (the same protocol, run for run).

    .venv/bin/python benchmarks/protocol_vs_tree.py --baseline TREE [--seeds 2]
        [--search-seeds 1] [--decisions 2500] [--jobs 1] [--repeats 2]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from hoststat import load_average_1min, steal, steal_pct

HERE = Path(__file__).resolve().parents[1]


def summaries_digest(out: Path) -> str:
    """One digest of every run's summary.json (path and bytes), in path order."""
    h = hashlib.sha256()
    for path in sorted(out.glob("runs/**/summary.json")):
        h.update(str(path.relative_to(out)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def _cpu_children() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run_once(tree: Path, args: argparse.Namespace, out: Path) -> dict:
    cmd = [sys.executable, "-m", "habitbench_cli", "paper", "--no-progress", "--out", str(out)]
    cmd += ["--seeds", str(args.seeds), "--search-seeds", str(args.search_seeds)]
    cmd += ["--decisions", str(args.decisions), "--jobs", str(args.jobs)]
    env = dict(os.environ, PYTHONPATH=str(tree))
    j0, load0, cpu0, t0 = steal(), load_average_1min(), _cpu_children(), time.perf_counter()
    proc = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode:
        raise SystemExit(f"{tree}: habitbench paper failed: {proc.stderr.strip()[-400:]}")
    return {
        "wall_s": round(wall, 2),
        "cpu_s": round(_cpu_children() - cpu0, 2),
        "runs": len(list(out.glob("runs/**/summary.json"))),
        "summaries_sha256": summaries_digest(out),
        "steal_pct": steal_pct(j0, steal()),
        "load_average_1min": [load0, load_average_1min()],
    }


def protocol_arguments(description: str, jobs: bool = True) -> argparse.Namespace:
    """The options of a benchmark that runs the protocol in this tree and ``--baseline``,
    checked (also ``benchmarks/collector.py``'s)."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--baseline", required=True, metavar="TREE", help="another source tree")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--search-seeds", type=int, default=1)
    ap.add_argument("--decisions", type=int, default=2500)
    if jobs:
        ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    args.baseline = Path(args.baseline).resolve()
    if not (args.baseline / "habitbench_cli").is_dir():
        ap.error(f"--baseline {args.baseline} is not a habitbench source tree")
    counts = ("seeds", "search_seeds", "decisions", "jobs", "repeats")
    if min(getattr(args, name, 1) for name in counts) < 1:
        ap.error("--seeds, --search-seeds, --decisions, --jobs and --repeats must be >= 1")
    return args


def compared_trees(args: argparse.Namespace) -> dict[str, Path]:
    """The two trees by the names the JSON gives them."""
    return {"this": HERE, "baseline": args.baseline}


def alternating(
    args: argparse.Namespace, run: Callable[[Path, argparse.Namespace, Path], dict]
) -> dict[str, list[dict]]:
    """``run(tree, args, out)`` in this tree then the baseline, ``--repeats`` times, each
    into its own temporary output directory: both trees see the same machine load."""
    trees = compared_trees(args)
    runs: dict[str, list[dict]] = {name: [] for name in trees}
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.repeats):
            for name, tree in trees.items():
                runs[name].append(run(tree, args, Path(tmp) / f"{name}{k}"))
    return runs


def main() -> None:
    args = protocol_arguments(__doc__.splitlines()[0])
    trees = compared_trees(args)
    runs = alternating(args, run_once)
    median = {
        name: {f: statistics.median(r[f] for r in rs) for f in ("wall_s", "cpu_s")}
        for name, rs in runs.items()
    }
    digests = {r["summaries_sha256"] for rs in runs.values() for r in rs}
    print(
        json.dumps(
            {
                "trees": {name: str(tree) for name, tree in trees.items()},
                "protocol": {
                    "seeds": args.seeds,
                    "search_seeds": args.search_seeds,
                    "decisions": args.decisions,
                    "jobs": args.jobs,
                },
                "runs": runs,
                "median": median,
                "speedup_wall": round(median["baseline"]["wall_s"] / median["this"]["wall_s"], 3),
                "speedup_cpu": round(median["baseline"]["cpu_s"] / median["this"]["cpu_s"], 3),
                "identical_summaries": len(digests) == 1,
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
