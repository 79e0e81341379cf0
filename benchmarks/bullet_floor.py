"""The least the PyBullet paper protocol can cost here: its runs' physics steps and
``stepSimulation``'s own time, on a sample of its runs.

Every K-th run of the protocol's search and paper phases (the best phase repeats their
settings) is run as the protocol runs it, with PyBullet's step timed (thread CPU) inside the
world. Projected to the protocol's 875 runs on 2 cores: the measured CPU of the runs, and
the physics alone, which no change outside PyBullet can remove while the world integrates
the same steps. Prints JSON::

    .venv/bin/python benchmarks/bullet_floor.py [--every 20] [--jobs 2]
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from physics_clock import time_steps

from habitbench.loop.runner import Run, RunSpec
from habitbench.studies.protocol import CONTROLLERS, PAPER_PARAMS, Protocol

PROTOCOL_RUNS = 875  # the default PyBullet protocol: 675 search, 120 paper, 80 best
CORES = 2


def measure(spec: RunSpec, run_dir: str) -> dict[str, Any]:
    """Run ``spec`` as the protocol does, timing every physics step of its world."""
    run = Run(spec)
    client = run.episode.task.client
    physics = time_steps(client)
    steps0 = client.steps
    cpu0 = time.process_time()
    run.execute(Path(run_dir))
    return {
        "controller": spec.controller,
        "case": spec.case,
        "steps": client.steps - steps0,
        "physics_s": physics[0],
        "cpu_s": time.process_time() - cpu0,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--every", type=int, default=20, help="run every K-th job (default: 20)")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    if args.every < 1 or args.jobs < 1:
        ap.error("--every and --jobs must be at least 1")
    proto = Protocol(backend="bullet")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        jobs = [job for _, _, job in proto.search_jobs(root)]
        jobs += proto.eval_jobs(root, "paper", CONTROLLERS, PAPER_PARAMS)
        sample = jobs[:: args.every]
        for _, d in sample:
            d.mkdir(parents=True)
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            rows = list(pool.map(measure, [s for s, _ in sample], [str(d) for _, d in sample]))
    steps = [r["steps"] for r in rows]
    physics = [r["physics_s"] for r in rows]
    cpu = [r["cpu_s"] for r in rows]
    mean_physics = statistics.fmean(physics)
    out = {
        "sampled_runs": len(rows),
        "of_runs": len(jobs),
        "steps_per_run": {"mean": round(statistics.fmean(steps)), "min": min(steps)},
        "step_us": round(sum(physics) / sum(steps) * 1e6, 1),
        "physics_s_per_run": round(mean_physics, 3),
        "cpu_s_per_run": round(statistics.fmean(cpu), 3),
        "physics_share_of_run": round(sum(physics) / sum(cpu), 3),
        "projected_protocol_wall_s": {
            "as_measured": round(statistics.fmean(cpu) * PROTOCOL_RUNS / CORES),
            "physics_alone": round(mean_physics * PROTOCOL_RUNS / CORES),
        },
        "runs": rows,
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
