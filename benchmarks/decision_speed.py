#!/usr/bin/env python3
"""Decision-layer speed: prints one JSON object.

* ``mf_decide_learn_us``: one habitual decision plus one Q-learning update (median µs).
* ``mb_plan``: flexible planning to convergence (from scratch, no focus, no budget) against
  the number of known states, with the modelled cost beside the measured time (their ratio
  checks the constants of ``decision/timing.py``).
* ``run_2500_s``: a whole ``habitbench run`` (MF, reference backend, bag included), start-up
  of the Python process included, median of ``--repeats``.

Run on one core: ``taskset -c 0 python benchmarks/decision_speed.py``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from decision.base import build_params
from decision.experts.flexible import FlexibleExpert, FlexibleParams
from decision.experts.habitual import HabitualExpert, HabitualParams
from decision.timing import TimeModel


def bench_mf(n_states: int = 300, calls: int = 20000, repeats: int = 5) -> float:
    rng = np.random.default_rng(0)
    mf = HabitualExpert(3, build_params(HabitualParams, {}, "mf"), rng, TimeModel())
    states = rng.integers(0, n_states, size=calls + 1)
    rewards = rng.choice([0.0, -0.03, 0.97], size=calls)
    for s in range(n_states):
        mf.learn(s, 0, 0.0, s)
    per_call = []
    for _ in range(repeats):
        t0 = time.perf_counter_ns()
        for i in range(calls):
            p = mf.propose(int(states[i]), n_states)
            mf.learn(int(states[i]), p.action, float(rewards[i]), int(states[i + 1]))
        per_call.append((time.perf_counter_ns() - t0) / calls / 1000)
    return statistics.median(per_call)


def synthetic_mb(n_states: int, seed: int = 0) -> FlexibleExpert:
    """A learned model of ``n_states`` states, 3 actions, 1-3 successors per state-action."""
    prm = build_params(
        FlexibleParams,
        {"focus": False, "budget_s": 1e9, "max_sweeps": 10_000, "warm_start": False},
        "mb",
    )
    mb = FlexibleExpert(3, prm, np.random.default_rng(seed), TimeModel())
    rng = np.random.default_rng(seed)
    for s in range(n_states):
        for a in range(3):
            for _ in range(int(rng.integers(1, 4))):
                mb.learn(
                    s, a, float(rng.choice([0.0, -0.03, 0.97])), int(rng.integers(0, n_states))
                )
    return mb


def bench_mb(sizes: list[int], repeats: int = 5) -> list[dict[str, float]]:
    out = []
    for n in sizes:
        mb = synthetic_mb(n)
        times, plan = [], {}
        for _ in range(repeats):
            t0 = time.perf_counter_ns()
            plan = mb.plan(0)
            times.append((time.perf_counter_ns() - t0) / 1e6)
        ms = statistics.median(times)
        out.append(
            {
                "states": n,
                "edges": int(mb.edge_sa.n),
                "sweeps": int(plan["sweeps"]),
                "measured_ms": round(ms, 4),
                "modelled_ms": round(plan["modelled_s"] * 1e3, 4),
                "modelled_over_measured": round(plan["modelled_s"] * 1e3 / ms, 3),
            }
        )
    return out


def bench_run(repeats: int) -> float:
    times = []
    exe = [sys.executable, "-m", "habitbench_cli"]
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            subprocess.run(
                [
                    *exe,
                    "run",
                    "--controller",
                    "mf",
                    "--decisions",
                    "2500",
                    "--out",
                    str(Path(tmp) / "r"),
                    "--no-progress",
                ],
                check=True,
                capture_output=True,
            )
            times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3, help="repeats of each measurement")
    ap.add_argument("--sizes", default="10,100,1000,10000", help="MB model sizes (states)")
    args = ap.parse_args()
    result = {
        "machine": {
            "cpu_count": os.cpu_count(),
            "python": platform.python_version(),
            "platform": platform.platform(),
            "affinity": len(os.sched_getaffinity(0)),
        },
        "mf_decide_learn_us": round(bench_mf(repeats=args.repeats), 3),
        "mb_plan": bench_mb([int(s) for s in args.sizes.split(",")], repeats=args.repeats),
        "run_2500_s": round(bench_run(args.repeats), 3),
        "targets": {"mf_decide_learn_us": 20, "mb_plan_1000_states_ms": 2, "run_2500_s": 2},
    }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
