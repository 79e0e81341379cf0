"""Every value a plugin returns is checked per decision, and every exception it raises,
``SystemExit`` included, is a plugin fault: one line, exit 1, the bag so far readable
(issue 26: "expert_share {'zzz': 1.0}", "SystemExit(0): exit 0 with no output", "a latency
of 1e12 s never ends")."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from recording import read_run

FAIL_AT = 50

PLUGINS = textwrap.dedent(f"""
    import sys
    import numpy as np
    from decision.base import Decision, MetaController
    from decision.experts.habitual import HabitualExpert

    class Counting(MetaController):
        roles = {{"mf": "mf"}}
        n = 0

        def decide(self, state, consult):
            self.n += 1
            p = consult("mf")
            if self.n > {FAIL_AT}:
                return self.fault(p)
            return self.follow("mf", p)

    class UnknownExpert(Counting):
        def fault(self, p):
            return Decision(p.action, "zzz", p.latency_s, p.probs)

    class HugeLatency(Counting):
        def fault(self, p):
            return Decision(p.action, "mf", 1e12, p.probs)

    class NaNLatency(Counting):
        def fault(self, p):
            return Decision(p.action, "mf", float("nan"), p.probs)

    class BadProbs(Counting):
        def fault(self, p):
            return Decision(p.action, "mf", p.latency_s, np.array([0.5, 0.5, 0.5]))

    class ShortProbs(Counting):
        def fault(self, p):
            return Decision(p.action, "mf", p.latency_s, np.array([1.0]))

    class NegativeProbs(Counting):
        def fault(self, p):
            return Decision(p.action, "mf", p.latency_s, np.array([-0.5, 1.5, 0.0]))

    class BoolAction(Counting):
        def fault(self, p):
            return Decision(True, "mf", p.latency_s, p.probs)

    class Exits(Counting):
        def fault(self, p):
            raise SystemExit(0)

    class SysExit(Counting):
        def fault(self, p):
            sys.exit("bye")

    class ExitsLearning(Counting):
        def fault(self, p):
            return self.follow("mf", p)

        def learn(self, *args):
            if self.n > {FAIL_AT}:
                raise SystemExit(0)

    class ExitingExpert(HabitualExpert):
        calls = 0

        def propose(self, state, n_states):
            self.calls += 1
            if self.calls > {FAIL_AT}:
                raise SystemExit(3)
            return super().propose(state, n_states)

    class HugeCostExpert(HabitualExpert):
        calls = 0

        def propose(self, state, n_states):
            self.calls += 1
            p = super().propose(state, n_states)
            if self.calls > {FAIL_AT}:
                p.modelled_s = 1e12
            return p
""")


@pytest.fixture(scope="module")
def plugin_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("values")
    (d / "value_plugins.py").write_text(PLUGINS)
    return d


def _cli(plugin_dir: Path, *args: str) -> subprocess.CompletedProcess[str]:
    path = os.pathsep.join(p for p in (str(plugin_dir), os.environ.get("PYTHONPATH")) if p)
    return subprocess.run(
        [sys.executable, "-m", "habitbench_cli", *args],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": path},
        timeout=120,  # the 1e12 s latency never ended on the old code: a deadline, not a hang
    )


CASES = [
    (["--controller", "value_plugins:UnknownExpert"], "named expert 'zzz'"),
    (["--controller", "value_plugins:HugeLatency"], "invalid latency 1000000000000.0"),
    (["--controller", "value_plugins:NaNLatency"], "invalid latency nan"),
    (["--controller", "value_plugins:BadProbs"], "invalid probabilities"),
    (["--controller", "value_plugins:ShortProbs"], "invalid probabilities"),
    (["--controller", "value_plugins:NegativeProbs"], "invalid probabilities"),
    (["--controller", "value_plugins:BoolAction"], "invalid action True"),
    (["--controller", "value_plugins:Exits"], "raised SystemExit"),
    (["--controller", "value_plugins:SysExit"], "raised SystemExit: bye"),
    (["--controller", "value_plugins:ExitsLearning"], "raised SystemExit while learning"),
    (["--controller", "mf", "--set", "roles.mf=value_plugins:ExitingExpert"], "SystemExit: 3"),
    (["--controller", "mf", "--set", "roles.mf=value_plugins:HugeCostExpert"], "invalid cost"),
]


@pytest.mark.parametrize(("args", "fault"), CASES, ids=[c[0][-1] for c in CASES])
def test_a_bad_plugin_value_or_exit_is_a_plugin_fault(
    plugin_dir: Path, tmp_path: Path, args: list[str], fault: str
) -> None:
    out = tmp_path / "run"
    proc = _cli(plugin_dir, "run", "--decisions", "200", "--no-progress", "--out", str(out), *args)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 1 and len(lines) == 1 and "Traceback" not in proc.stderr, proc
    assert "run stopped at decision" in lines[0] and fault in lines[0], lines[0]
    rec = read_run(out / "run.bag")  # what was done before the fault: closed, readable
    assert rec.decisions in (FAIL_AT, FAIL_AT + 1)  # (a learn fault: the 51st was decided)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed"


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_compare_keeps_its_table_when_a_plugin_exits(
    plugin_dir: Path, tmp_path: Path, jobs: str
) -> None:
    out = tmp_path / "cmp"
    proc = _cli(
        plugin_dir,
        "compare",
        "--controllers",
        "mf,value_plugins:Exits",
        "--seeds",
        "2",
        "--decisions",
        "100",
        "--jobs",
        jobs,
        "--no-progress",
        "--out",
        str(out),
    )
    assert proc.returncode == 1, proc
    assert "Traceback" not in proc.stderr
    assert "SystemExit" in proc.stderr  # the failure is named, not silent
    assert (out / "compare.md").exists() or any(out.glob("*.md")), list(out.iterdir())
