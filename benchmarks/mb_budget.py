"""How well ``mb.budget_s`` holds under ``--time-model measured`` (process time).

    python benchmarks/mb_budget.py [--decisions N] [--budgets 1e-7,1e-4,1e-3,1e-2]

Runs MB alone under the measured clock for each budget and prints JSON: per budget, the mean
number of sweeps per decision is not recorded in bags, so it reports what the bag holds: MB's
charged time per decision (its whole call: fixed work and sweeps), its median, p99 and max
as a multiple of the budget, and the share of decisions over the budget. Machine load makes
these numbers vary; they are not asserted by any test.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--decisions", type=int, default=1000)
    ap.add_argument("--budgets", default="1e-7,1e-4,1e-3,1e-2")
    args = ap.parse_args(argv)
    from habitbench.loop.runner import RunSpec, run
    from recording import read_run

    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for text in args.budgets.split(","):
            budget = float(text)
            spec = RunSpec(
                controller="mb",
                decisions=args.decisions,
                time_model="measured",
                sets={"mb.budget_s": text},
            )
            run(spec, Path(tmp) / text)
            rec = read_run(Path(tmp) / text / "run.bag")
            cost = rec.expert_cost[:, rec.cost_roles.index("mb")] / budget
            out[text] = {
                "median_x_budget": float(np.median(cost)),
                "p99_x_budget": float(np.percentile(cost, 99)),
                "max_x_budget": float(cost.max()),
                "share_over_budget": float((cost > 1).mean()),
            }
    json.dump(
        {"command": "python benchmarks/mb_budget.py " + " ".join(argv or sys.argv[1:]), **out},
        sys.stdout,
        indent=2,
    )
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
