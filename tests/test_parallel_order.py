"""Runs are handed out dearest first (so the last ones are short and no core idles at the
end), whatever the order of the jobs; results still come back in job order."""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pytest

import habitbench.studies.parallel as par
from habitbench.loop.runner import RunSpec


def _jobs(root: Path) -> list[par.Job]:
    specs = [
        RunSpec(controller="mf", decisions=40, seed=0),  # cost 40
        RunSpec(controller="mb", decisions=40, seed=0),  # 120
        RunSpec(controller="random", decisions=40, seed=0),  # 80
        RunSpec(controller="mf", decisions=200, seed=0),  # 200
        RunSpec(controller="keramati", decisions=40, seed=0),  # 100 (both experts)
    ]
    return [(s, root / f"j{i}") for i, s in enumerate(specs)]


def test_longest_first_orders_by_estimated_cost_ties_in_job_order(tmp_path: Path) -> None:
    jobs = _jobs(tmp_path)
    assert par.longest_first(jobs) == [3, 1, 4, 2, 0]
    same = [(RunSpec(controller="mf", decisions=10, seed=s), tmp_path / f"s{s}") for s in range(3)]
    assert par.longest_first(same) == [0, 1, 2]
    bullet = RunSpec(controller="mf", backend="bullet", decisions=40)
    assert par.run_cost(bullet) > par.run_cost(RunSpec(controller="mb", decisions=40))


def test_the_pool_is_handed_the_dearest_run_first_and_outcomes_keep_job_order(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    submitted: list[str] = []

    class Recording(ProcessPoolExecutor):
        def submit(self, fn, /, *args, **kwargs):  # type: ignore[no-untyped-def]
            submitted.append(Path(args[1]).name)
            return super().submit(fn, *args, **kwargs)

    monkeypatch.setattr(par, "ProcessPoolExecutor", Recording)
    jobs = _jobs(tmp_path)
    outcomes = par.run_many(jobs, n_jobs=2)
    assert submitted == ["j3", "j1", "j4", "j2", "j0"]
    assert [o.run_dir for o in outcomes] == [str(d) for _, d in jobs]
    assert all(o.ok for o in outcomes)
    assert [o.result.summary["decisions"] for o in outcomes] == [40, 40, 40, 200, 40]


def test_each_outcome_carries_its_workers_time_and_a_protocol_sums_them(tmp_path: Path) -> None:
    """What the executor had to do (benchmarks/protocol_speed.py's work inflation and
    efficiency): the worker's time for each job, a reused run's too."""
    from habitbench.studies.protocol import Protocol, run_protocol

    jobs = _jobs(tmp_path)[3:4] + _jobs(tmp_path)[:1]  # 200 and 40 MF decisions
    first = par.run_many(jobs, n_jobs=2)
    assert all(o.ok and o.wall_s > 0 and o.cpu_s > 0 for o in first)
    assert first[0].cpu_s > first[1].cpu_s  # five times the decisions
    again = par.run_many(jobs, n_jobs=1)
    assert all(o.reused and 0 < o.wall_s for o in again)
    proto = Protocol(seeds=1, decisions=30, shift_decision=15, phases=("paper",))
    result = run_protocol(proto, tmp_path / "p", n_jobs=1)
    assert result.computed == 10  # 3 controllers and 2 negative controls, 2 cases
    outcomes = par.run_many(proto.eval_jobs(tmp_path / "p", "paper", ("mf",), {}), n_jobs=1)
    assert result.work_wall_s > 0
    assert result.work_cpu_s > sum(o.cpu_s for o in outcomes) > 0  # 10 runs vs 2 re-read
