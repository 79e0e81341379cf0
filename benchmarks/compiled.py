#!/usr/bin/env python3
"""The one loop compiled with mypyc, against the same source interpreted, side by side.

What compiling the loop's hot modules (the same source, unchanged, built into C extension
modules by mypyc, which ships with mypy) would give the bars of "The one loop, close to its
floor". The tracked files of this checkout are copied to a temporary tree, the modules of
``--modules`` are compiled there, and then:

* the golden digests test (``tests/test_behaviour_digests.py``) runs against the compiled
  tree: every golden run's bag, summary and read must stay byte-identical;
* ``benchmarks/floor.py`` runs with this tree, then with the compiled one, ``--rounds``
  times in alternation (the floor loop itself is the same interpreted script in both).

Prints one JSON object: each round's µs per decision and multiples of both trees, the
ratios interpreted / compiled, their medians, the goldens' verdict, the host's steal and
load. Needs a C compiler and Python's headers (``apt-get install gcc python3-dev``) and mypy
(the dev extra). Nothing of this checkout is changed.

    .venv/bin/python benchmarks/compiled.py [--rounds 2] [--repeats 3] [--no-goldens]
        [--modules decision/layer.py ...] [--keep DIR]

Why not compiled by default: a compiled module ignores a method or a function wrapped from
outside (benchmarks and tests that wrap one see nothing), a user's plugin class may not
subclass a compiled one, an edited ``.py`` is shadowed by its stale build until rebuilt, and
every install needs a C toolchain. See the README, "Measured speed".
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import shutil
import statistics
import subprocess
import sys
import sysconfig
import tempfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from hoststat import load_average_1min, steal, steal_pct

HERE = Path(__file__).resolve().parents[1]

#: the modules a reference run spends its time in, but for the plugin base classes
#: (``decision/base.py``, ``tasks/base.py``), which users' plugins subclass
DEFAULT_MODULES = (
    "decision/layer.py",
    "decision/timing.py",
    "decision/faults.py",
    "decision/softmax.py",
    "decision/perception.py",
    "decision/experts/habitual.py",
    "decision/experts/flexible.py",
    "decision/meta/fixed.py",
    "tasks/conveyor.py",
    "tasks/perception.py",
    "recording/run_log.py",
    "recording/writer.py",
    "habitbench/loop/episode.py",
)


class Refused(Exception):
    """What the user must fix (one line)."""


def copy_tracked(dst: Path) -> None:
    """The checkout's tracked files (as committed or edited, not its build or venv) in ``dst``."""
    try:
        listed = subprocess.run(
            ["git", "-C", str(HERE), "ls-files", "-z"], capture_output=True, check=True
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        raise Refused(f"{HERE} is not a git checkout: its tracked files cannot be listed") from None
    for name in filter(None, listed.decode().split("\0")):
        src = HERE / name
        if src.is_file():
            target = dst / name
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, target)


def check_toolchain(modules: list[str]) -> None:
    """What compiling needs, checked before anything is copied."""
    if importlib.util.find_spec("mypyc") is None:
        raise Refused("mypyc is not installed: pip install mypy (the dev extra has it)")
    if not (shutil.which("cc") or shutil.which("gcc")):
        raise Refused("no C compiler: apt-get install gcc python3-dev")
    if not (Path(sysconfig.get_paths()["include"]) / "Python.h").is_file():
        raise Refused("Python's headers are missing: apt-get install python3-dev")
    missing = [m for m in modules if not (HERE / m).is_file()]
    if missing:
        raise Refused(f"no such module in the checkout: {', '.join(missing)}")


def compile_modules(tree: Path, modules: list[str]) -> None:
    """Build ``modules`` of ``tree`` in place with mypyc (each ``.py`` gets its ``.so``)."""
    done = subprocess.run(
        [sys.executable, "-m", "mypyc", *modules], cwd=tree, capture_output=True, text=True
    )
    if done.returncode != 0:
        lines = (done.stdout + done.stderr).strip().splitlines()
        errors = [line for line in lines if "error" in line.lower()] or lines[-1:]
        raise Refused(f"mypyc could not compile the modules: {errors[0] if errors else '?'}")


def _env(tree: Path) -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(tree)}


def goldens(tree: Path) -> dict[str, Any]:
    """The golden digests test, run against ``tree``."""
    done = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
         "tests/test_behaviour_digests.py"],
        cwd=tree,
        env=_env(tree),
        capture_output=True,
        text=True,
    )  # fmt: skip
    last = (done.stdout.strip().splitlines() or ["(no output)"])[-1]
    return {"byte_identical": done.returncode == 0, "pytest": last}


def floor(tree: Path, repeats: int) -> dict[str, Any]:
    """``benchmarks/floor.py`` of this checkout, the project imported from ``tree``."""
    done = subprocess.run(
        [sys.executable, str(HERE / "benchmarks" / "floor.py"), "--repeats", str(repeats)],
        cwd=tree,
        env=_env(tree),
        capture_output=True,
        text=True,
    )
    if done.returncode != 0:
        tail = (done.stderr.strip().splitlines() or ["?"])[-1]
        raise Refused(f"floor.py failed with the tree {tree}: {tail}")
    out = json.loads(done.stdout)
    return {
        "reproduces_project_run": out["reproduces_project_run"],
        "us_per_decision": out["us_per_decision"],
        "multiple_of_floor": out["multiple_of_floor"],
        "mb_multiple_of_its_sweeps": out["mb_multiple_of_its_sweeps"],
        "mb_multiple_paired_median": out["mb_multiple_paired"]["median"],
        "mb_sweeps_floor_us": out["mb_sweeps_floor"]["floor_us"],
    }


def _median(values: Iterable[float]) -> float:
    return round(statistics.median(values), 2)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=2, help="alternations of the two trees")
    ap.add_argument("--repeats", type=int, default=3, help="floor.py's --repeats")
    ap.add_argument("--no-goldens", action="store_true", help="skip the golden digests test")
    ap.add_argument("--modules", nargs="+", default=list(DEFAULT_MODULES), metavar="PATH")
    ap.add_argument(
        "--keep",
        type=Path,
        metavar="DIR",
        help="build the compiled tree in DIR (new or empty) and keep it, to run other "
        "benchmarks against (e.g. DIR/benchmarks/protocol_vs_tree.py)",
    )
    a = ap.parse_args()
    if a.rounds < 1 or a.repeats < 1:
        ap.error("--rounds and --repeats must be >= 1")
    before, load = steal(), load_average_1min()
    try:
        check_toolchain(a.modules)
        if a.keep is not None and a.keep.exists():
            if not a.keep.is_dir() or any(a.keep.iterdir()):
                raise Refused(f"--keep {a.keep}: not an empty directory")
        with tempfile.TemporaryDirectory(prefix="habitbench-compiled-") as tmp:
            tree = Path(tmp) if a.keep is None else a.keep.resolve()
            copy_tracked(tree)
            compile_modules(tree, a.modules)
            verdict = None if a.no_goldens else goldens(tree)
            rounds = []
            for k in range(a.rounds):
                order = [("interpreted", HERE), ("compiled", tree)]
                if k % 2:
                    order.reverse()  # the host's speed drifts: neither tree always goes first
                rounds.append({name: floor(path, a.repeats) for name, path in order})
    except Refused as exc:
        print(f"compiled.py: {exc}", file=sys.stderr)
        return 2

    def ratio(key: str) -> list[float]:
        us = [
            (r["interpreted"]["us_per_decision"], r["compiled"]["us_per_decision"]) for r in rounds
        ]
        return [round(i[key] / c[key], 3) for i, c in us]

    speedups = {key: ratio(key) for key in ("decisions", "full", "mb")}
    out = {
        "modules": a.modules,
        "goldens": verdict,
        "rounds": rounds,
        "interpreted_over_compiled": speedups,
        "median_speedup": {k: round(statistics.median(v), 3) for k, v in speedups.items()},
        "compiled_median": {
            "mf_decisions_multiple": _median(
                r["compiled"]["multiple_of_floor"]["mf_decisions"] for r in rounds
            ),
            "mf_full_multiple": _median(
                r["compiled"]["multiple_of_floor"]["mf_full"] for r in rounds
            ),
            "mb_multiple_paired": _median(
                r["compiled"]["mb_multiple_paired_median"] for r in rounds
            ),
        },
        "host": {
            "steal_pct": steal_pct(before, steal()),
            "load_1min_before": load,
            "python": sys.version.split()[0],
        },
    }
    json.dump(out, sys.stdout, indent=1)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
