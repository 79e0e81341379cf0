"""Bags that do not hold a whole run are named, never analysed into plausible numbers.

Each test is a reproducer of issue 13 (a failed run, a cut bag, a filtered bag, a recorder
that connected late or fell behind, two controllers in one bag, damaged files) run through
``habitbench analyze`` as a user would, plus the reader's per-bag report.
"""

from __future__ import annotations

import json
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from habitbench.errors import RunFailed
from habitbench.loop.runner import RunSpec, run
from habitbench_cli import main
from recording import read_run
from recording import topics as T
from tasks.conveyor import BELT_SPEED_TOPIC, BLOCKS_TOPIC

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import faults  # noqa: E402

N = 300

#: the topics with one message per decision in a conveyor run: the architecture's and the task's
LATE_TOPICS = (*T.PER_DECISION, BLOCKS_TOPIC, BELT_SPEED_TOPIC)


@pytest.fixture(scope="module")
def good(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("good") / "run"
    run(RunSpec(controller="mf", decisions=N, seed=1), out)
    return out / "run.bag"


@pytest.fixture(scope="module")
def plain(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The same run in an uncompressed bag: a flipped byte lands in the messages as they are."""
    out = tmp_path_factory.mktemp("plain") / "run"
    run(RunSpec(controller="mf", decisions=N, seed=1, bag_compression="none"), out)
    return out / "run.bag"


def analyze(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    rc = main(["analyze", *map(str, args)])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def rows(text: str) -> list[str]:
    """The data rows of the printed table."""
    return [ln for ln in text.splitlines() if ln.startswith("| ") and not ln.startswith("| run ")]


def test_a_whole_run_reads_complete_with_its_report(good: Path) -> None:
    rec = read_run(good)
    assert rec.complete and rec.problems == []
    assert (rec.declared, rec.decisions, rec.gaps, rec.topics_missing) == (N, N, [], [])
    assert rec.report() == (
        f"decisions declared {N}; present {N}; gaps none; topics missing none; joined by index"
    )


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


def test_a_failed_run_is_named_and_left_out(
    good: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    (tmp_path / "failing_plugin.py").write_text(FAILING)
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(RunFailed):
        run(RunSpec(controller="failing_plugin:FailsAt40", decisions=N), tmp_path / "failed")
    bad = tmp_path / "failed" / "run.bag"
    assert read_run(bad).decisions == 40  # the bag holds what was done
    rc, out, err = analyze(capsys, good, bad)
    assert rc == 0 and len(rows(out)) == 1 and "| 1 |" in rows(out)[0]  # the good run only
    assert f"{bad}: an incomplete run holding 40 decisions: the run failed at decision 40" in err
    assert "left out" in err
    assert "Traceback" not in err


def test_a_bag_cut_short_is_named_and_left_out(
    good: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    t = int(read_run(good).decision_times_ns[119])
    cut = faults.cut_at(good, tmp_path / "cut.bag", t + 1)
    rc, out, err = analyze(capsys, good, cut)
    assert rc == 0 and len(rows(out)) == 1 and "| 1 |" in rows(out)[0]
    assert "no end record" in err and f"of {N} decisions missing" in err
    rc, out, err = analyze(capsys, cut)  # alone: nothing to analyse, one line, exit 2
    assert rc == 2 and err.count("habitbench: error: no readable bag") == 1


def test_a_reward_only_bag_is_named_and_its_unknowns_are_unknown(
    good: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    only = faults.only_topics(good, tmp_path / "r.bag", [T.REWARD])
    rc, out, err = analyze(capsys, good, only)
    assert rc == 0 and len(rows(out)) == 1
    assert f"no decision records ({T.DECISION})" in err
    rc, out, err = analyze(capsys, good, only, "--include-incomplete")
    marked = [r for r in rows(out) if "[incomplete]" in r]
    assert len(rows(out)) == 2 and len(marked) == 1, out
    cells = [c.strip() for c in marked[0].split("|")[1:-1]]
    # blocks pushed, deciding share, states, expert share: unknown, not 0
    assert cells[5:] == ["unknown"] * 4, cells
    assert "included, marked incomplete" in err


def test_a_recording_that_connected_late_names_its_gap(
    good: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    late = faults.drop_first(good, tmp_path / "late.bag", LATE_TOPICS, 21)
    rec = read_run(late)
    assert rec.gaps == [(0, 20)] and rec.decisions == N - 21 and not rec.complete
    rc, out, err = analyze(capsys, good, late)
    assert rc == 0 and len(rows(out)) == 1
    assert f"21 of {N} decisions missing (decisions 0-20)" in err


def test_a_value_topic_that_lost_messages_does_not_shift_rows(
    good: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    """The old reader joined topics by position: 10 lost expert messages shifted every later
    row (and named an expert ''). Now rows are the decision records, joined by index."""
    lossy = faults.drop_some(good, tmp_path / "lossy.bag", [T.EXPERT, T.LATENCY], range(5, 15))
    full, got = read_run(good), read_run(lossy)
    assert got.experts == full.experts and np.array_equal(got.latencies, full.latencies)
    assert got.topics_short == {T.EXPERT: N - 10, T.LATENCY: N - 10}
    rc, out_lossy, _ = analyze(capsys, lossy)
    rc2, out_full, _ = analyze(capsys, good)
    assert rc == rc2 == 0 and rows(out_lossy) == rows(out_full)


def test_two_controllers_in_one_bag_are_named_not_a_traceback(
    good: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    """A sim --record bag that two controllers drove in turn (one with roles mf, the next
    with mb,mf): the old reader crashed on the inhomogeneous cost rows."""
    from recording import BagRecorder, DecisionRecord, Messages

    bag = tmp_path / "two.bag"
    with BagRecorder(bag) as rec:
        rec.write(T.RUN_INFO, 0, Messages.string(json.dumps({"spec": {"controller": "mf"}})))
        for i in range(60):
            roles = ["mf"] if i < 30 else ["mb", "mf"]
            rec.write_decision(
                DecisionRecord(
                    decided_ns=10 * i,
                    action_ns=10 * i + 1,
                    done_ns=10 * i + 9,
                    sensed_ns=0,
                    state=np.array([i % 3], dtype=np.uint8),
                    state_dims=[("state", 1)],
                    expert="mf",
                    latency_s=1e-4,
                    expert_cost=[1e-4] * len(roles),
                    cost_label=",".join(roles),
                    action="DN",
                    perceptions=(0, 0),
                    reward=0.0,
                    index=i,
                )
            )
    r = read_run(bag)
    assert r.cost_roles == ["mf", "mb"] and np.isnan(r.expert_cost[:30, 1]).all()
    assert any(p.startswith("mixed controllers") for p in r.problems)
    rc, out, err = analyze(capsys, good, bag)
    assert rc == 0 and len(rows(out)) == 1 and "mixed controllers" in err
    assert "Traceback" not in err


def test_one_unforeseen_failure_does_not_stop_an_analysis_of_many(
    good: Path, tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    import habitbench.analysis.runs as runs

    real = runs.summarize

    def fragile(rewards, *args, **kw):  # the second bag trips over something unforeseen
        if len(rewards) == N - 21:
            raise ValueError("setting an array element with a sequence")
        return real(rewards, *args, **kw)

    monkeypatch.setattr(runs, "summarize", fragile)
    late = faults.drop_first(good, tmp_path / "late.bag", LATE_TOPICS, 21)
    rc, out, err = analyze(capsys, good, late, "--include-incomplete")
    assert rc == 0 and len(rows(out)) == 1
    assert f"{late}: could not be analysed (ValueError: setting an array" in err


@pytest.mark.parametrize("compressed", [True, False], ids=["lz4", "uncompressed"])
@pytest.mark.parametrize("kind", ["truncated", "byte flipped", "random bytes"])
def test_damaged_bags_end_in_a_named_error_or_warning_never_silent_numbers(
    good: Path, plain: Path, tmp_path: Path, kind: str, compressed: bool
) -> None:
    results = faults.damage_tries(good if compressed else plain, tmp_path, tries=25, seed=13)
    outcomes = results[kind]
    assert len(outcomes) == 25
    assert set(outcomes) <= {faults.NAMED_ERROR, faults.NAMED_WARNING, faults.SAME}, outcomes
    if kind != "byte flipped":  # a flip may hit padding; a cut or noise is always named
        assert faults.SAME not in outcomes


def test_a_flipped_byte_in_a_record_or_the_final_clock_is_named(
    plain: Path, tmp_path: Path
) -> None:
    """Bytes the analysis uses are covered by the run's digest: a changed digit in a reward
    or in the final sim time is a named warning, not a different number."""
    good = plain
    data = good.read_bytes()
    at = data.index(b'"reward":0.0', data.index(b'"i":57,'))
    flipped = faults.flip_byte(good, tmp_path / "f.bag", at + len(b'"reward":'), 0x01)  # 0 -> 1
    assert "digest" in " ".join(read_run(flipped).problems)
    end = data.rindex(b'"clock_ns": ')
    flipped = faults.flip_byte(good, tmp_path / "c.bag", end + len(b'"clock_ns": '), 0x01)
    kind, detail = faults.analysis_of(flipped)
    assert kind == faults.NAMED_WARNING and "digest" in detail
