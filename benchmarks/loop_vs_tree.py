#!/usr/bin/env python3
"""The one loop, this tree against another, both at once: one process on each core.

Why at once: a shared host's speed moves from minute to minute by more than a change saves
(the same tree measured 48 and 56 µs a decision an hour apart). Two runs made at the same
time, one on each core, meet the same load; the cores are swapped every round, since one may
be busier than the other. Each process runs ``habitbench.loop.runner.run`` (reference
conveyor, the controller given, ``--repeats`` runs after one that is not counted) and gives
its least in-process CPU per decision; the ratio baseline / this is taken round by round.
Both trees must give the same run (the same cumulative reward and final sim time), which is
checked.

``--what job`` times a sweep's job instead (:func:`habitbench.studies.parallel.complete_job`,
in a process whose heap is frozen as a worker's: the run, then its record read back from the
bytes written, as every run of ``paper``, ``compare`` and ``map`` is), and ``--what read``
the read back alone (``read_written`` and ``result_of`` of one run's kept bytes).

Prints one JSON object: per controller, each round's µs per decision of both trees and their
ratio, the median ratio, whether the runs were identical; the host's steal and load.

    .venv/bin/python benchmarks/loop_vs_tree.py --baseline TREE [--controllers mf mb random]
        [--record decisions|full] [--decisions 2500] [--rounds 4] [--repeats 3]
        [--what run|job|read]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

from hoststat import load_average_1min, steal, steal_pct

HERE = Path(__file__).resolve().parents[1]

#: one process's measurement: its tree first on the path, pinned to one core by the parent
MEASURE = """
import gc, json, sys, tempfile, time
from pathlib import Path
from habitbench.loop.runner import Run, RunSpec, prepare_output, run
controller, record, n, repeats = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
what = sys.argv[5]
best, summary = float("inf"), {}
with tempfile.TemporaryDirectory() as tmp:
    spec = RunSpec(controller=controller, decisions=n, seed=0, record=record)
    if what == "read":
        from habitbench.analysis.runs import ANALYSED_TOPICS, result_of
        from recording import read_written
        runner = Run(spec)
        summary = runner.execute(prepare_output(Path(tmp) / "r"), keep=True)
        gc.freeze()  # the run's heap: a worker's is frozen (parallel.freeze_heap)
        def once(k):
            result_of(read_written(runner.recorder, ANALYSED_TOPICS))
            return summary
    elif what == "job":
        from habitbench.studies.parallel import complete_job
        gc.freeze()  # as a sweep's worker does (parallel.freeze_heap)
        def once(k):
            outcome = complete_job(spec, Path(tmp) / f"r{k}")
            return outcome.result.summary
    else:
        def once(k):
            return run(spec, Path(tmp) / f"r{k}")
    for k in range(repeats + 1):  # the first warms the imports and caches: not counted
        t = time.process_time()
        summary = once(k)
        if k:
            best = min(best, time.process_time() - t)
print(json.dumps({"us": best / n * 1e6, "reward": summary["cumulative_reward"],
                  "sim_time_s": summary["sim_time_s"]}))
"""


def start(tree: Path, cpu: int | None, args: argparse.Namespace, controller: str):
    """The measuring process of ``tree`` on core ``cpu`` (None: wherever the kernel puts it)."""
    cmd = [sys.executable, "-c", MEASURE, controller, args.record, str(args.decisions)]
    cmd += [str(args.repeats), args.what]
    env = dict(os.environ, PYTHONPATH=str(tree))

    def pin() -> None:
        if cpu is not None:
            os.sched_setaffinity(0, {cpu})

    return subprocess.Popen(
        cmd,
        cwd="/",
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=pin,
    )


def result(proc: subprocess.Popen, tree: Path) -> dict:
    out, err = proc.communicate()
    if proc.returncode:
        raise SystemExit(f"{tree}: the run failed: {err.strip()[-400:]}")
    return json.loads(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", required=True, metavar="TREE", help="another source tree")
    ap.add_argument("--controllers", nargs="+", default=["mf", "mb", "random"])
    ap.add_argument("--record", choices=("decisions", "full"), default="decisions")
    ap.add_argument("--decisions", type=int, default=2500)
    ap.add_argument("--rounds", type=int, default=4, help="pairs of runs (cores swapped)")
    ap.add_argument("--repeats", type=int, default=3, help="counted runs in each process")
    ap.add_argument(
        "--what",
        choices=("run", "job", "read"),
        default="run",
        help="what is timed: a run (default), a sweep's job (the run and its read back), or "
        "the read back alone",
    )
    args = ap.parse_args()
    baseline = Path(args.baseline).resolve()
    if not (baseline / "habitbench" / "loop").is_dir():
        ap.error(f"--baseline {baseline} is not a habitbench source tree")
    if min(args.decisions, args.rounds, args.repeats) < 1:
        ap.error("--decisions, --rounds and --repeats must be >= 1")
    cpus = sorted(os.sched_getaffinity(0))
    pair = cpus[:2] if len(cpus) >= 2 else None
    j0, load0 = steal(), load_average_1min()
    out: dict[str, dict] = {}
    for controller in args.controllers:
        rounds, runs = [], []
        for k in range(args.rounds):
            cores = (None, None) if pair is None else (pair[k % 2], pair[1 - k % 2])
            if pair is None:  # one core: in turn, not at once
                this = result(start(HERE, None, args, controller), HERE)
                base = result(start(baseline, None, args, controller), baseline)
            else:
                procs = (
                    start(HERE, cores[0], args, controller),
                    start(baseline, cores[1], args, controller),
                )
                this, base = result(procs[0], HERE), result(procs[1], baseline)
            runs += [this, base]
            rounds.append(
                {
                    "this_us": round(this["us"], 2),
                    "baseline_us": round(base["us"], 2),
                    "baseline_over_this": round(base["us"] / this["us"], 3),
                    "this_core": cores[0],
                }
            )
        out[controller] = {
            "rounds": rounds,
            "median_baseline_over_this": statistics.median(r["baseline_over_this"] for r in rounds),
            "identical_runs": len({(r["reward"], r["sim_time_s"]) for r in runs}) == 1,
        }
    print(
        json.dumps(
            {
                "trees": {"this": str(HERE), "baseline": str(baseline)},
                "record": args.record,
                "what": args.what,
                "decisions": args.decisions,
                "at_once": pair is not None,
                "controllers": out,
                "host": {
                    "steal_pct": steal_pct(j0, steal()),
                    "load_1min": [load0, load_average_1min()],
                    "python": sys.version.split()[0],
                },
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
