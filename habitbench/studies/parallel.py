"""Running many runs: local processes by default, a Ray cluster on request.

A job is a ``(RunSpec, run directory)`` pair. Each job goes to a worker that

1. reuses the run if its directory holds a finished one (``summary.json`` with
   ``"status": "ok"``, written last and atomically by the runner) *and* its bag reads back;
   a bag that does not read (truncated, corrupt) is named in a warning and the run redone;
2. otherwise clears the directory and runs the spec;
3. reads the bag back (:func:`habitbench.analysis.read_record`): all analysis uses bags.

A run that raises is recorded as failed, with its message, in ``failed.json`` in its
directory, and the other runs go on. Results come back in job order whatever the executor
and the order of completion, so identical seeds give identical tables.

Interrupts: on SIGINT or SIGTERM the parent stops handing out jobs, stops its workers and
raises :class:`Interrupted`. Every finished run (a directory with its summary) stays intact;
unfinished ones have no summary and are redone on the next call.
"""

from __future__ import annotations

import gc
import json
import os
import shutil
import signal
import sys
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from habitbench.errors import HabitbenchError, Interrupted
from habitbench.loop.runner import SUMMARY_NAME, Run, RunSpec, prepare_output
from habitbench.outputs import write_json_atomic

Job = tuple[RunSpec, Path]
FAILED_NAME = "failed.json"
EXECUTORS = ("local", "ray")


@dataclass
class Outcome:
    """What became of one job."""

    run_dir: str
    status: str  # "ok" or "failed"
    reused: bool = False  # finished before this call, not recomputed
    error: str = ""
    warnings: list[str] = field(default_factory=list)
    result: Any = None  # habitbench.analysis.RunResult when ok
    #: the worker's wall and CPU seconds for the job (run and read back, or reuse): what the
    #: executor had to do, against which its own wall time and overhead are measured
    wall_s: float = 0.0
    cpu_s: float = 0.0

    @property
    def ok(self) -> bool:
        return self.status == "ok"


def finished_summary(run_dir: Path) -> dict[str, Any] | None:
    """The summary of a finished, successful run in ``run_dir``, else ``None``."""
    try:
        summary = json.loads((Path(run_dir) / SUMMARY_NAME).read_text())
    except (OSError, ValueError):
        return None
    return summary if isinstance(summary, dict) and summary.get("status") == "ok" else None


def _record_failure(run_dir: Path, spec: RunSpec, error: str) -> None:
    run_dir.mkdir(parents=True, exist_ok=True)
    write_json_atomic(
        run_dir / FAILED_NAME, {"status": "failed", "error": error, "spec": spec.as_dict()}
    )


#: relative cost of a decision by controller: MB plans at every decision it makes; a
#: controller with both experts (random, the arbitration criteria) runs MB on part of them
#: and both learn always; MF alone is cheapest (measured: benchmarks/decision_speed.py)
_CONTROLLER_COST = {"mf": 1.0, "mb": 3.0, "random": 2.0}
#: a PyBullet decision costs this many reference decisions (benchmarks/sweep_scale.py)
_BACKEND_COST = {"reference": 1.0}
_OTHER_BACKEND_COST = 6.0


def run_cost(spec: RunSpec) -> float:
    """A rough relative cost of a run (for ordering only: dearest first)."""
    return (
        spec.decisions
        * _CONTROLLER_COST.get(spec.controller, 2.5)
        * _BACKEND_COST.get(spec.backend, _OTHER_BACKEND_COST)
    )


def longest_first(jobs: Sequence[Job]) -> list[int]:
    """Indices of ``jobs``, the dearest first (ties in job order), so that the last runs
    handed out are short ones and the tail does not leave a worker idle."""
    return sorted(range(len(jobs)), key=lambda i: -run_cost(jobs[i][0]))


def complete_job(spec: RunSpec, run_dir: Path | str) -> Outcome:
    """Make sure ``run_dir`` holds the finished run of ``spec`` and read its bag.

    Never raises for a failing run: the failure comes back in the outcome (and in
    ``run_dir/failed.json``).
    """
    wall0, cpu0 = time.perf_counter(), time.process_time()
    outcome = _complete(spec, Path(run_dir))
    outcome.wall_s = time.perf_counter() - wall0
    outcome.cpu_s = time.process_time() - cpu0
    return outcome


def _complete(spec: RunSpec, run_dir: Path) -> Outcome:
    from habitbench.analysis import read_record
    from habitbench.analysis.runs import ANALYSED_TOPICS, result_of
    from recording import BagError, read_written

    warnings: list[str] = []
    if finished_summary(run_dir) is not None:
        try:
            return Outcome(str(run_dir), "ok", reused=True, result=read_record(run_dir))
        except BagError as exc:
            warnings.append(f"{exc}; the run is redone")
    if run_dir.exists():
        shutil.rmtree(run_dir)
    try:
        runner = Run(spec)  # validates everything before touching the output directory
        runner.execute(prepare_output(run_dir), keep=True)
        # the result from the bytes the run wrote to its bag, decoded and checked as a
        # reader of the bag would (tests/test_parallel_order.py compares the two)
        assert runner.recorder is not None
        result = result_of(read_written(runner.recorder, ANALYSED_TOPICS))
    except Interrupted:
        raise
    except Exception as exc:  # noqa: BLE001 - any failure of one run is recorded, not fatal
        error = f"{type(exc).__name__}: {exc}"
        if not isinstance(exc, HabitbenchError | BagError):
            error += " | " + traceback.format_exc(limit=3).strip().splitlines()[-2].strip()
        _record_failure(run_dir, spec, error)
        return Outcome(str(run_dir), "failed", error=error, warnings=warnings)
    return Outcome(str(run_dir), "ok", warnings=warnings, result=result)


@contextmanager
def _signals_raise() -> Iterator[None]:
    """Turn SIGINT and SIGTERM into :class:`Interrupted` in this (the parent) process."""

    def handler(signum: int, frame: Any) -> None:
        raise Interrupted(f"interrupted by {signal.Signals(signum).name}", signum)

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


#: how often the pool's parent looks for a signal caught while it waits for runs, s
SIGNAL_POLL_S = 0.1

#: ``prctl`` option: the signal the kernel sends a process when its parent dies (Linux)
_PR_SET_PDEATHSIG = 1


def _die_with_parent(parent: int) -> None:
    """Have this process die when ``parent`` dies (``kill -9`` of the command included: no
    handler of the parent runs then, and workers would live on under PID 1). Linux's
    ``prctl(PR_SET_PDEATHSIG)`` when ``parent`` forked this process; else (another start
    method, another system, or the parent already gone) a thread that polls it."""
    if sys.platform.startswith("linux") and os.getppid() == parent:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        if os.getppid() == parent:  # else it died before the request took effect
            return
    import threading

    def watch() -> None:
        while True:
            try:
                os.kill(parent, 0)
            except ProcessLookupError:
                os._exit(1)
            except PermissionError:
                pass
            time.sleep(0.5)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def _worker_signals(parent: int | None = None) -> None:
    """Worker initializer: the parent decides what an interrupt means. A worker ignores
    SIGINT (sent to the whole process group by Ctrl-C) and dies at once on the SIGTERM the
    parent stops it with: the run it leaves has no summary and is redone next time. It dies
    with its parent (:func:`_die_with_parent`)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if parent is not None:
        _die_with_parent(parent)
    freeze_heap()


#: the cyclic collector's thresholds in habitbench's own processes (:func:`freeze_heap`):
#: a young collection every 20,000 net new containers, not Python's 700. A run keeps its few
#: containers a decision until it ends (its records, for the read back) and leaves no cycles
#: (a closed bag's writer is freed by reference counting: ``SafeWriter.close``), so the
#: default passes walked them and found little to free: in a paper protocol (163 runs, one
#: process, ``benchmarks/collector.py``) 8,182 young, 743 middle and 66 full collections,
#: 4.8-6.4 s; with these 89 young and 6 middle, 0.11-0.18 s, and the same peak memory. A
#: cycle made all the same is freed by a later pass
COLLECTOR_THRESHOLDS = (20_000, 20, 20)


def freeze_heap() -> None:
    """Leave what the process holds now (modules, numpy's and rosbags' types: a worker
    forks with its parent's) out of the garbage collector's later passes (``gc.freeze``):
    a run makes few objects that outlive it, and a full collection walked them all (about
    10 ms each, half of the collector's time over a series of runs); and collect less often
    (:data:`COLLECTOR_THRESHOLDS`). Called only in habitbench's own processes: a study's
    workers (their initializer) and the command line's (``habitbench_cli.main`` run as the
    program); a library caller's heap and collector are its own."""
    gc.freeze()
    gc.set_threshold(*COLLECTOR_THRESHOLDS)


def _progress_bar(total: int, enabled: bool, desc: str) -> Any:
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="run", file=sys.stderr, dynamic_ncols=True)


def run_many(
    jobs: Sequence[Job],
    n_jobs: int = 1,
    progress: bool = False,
    executor: str = "local",
    address: str | None = None,
    desc: str = "runs",
    on_outcome: Callable[[Outcome], None] | None = None,
) -> list[Outcome]:
    """Complete every job; outcomes in job order.

    Args:
        jobs: ``(spec, run_dir)`` pairs; run directories must be distinct.
        n_jobs: parallel workers (local processes, or Ray tasks in flight).
        progress: show a tqdm bar over runs on stderr.
        executor: ``local`` (process pool; ``n_jobs == 1`` runs in this process) or ``ray``.
        address: Ray cluster address (``None``: start a local Ray instance).
        on_outcome: called in the parent with each outcome as it arrives (any order).

    Raises:
        Interrupted: on SIGINT/SIGTERM, after stopping the workers.
    """
    if executor not in EXECUTORS:
        raise HabitbenchError(f"unknown executor {executor!r}; choose {', '.join(EXECUTORS)}")
    dirs = [str(d) for _, d in jobs]
    if len(set(dirs)) != len(dirs):
        raise HabitbenchError("two jobs share a run directory")
    outcomes: list[Outcome | None] = [None] * len(jobs)
    bar = _progress_bar(len(jobs), progress, desc)

    def done(i: int, outcome: Outcome) -> None:
        outcomes[i] = outcome
        if on_outcome is not None:
            on_outcome(outcome)
        if bar is not None:
            bar.update(1)

    try:
        with _signals_raise():
            if executor == "ray":
                _run_ray(jobs, n_jobs, address, done)
            elif n_jobs <= 1:
                for i, (spec, run_dir) in enumerate(jobs):
                    done(i, complete_job(spec, run_dir))
            else:
                _run_pool(jobs, n_jobs, done, longest_first(jobs))
    finally:
        if bar is not None:
            bar.close()
    return [o for o in outcomes if o is not None]


def _run_pool(
    jobs: Sequence[Job], n_jobs: int, done: Callable[[int, Outcome], None], order: Sequence[int]
) -> None:
    pool = ProcessPoolExecutor(
        max_workers=n_jobs, initializer=_worker_signals, initargs=(os.getpid(),)
    )
    pending: dict[Future, int] = {}
    # a signal only sets a flag, read between waits: raised from the handler, Interrupted
    # could land while this thread holds a future's lock inside wait(), and the pool's
    # manager thread, setting that future's result, would then block forever (and with it
    # the shutdown below: a Ctrl-C that never returned, seen under load)
    caught: list[int] = []
    old = {
        s: signal.signal(s, lambda signum, frame: caught.append(signum))
        for s in (signal.SIGINT, signal.SIGTERM)
    }
    try:
        pending = {pool.submit(complete_job, *jobs[i]): i for i in order}
        while pending and not caught:
            finished, _ = wait(pending, timeout=SIGNAL_POLL_S, return_when=FIRST_COMPLETED)
            for fut in finished:
                done(pending.pop(fut), fut.result())
        if caught:  # also when the last run finished with the signal
            raise Interrupted(f"interrupted by {signal.Signals(caught[0]).name}", caught[0])
    except BaseException:
        # the workers are stopped and the pool, broken, fails every pending future itself;
        # they are not cancelled here: Python 3.11's pool then raises InvalidStateError in
        # its manager thread (a traceback under the user's one-line message)
        procs = list(getattr(pool, "_processes", {}).values())
        for proc in procs:
            proc.terminate()  # a run cut short has no summary: it is redone next time
        for proc in procs:  # a worker that outlives SIGTERM (a plugin's own handler) is killed
            proc.join(5.0)
            if proc.is_alive():
                proc.kill()
        pool.shutdown(wait=True)
        raise
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
    pool.shutdown(wait=True)


def _run_ray(
    jobs: Sequence[Job], n_jobs: int, address: str | None, done: Callable[[int, Outcome], None]
) -> None:
    try:
        import ray
    except ImportError:
        raise HabitbenchError("--executor ray needs ray: pip install 'habitbench[ray]'") from None
    started = False
    if not ray.is_initialized():
        kwargs: dict[str, Any] = {
            "include_dashboard": False,
            "log_to_driver": False,
            "configure_logging": False,
        }
        if address:
            ray.init(address=address, **kwargs)
        else:
            ray.init(num_cpus=max(1, n_jobs), **kwargs)
        started = True
    remote = ray.remote(num_cpus=1, max_retries=0)(complete_job)
    index: dict[Any, int] = {}
    queue = deque(longest_first(jobs))
    try:
        while queue or index:
            while queue and len(index) < max(1, n_jobs):
                i = queue.popleft()
                spec, run_dir = jobs[i]
                index[remote.remote(spec, str(run_dir))] = i
            ready, _ = ray.wait(list(index), num_returns=1)
            for ref in ready:
                i = index.pop(ref)
                try:
                    outcome = ray.get(ref)
                except Exception as exc:  # noqa: BLE001 - a lost worker fails one run only
                    outcome = Outcome(
                        str(jobs[i][1]), "failed", error=f"ray: {type(exc).__name__}: {exc}"
                    )
                done(i, outcome)
    except BaseException:
        for ref in index:
            ray.cancel(ref, force=True)
        raise
    finally:
        if started:
            ray.shutdown()
