"""Faulty plugins stop the run with one line naming the plugin and the fault; the bag holds
every decision made before the fault and reads back."""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from recording import read_run

FAULTY = textwrap.dedent("""
    import numpy as np
    from decision.base import Decision, MetaController
    from decision.experts.habitual import HabitualExpert

    FAIL_AT = 40

    class Counting(MetaController):
        roles = {"mf": "mf"}
        n = 0

        def decide(self, state, consult):
            self.n += 1
            proposal = consult("mf")
            if self.n > FAIL_AT:
                return self.fault(proposal)
            return self.follow("mf", proposal)

    class Raising(Counting):
        def fault(self, proposal):
            raise ValueError("lost track of the belt")

    class InvalidAction(Counting):
        def fault(self, proposal):
            return Decision(7, "mf", proposal.latency_s)

    class Hanging(Counting):
        def fault(self, proposal):
            while True:
                pass

    class NaNExpert(HabitualExpert):
        calls = 0

        def propose(self, state, n_states):
            self.calls += 1
            p = super().propose(state, n_states)
            if self.calls > FAIL_AT:
                p.values = np.full(len(p.values), np.nan)
            return p
""")


@pytest.fixture(scope="module")
def plugin_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("faulty")
    (d / "faulty_plugins.py").write_text(FAULTY)
    return d


def _run(plugin_dir: Path, out: Path, *args: str) -> subprocess.CompletedProcess[str]:
    path = os.pathsep.join(p for p in (str(plugin_dir), os.environ.get("PYTHONPATH")) if p)
    env = {**os.environ, "PYTHONPATH": path}
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "habitbench_cli",
            "run",
            "--decisions",
            "200",
            "--no-progress",
            "--out",
            str(out),
            *args,
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )


@pytest.mark.parametrize(
    ("args", "names", "fault"),
    [
        (
            ["--controller", "faulty_plugins:Raising"],
            "meta-controller 'faulty_plugins:Raising'",
            "raised ValueError: lost track of the belt",
        ),
        (
            ["--controller", "faulty_plugins:InvalidAction"],
            "meta-controller 'faulty_plugins:InvalidAction'",
            "chose invalid action 7",
        ),
        (
            ["--controller", "faulty_plugins:Hanging", "--decision-timeout", "0.5"],
            "meta-controller 'faulty_plugins:Hanging'",
            "exceeded the decision timeout of 0.5 s",
        ),
        (
            ["--controller", "mf", "--set", "roles.mf=faulty_plugins:NaNExpert"],
            "expert 'mf' (faulty_plugins:NaNExpert)",
            "returned non-finite action values",
        ),
    ],
    ids=["raises", "invalid-action", "timeout", "nan-values"],
)
def test_a_faulty_plugin_stops_the_run_with_one_clear_line(
    plugin_dir: Path, tmp_path: Path, args: list[str], names: str, fault: str
) -> None:
    out = tmp_path / "run"
    proc = _run(plugin_dir, out, *args)
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("habitbench: run failed: run stopped at decision 40: ")
    assert names in lines[0] and fault in lines[0]
    assert "Traceback" not in proc.stderr
    rec = read_run(out / "run.bag")  # closed and readable
    assert rec.decisions == 40  # every decision before the fault, none after
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed" and summary["failed_at_decision"] == 40
    assert names in summary["error"]


@pytest.mark.parametrize("watched", [False, True])
def test_deadline_interrupts_a_hung_call_and_leaves_the_handler_as_it_was(watched: bool) -> None:
    import signal

    from decision.faults import Timeout, deadline, watch

    before = signal.getsignal(signal.SIGALRM)
    with contextlib.ExitStack() as stack:
        if watched:
            stack.enter_context(watch())
        with pytest.raises(Timeout), deadline(0.05):
            while True:  # a plugin that never returns
                pass
        with deadline(5.0):
            done = sum(range(1000))  # a call that returns in time is left alone
        assert done == 499500
    assert signal.getsignal(signal.SIGALRM) is before
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)  # nothing left armed


def test_a_watched_deadline_interrupts_a_blocking_sleep() -> None:
    """Under watch() one periodic timer serves every guarded call; its signal interrupts
    a plugin blocked in a system call (here a 60 s sleep), not only a busy loop."""
    import signal
    import time

    from decision.faults import Timeout, deadline, watch

    t0 = time.monotonic()
    with watch():
        with pytest.raises(Timeout), deadline(0.05):
            time.sleep(60)
        assert signal.getitimer(signal.ITIMER_REAL)[1] > 0  # the run's one timer ticks
    assert time.monotonic() - t0 < 30  # interrupted, long before the sleep's end
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)  # stopped with the watch


def test_a_watched_tick_interrupts_only_a_guarded_call_past_its_end(monkeypatch) -> None:
    """The periodic timer's handler: a tick between guarded calls, or before the call's
    end, passes; a tick after the end of the call under way interrupts it."""
    import time

    from decision import faults

    monkeypatch.setattr(faults, "_tick_s", 0.01)
    monkeypatch.setattr(faults, "_due", None)
    faults._expire(0, None)  # no call under way: nothing to interrupt
    monkeypatch.setattr(faults, "_due", time.monotonic() + 60)
    faults._expire(0, None)  # a call with time left
    monkeypatch.setattr(faults, "_due", time.monotonic() - 0.001)
    with pytest.raises(faults.Timeout):
        faults._expire(0, None)
    monkeypatch.setattr(faults, "_tick_s", 0.0)  # alone (a one-shot timer): always
    monkeypatch.setattr(faults, "_due", None)
    with pytest.raises(faults.Timeout):
        faults._expire(0, None)
