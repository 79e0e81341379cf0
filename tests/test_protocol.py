"""The protocol: layout, resume, faults (corrupt bags, failing runs, signals), determinism."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from habitbench.analysis import read_record
from habitbench.errors import ConfigError
from habitbench.loop.runner import RunSpec
from habitbench.reports.report import write_report
from habitbench.studies.parallel import FAILED_NAME, complete_job, finished_summary, run_many
from habitbench.studies.protocol import Protocol, run_protocol

TINY_GRID = {
    "mf": {"alpha": (0.1,), "gamma": (0.9999,), "tau": (0.05, 0.5)},
    "mb": {"alpha": (0.5,), "gamma": (0.5,), "tau": (0.1,)},
}
HABITBENCH = [sys.executable, "-m", "habitbench_cli"]


def tiny(**changes) -> Protocol:
    base = dict(seeds=2, decisions=60, search_seeds=1, shift_decision=30, grid=TINY_GRID)
    return Protocol(**{**base, **changes})


def summaries(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("summary.json"))}


def test_layout_and_resume_without_recomputing(tmp_path):
    out = tmp_path / "p"
    first = run_protocol(tiny(), out)
    # 3 search points x 1 seed; paper (3 controllers + 2 controls) x 2 cases x 2 seeds;
    # best 2 x 2 x 2
    assert (first.computed, first.reused, first.failures) == (3 + 20 + 8, 0, [])
    assert (out / "runs/search/mf/alpha=0.1,gamma=0.9999,tau=0.05/seed-1000/run.bag").is_file()
    assert (out / "runs/paper/random/speed-shift/seed-001/summary.json").is_file()
    assert (out / "runs/best/mb/regular/seed-000/summary.json").is_file()
    assert first.best_params["mb"] == {"alpha": 0.5, "gamma": 0.5, "tau": 0.1}
    before = {p: p.stat().st_mtime_ns for p in out.rglob("summary.json")}
    again = run_protocol(tiny(), out)
    assert (again.computed, again.reused) == (0, 31)
    assert {p: p.stat().st_mtime_ns for p in out.rglob("summary.json")} == before
    paper = again.phases["paper"]
    assert sorted({(r.controller, r.case) for r in paper}) == [
        (c, k)
        for c in ("always-push", "mb", "mf", "random", "uniform")
        for k in ("regular", "speed-shift")
    ]


def test_a_different_protocol_in_the_same_dir_is_refused(tmp_path):
    from habitbench.errors import ConfigError

    run_protocol(tiny(phases=("paper",), seeds=1), tmp_path)
    with pytest.raises(ConfigError, match="different protocol"):
        run_protocol(tiny(phases=("paper",), seeds=1, decisions=70), tmp_path)


def test_corrupt_and_truncated_bags_are_named_and_rerun(tmp_path):
    proto = tiny(phases=("paper",), seeds=1)
    run_protocol(proto, tmp_path)
    truncated = tmp_path / "runs/paper/mf/regular/seed-000/run.bag"
    garbage = tmp_path / "runs/paper/mb/speed-shift/seed-000/run.bag"
    good = read_record(truncated.parent).summary
    truncated.write_bytes(truncated.read_bytes()[:3000])
    garbage.write_bytes(b"\x00garbage" * 100)
    result = run_protocol(proto, tmp_path)
    assert result.computed == 2 and result.reused == 8 and not result.failures  # 3 + 2 controls
    assert len(result.warnings) == 2
    assert any(str(truncated) in w for w in result.warnings)
    assert any(str(garbage) in w for w in result.warnings)
    assert read_record(truncated.parent).summary == good  # redone, same seed, same run
    report = write_report(result, tmp_path / "report.md", "cmd")
    assert str(truncated) in report.read_text()


def test_a_run_that_raises_is_recorded_and_the_others_go_on(tmp_path, monkeypatch):
    jobs = [
        (RunSpec(decisions=40, seed=0), tmp_path / "ok"),
        (RunSpec(decisions=40, seed=0, sets={"mf.alpha": "2"}), tmp_path / "bad"),
        (RunSpec(decisions=40, seed=1), tmp_path / "ok2"),
    ]
    outcomes = run_many(jobs, n_jobs=2)
    assert [o.status for o in outcomes] == ["ok", "failed", "ok"]
    assert "alpha" in outcomes[1].error
    failed = json.loads((tmp_path / "bad" / FAILED_NAME).read_text())
    assert failed["status"] == "failed" and "alpha" in failed["error"]
    assert finished_summary(tmp_path / "ok") is not None
    assert finished_summary(tmp_path / "bad") is None
    # a bad setting is refused before the protocol's first run (issue 13) ...
    with pytest.raises(ConfigError, match="alpha"):
        run_protocol(tiny(phases=("paper",), seeds=1, sets={"mb.alpha": "2"}), tmp_path / "p")
    assert not (tmp_path / "p").exists()
    # what is checked up front is what the phases run: a grid point is refused when the
    # grid is searched, not when only the paper's settings run
    bad_grid = {"mf": {"alpha": (2.0,)}}
    with pytest.raises(ConfigError, match="alpha"):
        tiny(grid=bad_grid).validate()
    tiny(grid=bad_grid, phases=("paper",)).validate()
    with pytest.raises(ConfigError, match="tau"):  # the paper's settings with the extra sets
        tiny(phases=("paper",), sets={"mf.tau": "-1"}).validate()
    # ... an expert failing at run time in a protocol: its runs are listed, the report is
    # still written (in this process: n_jobs 1)
    import habitbench.loop.runner as runner

    real = runner.Run.execute

    def execute(self, out_dir, progress=False, keep=False):
        if "mb" in self.roles:
            raise RuntimeError("MB lost its alpha")
        return real(self, out_dir, progress, keep)

    monkeypatch.setattr(runner.Run, "execute", execute)
    result = run_protocol(tiny(phases=("paper",), seeds=1), tmp_path / "p")
    assert len(result.failures) == 4  # mb and random, both cases
    assert all("alpha" in e for _, e in result.failures)
    assert len(result.phases["paper"]) == 6  # the MF runs and the 2 controls, both cases
    text = write_report(result, tmp_path / "p" / "report.md", "cmd").read_text()
    assert "## Failed runs" in text and "runs/paper/mb/regular/seed-000" in text
    assert json.loads((tmp_path / "p" / "failures.json").read_text())[0]["error"]


STUBBORN = """
import signal
from decision.base import MetaController

class IgnoresSigterm(MetaController):
    roles = {"mf": "mf"}

    def decide(self, state, consult):
        signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a plugin that will not be stopped
        return self.follow("mf", consult("mf"))
"""


def test_an_interrupted_pool_stops_even_a_worker_that_ignores_sigterm(tmp_path, monkeypatch):
    import multiprocessing

    from habitbench.errors import Interrupted

    (tmp_path / "stubborn.py").write_text(STUBBORN)
    monkeypatch.syspath_prepend(str(tmp_path))  # the forked workers import it too
    jobs = [
        (RunSpec(decisions=2000), tmp_path / "quick"),  # the long run is deciding by then
        (RunSpec(controller="stubborn:IgnoresSigterm", decisions=10**7), tmp_path / "long"),
    ]

    def interrupt(outcome):  # as the parent's SIGTERM handler does, once the quick run is in
        raise Interrupted("interrupted by SIGTERM", signal.SIGTERM)

    t0 = time.monotonic()
    with pytest.raises(Interrupted):
        run_many(jobs, n_jobs=2, on_outcome=interrupt)
    assert time.monotonic() - t0 < 60  # the long run alone would take about an hour
    assert multiprocessing.active_children() == []  # no worker left behind
    assert finished_summary(tmp_path / "quick") is not None
    assert not (tmp_path / "long" / "summary.json").exists()  # cut short: redone next time


def test_complete_job_reuses_a_finished_run(tmp_path):
    spec = RunSpec(decisions=30, seed=2)
    first = complete_job(spec, tmp_path / "r")
    mtime = (tmp_path / "r" / "summary.json").stat().st_mtime_ns
    second = complete_job(spec, tmp_path / "r")
    assert not first.reused and second.reused
    assert second.result.summary == first.result.summary
    assert (tmp_path / "r" / "summary.json").stat().st_mtime_ns == mtime


def test_ray_gives_the_same_results_as_local_processes(tmp_path):
    pytest.importorskip("ray")

    def jobs(root):
        return [
            (RunSpec(controller=c, decisions=50, seed=s), root / f"{c}{s}")
            for c in ("mf", "random")
            for s in (0, 1)
        ]

    local = run_many(jobs(tmp_path / "local"), n_jobs=2)
    ray_ = run_many(jobs(tmp_path / "ray"), n_jobs=2, executor="ray")
    assert [o.status for o in ray_] == ["ok"] * 4
    assert [o.result.summary for o in ray_] == [o.result.summary for o in local]
    assert summaries(tmp_path / "ray") == summaries(tmp_path / "local")


def _wait_for(predicate, timeout_s: float, proc: subprocess.Popen) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if proc.poll() is not None:
            raise AssertionError(f"process ended early: {proc.stderr.read()}")
        if time.monotonic() > deadline:
            proc.kill()
            raise AssertionError("condition not reached in time")
        time.sleep(0.05)


def _paper(cwd: Path, *extra: str) -> list[str]:
    return [*HABITBENCH, "paper", "--quick", "--jobs", "2", "--no-progress", "--out", "run", *extra]


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONHASHSEED": "0"}


@pytest.fixture(scope="module")
def fresh_quick(tmp_path_factory) -> Path:
    """A complete ``habitbench paper --quick`` run, the reference for the other tests."""
    cwd = tmp_path_factory.mktemp("fresh")
    subprocess.run(_paper(cwd), cwd=cwd, check=True, env=_env(), capture_output=True)
    return cwd / "run"


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_signal_mid_protocol_keeps_finished_runs_and_rerun_completes_bit_for_bit(
    tmp_path, signum, fresh_quick
):
    proc = subprocess.Popen(
        _paper(tmp_path),
        cwd=tmp_path,
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    out = tmp_path / "run"
    _wait_for(lambda: len(list(out.rglob("summary.json"))) >= 6, 120, proc)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signum, err
    assert "rerun the same command" in err
    finished = sorted(out.rglob("summary.json"))
    assert 6 <= len(finished) < 58  # stopped part-way
    for s in finished:  # every finished run is intact and readable
        assert json.loads(s.read_text())["status"] == "ok"
        assert read_record(s.parent).summary["decisions"] == 400
    mtimes = {p: p.stat().st_mtime_ns for p in finished}
    done = subprocess.run(
        _paper(tmp_path), cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    assert f"{58 - len(finished)} runs computed, {len(finished)} reused" in done.stderr
    assert {p: p.stat().st_mtime_ns for p in finished} == mtimes  # not recomputed
    # the interrupted-then-completed protocol equals an uninterrupted one, byte for byte
    assert (out / "report.md").read_bytes() == (fresh_quick / "report.md").read_bytes()
    assert summaries(out) == summaries(fresh_quick)
    for fig in sorted((fresh_quick / "figures").iterdir()):
        assert (out / "figures" / fig.name).read_bytes() == fig.read_bytes(), fig.name


def test_sigterm_in_a_single_process_protocol_is_an_interrupt_not_a_failed_run(tmp_path):
    """With --jobs 1 the runs go in the signalled process itself: wherever the signal lands
    (in a plugin's decide, too) it stops the protocol; no run is recorded as failed."""
    cmd = [*HABITBENCH, "paper", "--quick", "--jobs", "1", "--no-progress", "--out", "run"]
    proc = subprocess.Popen(
        cmd, cwd=tmp_path, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    out = tmp_path / "run"
    _wait_for(lambda: len(list(out.rglob("summary.json"))) >= 3, 120, proc)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert "rerun the same command" in err
    finished = list(out.rglob("summary.json"))
    assert 3 <= len(finished) < 58
    assert all(json.loads(s.read_text())["status"] == "ok" for s in finished)
    assert not list(out.rglob(FAILED_NAME)) and not (out / "failures.json").exists()


def test_quick_report_content(fresh_quick):
    text = (fresh_quick / "report.md").read_text()
    assert "habitbench paper --backend reference --quick --jobs 2 --out run" in text
    for n in (1, 2, 3):
        assert f"### Finding {n}: **" in text
    assert text.count("| MF regular | 3 |") == 2  # paper and best tables
    assert "## Settings that differ from the paper" in text
    assert (
        len(list((fresh_quick / "figures").glob("*.png"))) == 5
    )  # figs. 4a, 4b, 5a, 5b and the per-seed slopes (fig6)


def test_bad_protocol_options_are_one_line_errors(tmp_path):
    res = subprocess.run(
        [*HABITBENCH, "paper", "--phases", "best", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 2 and res.stderr.count("\n") == 1
    assert "phase 'best' needs phase 'search'" in res.stderr
    res = subprocess.run(
        [*HABITBENCH, "sweep", "--grid", "alpha", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 2 and "--grid expects KEY=V1,V2" in res.stderr
