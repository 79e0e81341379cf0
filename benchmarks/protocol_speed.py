"""Wall time of a protocol with 1 and with 2 parallel jobs, measured side by side.

Prints JSON. The two runs use fresh output directories and the same protocol, one after the
other in this process, so the ratio is measured under the same machine load::

    .venv/bin/python benchmarks/protocol_speed.py [--seeds 4] [--decisions 1000]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from hoststat import load_average_1min, steal, steal_pct

from habitbench.protocol import Protocol, run_protocol


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--decisions", type=int, default=1000)
    ap.add_argument("--jobs", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--executor", default="local", choices=("local", "ray"))
    args = ap.parse_args()
    proto = Protocol(
        seeds=args.seeds,
        decisions=args.decisions,
        shift_decision=args.decisions // 2,
        phases=("paper",),
    )
    out: dict = {
        "protocol": {
            "phases": ["paper"],
            "seeds": args.seeds,
            "decisions": args.decisions,
            "runs": 6 * args.seeds,
        },
        "executor": args.executor,
        "cpus": os.cpu_count(),
        "wall_s": {},
    }
    out["steal_pct"] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for jobs in args.jobs:
            before = steal()
            t0 = time.perf_counter()
            result = run_protocol(
                proto, Path(tmp) / f"jobs{jobs}", n_jobs=jobs, executor=args.executor
            )
            out["wall_s"][str(jobs)] = round(time.perf_counter() - t0, 3)
            out["steal_pct"][str(jobs)] = steal_pct(before, steal())
            out.setdefault("load_average_1min", {})[str(jobs)] = load_average_1min()
            assert result.computed == 6 * args.seeds and not result.failures
    w = out["wall_s"]
    if "1" in w and "2" in w:
        out["speedup_1_to_2"] = round(w["1"] / w["2"], 3)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
