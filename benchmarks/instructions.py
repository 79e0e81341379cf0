"""Instructions per decision of a run, counted by valgrind's callgrind: a cost that the
host's speed from minute to minute does not change.

Wall and CPU times on a shared VM vary by 20-40 % from one minute to the next, more than many
changes save. The instructions a run executes vary by a fraction of a per cent. For each
tree and controller this counts a paper-protocol run of ``--decisions`` decisions and one of
10; their difference over the decisions between is the cost of a decision (start-up,
imports and bytecode compilation cancel out). Needs valgrind (``apt-get install
valgrind``); ~100 s per 2,500-decision run under callgrind, two at a time. Prints JSON::

    .venv/bin/python benchmarks/instructions.py [--baseline TREE] [--controllers mf mb random]
        [--record decisions|full]
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

HERE = Path(__file__).resolve().parent
SHORT = 10  # decisions of the run whose count is subtracted

#: one run of the paper phase's settings, as the protocol's workers run it
RUN = """
import sys, tempfile
from pathlib import Path
from habitbench.studies.parallel import complete_job
from habitbench.studies.protocol import PAPER_PARAMS, Protocol
controller, n, record = sys.argv[1], int(sys.argv[2]), sys.argv[3]
proto = Protocol(seeds=1, decisions=n, shift_decision=n // 2, phases=("paper",), record=record)
root = Path(tempfile.mkdtemp())
spec, run_dir = proto.eval_jobs(root, "paper", (controller,), PAPER_PARAMS)[0]
assert complete_job(spec, run_dir).ok
"""


def run_in(
    tree: Path, controller: str, decisions: int, record: str, tmp: Path, prefix: list[str]
) -> subprocess.CompletedProcess[str]:
    """One run of ``controller`` in ``tree`` (its bag at ``record``), started under
    ``prefix`` (e.g. valgrind's command line); a failed run stops the script in one line."""
    proc = subprocess.run(
        [*prefix, sys.executable, "-c", RUN, controller, str(decisions), record],
        capture_output=True,
        text=True,
        # one BLAS thread: the decision timeout's SIGALRM ticks are sent to the process, and
        # valgrind queued one for an idle OpenBLAS thread and delivered it at the exit, after
        # the handler was gone ("Process terminating with default action of signal 14" in
        # blas_thread_server: most counted full-level runs of 2026-12-25 failed so)
        env={
            "PYTHONPATH": str(tree),
            "PATH": "/usr/bin:/bin",
            "HOME": str(tmp),
            "OPENBLAS_NUM_THREADS": "1",
        },
        cwd=tmp,
    )
    if proc.returncode != 0:
        raise SystemExit(f"instructions.py: run failed in {tree}: {proc.stderr.strip()[-400:]}")
    return proc


def count(tree: Path, controller: str, decisions: int, record: str, tmp: Path) -> int:
    """Instructions (callgrind's Ir) of one run of ``controller`` in ``tree``, its bag
    recorded at ``record``."""
    out = tmp / f"cg-{abs(hash((str(tree), controller, decisions, record)))}.out"
    valgrind = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}"]
    proc = run_in(tree, controller, decisions, record, tmp, valgrind)
    found = re.search(r"Collected : (\d+)", proc.stderr)
    if found is None:
        raise SystemExit(f"instructions.py: no count from valgrind in {tree}")
    return int(found.group(1))


def warm_up(tree: Path, controller: str, record: str, tmp: Path) -> None:
    """A short run of ``tree`` outside valgrind, so that no counted run compiles bytecode:
    a tree's first run after a change writes its ``.pyc`` files, which the run counted beside
    it then reads (seen: 270 M instructions in one of the two runs, 1.56x where 1.05x was
    the figure)."""
    run_in(tree, controller, SHORT, record, tmp, [])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", type=Path, help="another source tree, counted alike")
    ap.add_argument("--controllers", nargs="+", default=["mf", "mb", "random"])
    ap.add_argument("--decisions", type=int, default=2500)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument(
        "--record",
        choices=("decisions", "full"),
        default="decisions",
        help="the bags' recording level (the protocol's own is decisions)",
    )
    args = ap.parse_args()
    if shutil.which("valgrind") is None:
        raise SystemExit("instructions.py: needs valgrind (apt-get install valgrind)")
    if args.decisions <= SHORT:
        ap.error(f"--decisions must exceed {SHORT}")
    trees = {"this": HERE.parent}
    if args.baseline is not None:
        trees["baseline"] = args.baseline.resolve()
    tasks = [
        (name, c, n) for name in trees for c in args.controllers for n in (args.decisions, SHORT)
    ]
    with tempfile.TemporaryDirectory() as tmp, ThreadPoolExecutor(args.jobs) as pool:
        for tree in trees.values():
            warm_up(tree, args.controllers[0], args.record, Path(tmp))
        counts = dict(
            zip(
                tasks,
                pool.map(lambda t: count(trees[t[0]], t[1], t[2], args.record, Path(tmp)), tasks),
                strict=True,
            )
        )
    per_decision = {
        name: {
            c: round(
                (counts[(name, c, args.decisions)] - counts[(name, c, SHORT)])
                / (args.decisions - SHORT)
            )
            for c in args.controllers
        }
        for name in trees
    }
    out: dict = {
        "decisions": args.decisions,
        "record": args.record,
        "trees": {k: str(v) for k, v in trees.items()},
        "instructions_per_decision": per_decision,
        "instructions_per_run": {f"{k[0]}/{k[1]}/{k[2]}": v for k, v in counts.items()},
    }
    if "baseline" in trees:
        out["baseline_over_this"] = {
            c: round(per_decision["baseline"][c] / per_decision["this"][c], 3)
            for c in args.controllers
        }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
