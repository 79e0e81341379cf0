"""Running many runs: local processes by default, a Ray cluster on request.

A job is a ``(RunSpec, run directory)`` pair. A directory whose ``summary.json`` says
``"status": "ok"`` is a finished run and is skipped, so an interrupted batch resumes.
Results come back in job order whatever the executor, so identical seeds give identical
tables.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from habitbench.errors import HabitbenchError
from habitbench.runner import SUMMARY_NAME, RunSpec, run

Job = tuple[RunSpec, Path]


def finished_summary(run_dir: Path) -> dict[str, Any] | None:
    """The summary of a finished, successful run in ``run_dir``, else ``None``."""
    try:
        summary = json.loads((run_dir / SUMMARY_NAME).read_text())
    except (OSError, ValueError):
        return None
    return summary if summary.get("status") == "ok" else None


def run_one(spec: RunSpec, run_dir: Path) -> dict[str, Any]:
    """Run ``spec`` in ``run_dir`` (cleared first if it holds an unfinished run)."""
    if run_dir.exists():
        shutil.rmtree(run_dir)
    try:
        return run(spec, run_dir)
    except HabitbenchError as exc:
        return {"status": "failed", "error": str(exc), "spec": spec.as_dict()}


def run_many(jobs: Sequence[Job], n_jobs: int = 1, progress: bool = False) -> list[dict]:
    """Run every unfinished job on ``n_jobs`` local processes; summaries in job order."""
    results: list[dict | None] = [finished_summary(d) for _, d in jobs]
    todo = [i for i, r in enumerate(results) if r is None]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(jobs), initial=len(jobs) - len(todo), unit="run")
    if n_jobs <= 1:
        for i in todo:
            results[i] = run_one(*jobs[i])
            if bar is not None:
                bar.update(1)
    else:
        with ProcessPoolExecutor(max_workers=n_jobs) as pool:
            futures = {pool.submit(run_one, *jobs[i]): i for i in todo}
            for fut in as_completed(futures):
                results[futures[fut]] = fut.result()
                if bar is not None:
                    bar.update(1)
    if bar is not None:
        bar.close()
    return [r for r in results if r is not None]
