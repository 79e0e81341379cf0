"""Throughput of a fixed sweep: runs per second, CPU and bytes per run, projected wall times.

Prints JSON. The sweep is a slice of ``habitbench map`` (default: 2 cells x 120 runs, the
map's protocol: MF, MB, MB+MF x Regular, Speed Shift x 20 seeds x 2,500 decisions), run with
``--jobs`` workers into a fresh directory. ``--baseline TREE`` runs the same sweep with another
source tree first on ``PYTHONPATH`` (e.g. a ``git worktree`` of an older commit), alternating
with this tree, so the two are measured under the same machine load; every measurement
quotes the steal time of ``/proc/stat`` over it::

    .venv/bin/python benchmarks/sweep_scale.py [--seeds 20] [--jobs 2] [--repeats 1]
        [--backend reference] [--baseline /tmp/main-884162d]

Projections (``projected_wall_s``): the full default map (72 cells x 120 runs) and the
paper's protocol (875 runs: search, paper, best), each from the measured CPU seconds per run
of each controller and the measured parallel throughput (CPU seconds per wall second):
``sum(runs of controller c x cpu per run of c) / (cpu / wall)``; on a shared host the
throughput is what the others left, so ``projected_wall_s_two_free_cores`` divides the same
CPU by 2 instead (what a quiet 2-core host would take). Runs shorter than 2,500 decisions are
scaled up linearly.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from hoststat import load_average_1min, steal, steal_pct

HERE = Path(__file__).resolve()


def paper_protocol_mix() -> dict[str, int]:
    """Runs per controller of the default paper protocol (875 runs)."""
    from habitbench.studies.protocol import CONTROLLERS, EXPERTS, PAPER_GRID, Protocol, grid_points

    p = Protocol()
    mix = {c: 0 for c in CONTROLLERS}
    for e in EXPERTS:
        mix[e] += len(grid_points(PAPER_GRID[e])) * p.search_seeds  # search
        mix[e] += 2 * p.seeds  # best: both cases
    for c in CONTROLLERS:
        mix[c] += 2 * p.seeds  # paper phase
    return mix


_ORIGINAL: Any = None


def timed(spec: Any, run_dir: Any) -> Any:
    """The job function, timed in the worker: its CPU seconds per run."""
    t0 = time.process_time()
    outcome = _ORIGINAL(spec, run_dir)
    outcome.cpu_s = time.process_time() - t0
    return outcome


def inner(args: argparse.Namespace) -> dict[str, Any]:
    """One measurement in this process (with whatever tree is first on the path)."""
    import habitbench.studies.parallel as par
    from habitbench.studies.findings_map import FindingsMap

    global _ORIGINAL
    _ORIGINAL = par.complete_job
    # a worker (forked after this) finds the job function by its name, now ``timed``
    timed.__module__, timed.__qualname__ = par.__name__, "complete_job"
    par.complete_job = timed
    fmap = FindingsMap(
        durations_ms=(100.0,),
        jitters=(1.0,),
        latency_scales=tuple(args.latency_scales),
        seeds=args.seeds,
        decisions=args.decisions,
        backend=args.backend,
    )
    with tempfile.TemporaryDirectory(dir=args.tmp) as tmp:
        root = Path(tmp)
        jobs = [j for cell in fmap.cells for j in fmap.jobs(root, cell)]
        before, c0 = steal(), resource.getrusage(resource.RUSAGE_CHILDREN)
        s0, t0 = time.process_time(), time.perf_counter()
        outcomes = par.run_many(jobs, args.jobs)
        wall = time.perf_counter() - t0
        c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = time.process_time() - s0 + (c1.ru_utime + c1.ru_stime - c0.ru_utime - c0.ru_stime)
        after = steal()
        failed = [o.error for o in outcomes if not o.ok]
        bags = [Path(o.run_dir) / "run.bag" for o in outcomes if o.ok]
        sizes = [b.stat().st_size for b in bags]
    per_controller: dict[str, list[float]] = {}
    for (spec, _), o in zip(jobs, outcomes, strict=True):
        per_controller.setdefault(spec.controller, []).append(getattr(o, "cpu_s", float("nan")))
    cpu_per = {c: sum(v) / len(v) for c, v in per_controller.items()}
    rate = cpu / wall  # CPU seconds per wall second the sweep got
    full_map = 72 * 6 * 20  # cells x (controllers x cases) x seeds
    scale = 2500 / args.decisions
    map_cpu = sum(full_map / 3 * cpu_per[c] * scale for c in cpu_per)
    paper_cpu = sum(
        n * cpu_per.get(c, float("nan")) * scale for c, n in paper_protocol_mix().items()
    )
    return {
        "tree": str(Path(sys.modules["habitbench"].__file__).parents[1]),
        "runs": len(jobs),
        "failed": len(failed),
        "wall_s": round(wall, 2),
        "cpu_s": round(cpu, 2),
        "runs_per_s": round(len(jobs) / wall, 3),
        "cpu_per_run_s": round(cpu / len(jobs), 4),
        "cpu_per_run_by_controller_s": {c: round(v, 4) for c, v in sorted(cpu_per.items())},
        "cpu_per_wall_s": round(rate, 3),
        "bytes_per_run": round(sum(sizes) / max(1, len(sizes))),
        "steal_pct": steal_pct(before, after),
        "projected_wall_s": {
            "map_72_cells_8640_runs": round(map_cpu / rate, 1),
            "paper_protocol_875_runs": round(paper_cpu / rate, 1),
        },
        # the same CPU on 2 cores that do nothing else (a quiet host), the ideal
        "projected_wall_s_two_free_cores": {
            "map_72_cells_8640_runs": round(map_cpu / 2, 1),
            "paper_protocol_875_runs": round(paper_cpu / 2, 1),
        },
        "load_average_1min_after": load_average_1min(),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20, help="seeds per group (120 runs a cell)")
    ap.add_argument("--decisions", type=int, default=2500)
    ap.add_argument("--latency-scales", type=float, nargs="+", default=[1.0, 10.0])
    ap.add_argument("--backend", default="reference")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=1, help="measurements per tree")
    ap.add_argument("--baseline", default=None, metavar="TREE", help="another source tree")
    ap.add_argument("--tmp", default=None, help="where run directories go")
    ap.add_argument("--inner", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.inner:
        print(json.dumps(inner(args)))
        return
    trees = {"this": str(HERE.parents[1])}
    if args.baseline:
        trees["baseline"] = str(Path(args.baseline).resolve())
    passthrough = [
        "--seeds", str(args.seeds), "--decisions", str(args.decisions), "--backend",
        args.backend, "--jobs", str(args.jobs), "--latency-scales",
        *[str(s) for s in args.latency_scales],
    ]  # fmt: skip
    if args.tmp:
        passthrough += ["--tmp", args.tmp]
    results: dict[str, list[dict[str, Any]]] = {name: [] for name in trees}
    for _ in range(args.repeats):
        for name, tree in trees.items():  # alternate: same load for both
            env = {**os.environ, "PYTHONPATH": tree}
            proc = subprocess.run(
                [sys.executable, str(HERE), "--inner", *passthrough],
                env=env,
                capture_output=True,
                text=True,
                cwd=tree,
            )
            if proc.returncode != 0:
                raise SystemExit(f"{name} ({tree}) failed:\n{proc.stderr}")
            results[name].append(json.loads(proc.stdout.strip().splitlines()[-1]))
    out: dict[str, Any] = {
        "sweep": {
            "cells": len(args.latency_scales),
            "runs_per_cell": 6 * args.seeds,
            "decisions": args.decisions,
            "backend": args.backend,
            "jobs": args.jobs,
            "cpus": os.cpu_count(),
        },
        "results": results,
    }
    if "baseline" in results:
        out["ratio_baseline_to_this"] = {
            key: [
                round(b[key] / t[key], 3) if t[key] else None
                for b, t in zip(results["baseline"], results["this"], strict=True)
            ]
            for key in ("wall_s", "cpu_per_run_s", "bytes_per_run")
        }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
