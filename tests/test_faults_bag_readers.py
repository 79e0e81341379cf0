"""Every reader of a run's bag refuses what ``analyze`` refuses, with the same one line
(issue 26: "every reader of bags refusing what analyze refuses"): one check,
:func:`recording.reader.check_whole` after :func:`recording.read_run`, used by ``analyze``
(through :func:`habitbench.analysis.runs.read_record`) and by ``render``'s replay. Each bad bag
here (truncated, corrupt, random bytes, not a habitbench run, cut before its end, failed,
interrupted) goes through both; an interrupted run is named an incomplete run with the
decisions it holds."""

from __future__ import annotations

import signal
import sys
import textwrap
from pathlib import Path

import pytest

from habitbench.errors import Interrupted, RunFailed
from habitbench.loop.runner import Run, RunSpec, prepare_output, run
from habitbench_cli import main
from recording import read_run
from recording import topics as T

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import faults  # noqa: E402

N = 200


@pytest.fixture(scope="module")
def good(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("good") / "run"
    run(RunSpec(controller="mf", decisions=N, seed=1, bag_compression="none"), out)
    return out / "run.bag"


def _interrupted(out: Path, at: int) -> Path:
    """A run stopped by SIGINT after ``at`` decisions, as ``run`` stops on the signal (the
    flag its handler sets, checked once per decision)."""
    runner = Run(RunSpec(controller="mf", decisions=N, seed=2))
    decide, made = runner.agent.decide, [0]

    def counting(state):  # type: ignore[no-untyped-def]
        made[0] += 1
        if made[0] == at:
            runner._stop_signal = signal.SIGINT
        return decide(state)

    runner.agent.decide = counting  # type: ignore[method-assign]
    with pytest.raises(Interrupted):
        runner.execute(prepare_output(out))
    return out / "run.bag"


FAILING = textwrap.dedent("""
    from decision.meta.fixed import OnlyHabitual

    class FailsAt40(OnlyHabitual):
        n = 0

        def decide(self, state, consult):
            self.n += 1
            if self.n > 40:
                raise RuntimeError("lost")
            return super().decide(state, consult)
""")


def _bad_bags(good: Path, tmp: Path, monkeypatch: pytest.MonkeyPatch) -> dict[str, Path]:
    size = good.stat().st_size
    data = good.read_bytes()  # uncompressed: a decision record's reward, one digit changed
    digit = data.index(b'"reward":', data.index(b'{"i":50,')) + len(b'"reward":')
    t = int(read_run(good).decision_times_ns[119])
    (tmp / "failing_plugin.py").write_text(FAILING)
    monkeypatch.syspath_prepend(str(tmp))
    with pytest.raises(RunFailed):
        run(RunSpec(controller="failing_plugin:FailsAt40", decisions=N), tmp / "failed")
    return {
        "truncated": faults.truncate(good, tmp / "truncated.bag", size // 2),
        "corrupt": faults.flip_byte(good, tmp / "corrupt.bag", digit, 0x01),
        "random bytes": faults.random_file(tmp / "random.bag", 20_000, 7),
        "not a habitbench run": faults.only_topics(good, tmp / "clock.bag", [T.CLOCK]),
        "cut before its end": faults.cut_at(good, tmp / "cut.bag", t + 1),
        "failed": tmp / "failed" / "run.bag",
        "interrupted": _interrupted(tmp / "stopped", 120),
    }


def _analyze_refusal(bag: Path, capsys: pytest.CaptureFixture[str]) -> str:
    rc = main(["analyze", str(bag)])
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err, err
    warnings = [ln for ln in err.splitlines() if ln.startswith("habitbench: warning: ")]
    assert len(warnings) == 1, err
    line = warnings[0].removeprefix("habitbench: warning: ")
    return line.removesuffix("; left out of the statistics")


def _render_refusal(bag: Path, tmp: Path, capsys: pytest.CaptureFixture[str]) -> str:
    video = tmp / f"{bag.parent.name}-{bag.stem}.gif"
    rc = main(["render", str(bag), "--out", str(video), "--no-progress"])
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and "Traceback" not in err, err
    assert not video.exists()
    return lines[0].removeprefix("habitbench: error: ")


def test_render_refuses_every_bag_analyze_refuses_with_the_same_line(
    good: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    bags = _bad_bags(good, tmp_path, monkeypatch)
    for what, bag in bags.items():
        by_analyze = _analyze_refusal(bag, capsys)
        assert str(bag) in by_analyze, (what, by_analyze)
        assert _render_refusal(bag, tmp_path, capsys) == by_analyze, what


def test_an_interrupted_run_is_named_an_incomplete_run_with_the_decisions_it_holds(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = _interrupted(tmp_path / "stopped", 120)
    held = read_run(bag).decisions
    assert 100 <= held <= 120
    line = _analyze_refusal(bag, capsys)
    assert line.startswith(f"{bag}: an incomplete run holding {held} decisions: "), line
    assert "interrupted by SIGINT" in line
    assert _render_refusal(bag, tmp_path, capsys) == line
    rc = main(["analyze", str(bag), "--include-incomplete"])  # on request: its own row
    cap = capsys.readouterr()
    assert rc == 0 and "[incomplete]" in cap.out, cap


def test_render_still_replays_a_whole_run(
    good: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    video = tmp_path / "v.gif"
    rc = main(["render", str(good.parent), "--out", str(video), "--to", "5", "--no-progress"])
    assert rc == 0 and video.stat().st_size > 0, capsys.readouterr().err
