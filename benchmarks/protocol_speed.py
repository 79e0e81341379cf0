"""Wall time of a protocol with 1 and with 2 parallel jobs, measured side by side.

Prints JSON. The runs use fresh output directories and the same protocol, one after the
other in this process, so the ratio is measured under the same machine load; ``--repeat N``
alternates the job counts N times and gives every round's ratio::

    .venv/bin/python benchmarks/protocol_speed.py [--seeds 4] [--decisions 1000] [--repeat 3]

What limits the ratio is split in two: ``work_inflation`` is how much longer the jobs
themselves took with 2 at once than alone (the machine: two busy vCPUs slow each other), and
``executor_efficiency`` is the share of ``jobs x wall`` the workers spent in jobs (what the
executor costs: start-up, handing out, the last job's tail, checks before the first run).
``speedup_if_no_inflation`` is the ratio the executor would give on cores that did not
slow each other.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from hoststat import load_average_1min, steal, steal_pct

from habitbench.studies.parallel import freeze_heap
from habitbench.studies.protocol import (
    CONTROLLERS,
    NEGATIVE_CONTROLS,
    PAPER_PARAMS,
    Protocol,
    run_protocol,
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--decisions", type=int, default=1000)
    ap.add_argument("--jobs", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--executor", default="local", choices=("local", "ray"))
    ap.add_argument("--repeat", type=int, default=1, help="rounds of every job count")
    args = ap.parse_args()
    if args.repeat < 1:
        ap.error("--repeat must be at least 1")
    # one job runs in this process, the others in workers: each with the heap frozen at
    # its start, as ``habitbench`` itself freezes its own process and its workers'
    freeze_heap()
    proto = Protocol(
        seeds=args.seeds,
        decisions=args.decisions,
        shift_decision=args.decisions // 2,
        phases=("paper",),
    )
    # the paper phase's runs, as run_protocol lists them (its controllers and negative
    # controls, every case, every seed)
    n_runs = len(proto.eval_jobs(Path("."), "paper", CONTROLLERS + NEGATIVE_CONTROLS, PAPER_PARAMS))
    out: dict = {
        "protocol": {
            "phases": ["paper"],
            "seeds": args.seeds,
            "decisions": args.decisions,
            "runs": n_runs,
        },
        "executor": args.executor,
        "cpus": os.cpu_count(),
        "rounds": [],
    }
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeat):
            rnd: dict = {
                k: {}
                for k in (
                    "wall_s",
                    "work_s",
                    "executor_efficiency",
                    "steal_pct",
                    "load_average_1min",
                )
            }
            for jobs in args.jobs:
                before = steal()
                t0 = time.perf_counter()
                result = run_protocol(
                    proto, Path(tmp) / f"round{r}-jobs{jobs}", n_jobs=jobs, executor=args.executor
                )
                wall = time.perf_counter() - t0
                if result.computed != n_runs or result.failures:
                    raise SystemExit(
                        f"protocol_speed.py: {result.computed} of {n_runs} runs computed, "
                        f"{len(result.failures)} failed (round {r}, {jobs} jobs)"
                    )
                key = str(jobs)
                rnd["wall_s"][key] = round(wall, 3)
                rnd["work_s"][key] = round(result.work_wall_s, 3)
                rnd["steal_pct"][key] = steal_pct(before, steal())
                rnd["load_average_1min"][key] = load_average_1min()
                rnd["executor_efficiency"][key] = round(result.work_wall_s / (jobs * wall), 3)
            w, work = rnd["wall_s"], rnd["work_s"]
            if "1" in w and "2" in w:
                rnd["speedup_1_to_2"] = round(w["1"] / w["2"], 3)
                rnd["work_inflation_2_vs_1"] = round(work["2"] / work["1"], 3)
                rnd["speedup_if_no_inflation"] = round(
                    rnd["speedup_1_to_2"] * rnd["work_inflation_2_vs_1"], 3
                )
            out["rounds"].append(rnd)
    if all("speedup_1_to_2" in rnd for rnd in out["rounds"]):
        out["speedup_1_to_2"] = [rnd["speedup_1_to_2"] for rnd in out["rounds"]]
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
