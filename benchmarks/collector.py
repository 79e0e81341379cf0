#!/usr/bin/env python3
"""The garbage collector's share of the paper protocol, this tree against another.

Runs ``habitbench paper`` as the command line runs it (``habitbench_cli.main()`` in the
process: heap frozen, the collector's thresholds of ``habitbench.studies.parallel``) in a
fresh process per tree, alternating ``--repeats`` times, with a ``gc.callbacks`` hook that
times every collection. Prints one JSON object: per run the wall time, the collections and
seconds per generation, the thresholds in force and the peak resident memory; whether every
run's ``summary.json`` files were byte-identical; the host's steal and load.

    .venv/bin/python benchmarks/collector.py --baseline TREE [--repeats 2] [--seeds 2]
        [--search-seeds 1] [--decisions 2500]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

from hoststat import load_average_1min, steal, steal_pct
from protocol_vs_tree import alternating, compared_trees, protocol_arguments, summaries_digest

#: what each timed process runs: the protocol through the command line's own entry point,
#: every collection timed (argv: out, seeds, search seeds, decisions)
_CHILD = r"""
import gc, json, resource, sys, time
from collections import Counter, defaultdict
seconds, count, started = defaultdict(float), Counter(), [0.0]
def timed(phase, info):
    if phase == "start":
        started[0] = time.perf_counter()
    else:
        g = info["generation"]
        seconds[g] += time.perf_counter() - started[0]
        count[g] += 1
gc.callbacks.append(timed)
import habitbench_cli
out, seeds, search, decisions = sys.argv[1:5]
sys.argv = ["habitbench", "paper", "--no-progress", "--out", out, "--seeds", seeds,
            "--search-seeds", search, "--decisions", decisions, "--jobs", "1"]
t0 = time.perf_counter()
code = habitbench_cli.main()
wall = time.perf_counter() - t0
print(json.dumps({
    "exit": code,
    "wall_s": round(wall, 2),
    "thresholds": list(gc.get_threshold()),
    "collections": {str(g): count[g] for g in range(3)},
    "collector_s": {str(g): round(seconds[g], 3) for g in range(3)},
    "collector_total_s": round(sum(seconds.values()), 3),
    "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // 1024,
}))
"""


def run_once(tree: Path, args: argparse.Namespace, out: Path) -> dict:
    cmd = [sys.executable, "-c", _CHILD, str(out), str(args.seeds), str(args.search_seeds)]
    cmd.append(str(args.decisions))
    env = dict(os.environ, PYTHONPATH=str(tree))
    j0, load0 = steal(), load_average_1min()
    proc = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
    if proc.returncode:
        raise SystemExit(f"{tree}: habitbench paper failed: {proc.stderr.strip()[-400:]}")
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    result["summaries_sha256"] = summaries_digest(out)
    result["steal_pct"] = steal_pct(j0, steal())
    result["load_average_1min"] = [load0, load_average_1min()]
    return result


def main() -> None:
    args = protocol_arguments(__doc__.splitlines()[0], jobs=False)
    trees = compared_trees(args)
    runs = alternating(args, run_once)
    digests = {r.pop("summaries_sha256") for rs in runs.values() for r in rs}
    print(
        json.dumps(
            {
                "trees": {name: str(tree) for name, tree in trees.items()},
                "runs": runs,
                "identical_summaries": len(digests) == 1,
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
