"""A fresh run's result comes from the bytes it wrote (``read_written``), not from reading
its bag back; it must be exactly what a reader of the bag gets, field by field."""

from __future__ import annotations

import dataclasses
import gc
import json
import math
from pathlib import Path

import numpy as np
import pytest

import habitbench.studies.parallel as par
from habitbench.analysis import read_record
from habitbench.analysis.runs import ANALYSED_TOPICS, result_of
from habitbench.loop.runner import Run, RunSpec, prepare_output
from recording import RECORD_TOPICS, BagRecorder, read_run, read_written, reader


def _differences(a: object, b: object) -> list[str]:
    out = []
    for f in dataclasses.fields(a):  # type: ignore[arg-type]
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, dict) and f.name == "columns":  # the task's: arrays by name
            same = x.keys() == y.keys() and all(_same_array(x[k], y[k]) for k in x)
        elif isinstance(x, np.ndarray):
            same = _same_array(x, y)
        else:
            same = x == y
        if not same:
            out.append(f.name)
    return out


def _same_array(x: np.ndarray, y: np.ndarray) -> bool:
    return x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x, y, True)


@pytest.mark.parametrize(
    ("controller", "record", "case", "topics"),
    [
        ("mf", "full", "regular", None),
        ("mf", "full", "regular", RECORD_TOPICS),
        ("mb", "decisions", "speed-shift", ANALYSED_TOPICS),
        ("keramati", "full", "speed-shift", ANALYSED_TOPICS),
    ],
)
def test_the_written_run_reads_as_its_bag_does(
    tmp_path: Path, controller: str, record: str, case: str, topics: tuple[str, ...] | None
) -> None:
    spec = RunSpec(
        controller=controller,
        record=record,
        case=case,
        decisions=120,
        sets={"task.shift_decision": "60"} if case == "speed-shift" else {},
    )
    runner = Run(spec)
    runner.execute(prepare_output(tmp_path / "run"), keep=True)
    assert runner.recorder is not None
    written = read_written(runner.recorder, topics)
    from_bag = read_run(tmp_path / "run" / "run.bag", topics)
    assert written.decisions == 120 and written.complete
    assert _differences(written, from_bag) == []
    fresh, read = (
        result_of(read_written(runner.recorder, ANALYSED_TOPICS)),
        read_record(tmp_path / "run"),
    )
    assert fresh.path == read.path and fresh.spec == read.spec
    assert fresh.summary.keys() == read.summary.keys()
    for key, value in fresh.summary.items():  # NaN where the bag cannot tell: equal too
        other = read.summary[key]
        assert value == other or (value != value and other != other), key
    assert np.array_equal(fresh.cumulative, read.cumulative)
    assert np.array_equal(fresh.slopes, read.slopes)


def test_a_recorder_that_kept_nothing_says_so(tmp_path: Path) -> None:
    with BagRecorder(tmp_path / "x.bag") as bag:
        pass
    with pytest.raises(ValueError, match="keep=True"):
        read_written(bag)


def test_a_fresh_outcome_is_what_a_resumed_one_reads_from_the_bag(tmp_path: Path) -> None:
    jobs = [(RunSpec(controller=c, decisions=80, seed=1), tmp_path / c) for c in ("mf", "random")]
    fresh = par.run_many(jobs, n_jobs=1)
    again = par.run_many(jobs, n_jobs=1)
    assert [o.reused for o in fresh] == [False, False]
    assert [o.reused for o in again] == [True, True]
    for a, b in zip(fresh, again, strict=True):
        assert a.result is not None and b.result is not None
        assert a.result.summary == b.result.summary
        assert np.array_equal(a.result.cumulative, b.result.cumulative)


def _text(i: int, reward: float = 0.5, **extra: object) -> str:
    return json.dumps({"i": i, "reward": reward, **extra})


def test_decision_records_are_joined_by_index_in_any_order() -> None:
    """A bag's records joined by index (a live bag holds them in the order received): the
    first of a repeated index kept, a repeat with other contents counted, a malformed one
    (not JSON, no reward, a negative index) counted and left out; NaN read by ``json``."""
    items = [
        (10, _text(0)),
        (11, _text(2)),
        (12, "not json"),
        (13, _text(1)),
        (14, _text(2)),  # the same again: not counted
        (15, _text(1, reward=9.0)),  # other contents: counted
        (16, _text(-1)),
        (17, '{"i": 3}'),
        (18, '{"i": 4, "reward": NaN}'),  # orjson refuses it, json reads it
    ]
    order, recs, stamps, texts, bad, twice = reader._joined_by_index(items)
    assert order == [0, 1, 2, 4] and stamps == [10, 13, 11, 18] and (bad, twice) == (3, 1)
    assert [r["reward"] for r in recs[:3]] == [0.5, 0.5, 0.5] and math.isnan(recs[3]["reward"])
    assert texts == [items[0][1], items[3][1], items[1][1], items[8][1]]
    assert reader._in_index_order(items) is None  # 2 before 1: the join by index decides


def test_records_in_index_order_are_joined_as_the_join_by_index_joins_them() -> None:
    """The runner's order (ascending, each once) is kept as read: the very join of the
    general path, malformed records counted alike; a repeat or a step back leaves it."""
    items = [(10 + i, _text(i)) for i in range(5)]
    items[2:2] = [(99, "{"), (98, _text(-3)), (97, '{"i": "x", "reward": 1}')]
    items.append((20, _text(7, reward=float("nan"))))
    fast = reader._in_index_order(items)
    assert fast is not None and fast[4] == 3
    slow = reader._joined_by_index(items)
    assert fast[0] == slow[0] and fast[2:] == slow[2:]
    assert len(fast[1]) == len(slow[1]) == 6
    assert all(a is not b and a.keys() == b.keys() for a, b in zip(fast[1], slow[1], strict=True))
    assert reader._in_index_order([*items, (30, _text(7))]) is None  # a repeat
    assert reader._in_index_order([*items, (30, _text(6))]) is None  # a step back


def test_reading_leaves_the_garbage_collector_as_it_found_it(tmp_path: Path) -> None:
    """A read pauses the collector (``reader._collector_paused``); a read that fails on a
    damaged bag must restart it too, and a caller that had it off finds it off."""
    runner = Run(RunSpec(controller="mf", decisions=40))
    runner.execute(prepare_output(tmp_path / "run"), keep=True)
    bag = tmp_path / "run" / "run.bag"
    damaged = tmp_path / "damaged.bag"
    damaged.write_bytes(bag.read_bytes()[: bag.stat().st_size // 2])
    assert runner.recorder is not None and gc.isenabled()
    seen: list[bool] = []
    assert read_run(bag).decisions == 40 and gc.isenabled()
    assert read_written(runner.recorder).decisions == 40 and gc.isenabled()
    with pytest.raises(reader.BagError, match="damaged.bag"):
        read_run(damaged)
    seen.append(gc.isenabled())
    gc.disable()
    try:
        read_run(bag)
        read_written(runner.recorder)
        seen.append(gc.isenabled())
    finally:
        gc.enable()
    assert seen == [True, False]
