"""Bag writing and reading of one run, measured side by side: direct vs fresh serialization,
full vs analysis read.

:meth:`recording.BagRecorder.write_decision` serializes a decision's small messages itself
(struct, with each multi-array layout serialized once by rosbags) instead of building a
rosbags message object per message ("fresh").
This script records the decisions of a real run, then writes them both ways into two bags
(checked byte-identical) and reads the bag back with every topic and with the analysis's
topics only. Prints JSON::

    .venv/bin/python benchmarks/bag_speed.py [--decisions 2500] [--controller mb] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag1 import Reader

from habitbench.analysis import ANALYSED_TOPICS
from habitbench.loop.runner import Run, RunSpec
from recording import BagRecorder, DecisionRecord, Messages, read_run
from recording import topics as T
from recording.messages import build


def record_decisions(spec: RunSpec) -> list[DecisionRecord]:
    """The decision records of a run of ``spec``, captured as the runner writes them."""
    records: list[DecisionRecord] = []

    class Capture(BagRecorder):
        def write_decision(self, d: DecisionRecord) -> None:
            records.append(d)
            super().write_decision(d)

    import habitbench.loop.runner as runner_module

    original = runner_module.BagRecorder
    runner_module.BagRecorder = Capture  # type: ignore[misc]
    try:
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "r"
            out.mkdir()
            Run(spec).execute(out)
    finally:
        runner_module.BagRecorder = original  # type: ignore[misc]
    return records


def write_fresh(bag: BagRecorder, d: DecisionRecord) -> None:
    """The same messages as ``write_decision``, each built and serialized afresh."""
    bag.write(
        T.STATE,
        d.decided_ns,
        Messages.uint8_array(np.ascontiguousarray(d.state, dtype=np.uint8), tuple(d.state_dims)),
    )
    bag.write(T.EXPERT, d.decided_ns, Messages.string(d.expert))
    bag.write(T.LATENCY, d.decided_ns, Messages.float64(d.latency_s))
    bag.write(
        T.EXPERT_COST,
        d.decided_ns,
        Messages.float64_array([float(c) for c in d.expert_cost], d.cost_label),
    )
    bag.write(T.ACTION, d.action_ns, Messages.string(d.action))
    bag.write(
        T.PERCEPTION,
        d.done_ns,
        Messages.uint8_array(
            np.asarray(d.perceptions, dtype=np.uint8), [("perception", len(d.perceptions))]
        ),
    )
    bag.write(T.REWARD, d.done_ns, Messages.float64(d.reward))
    for datum in d.task_data:
        bag.write(
            datum.topic,
            d.stamp_of(datum),
            build(datum.msgtype, datum.value, d.stamp_of(datum)),
            datum.msgtype,
        )
    bag.write(T.CLOCK, d.done_ns, Messages.clock(d.done_ns))


def timed(fn: Any, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def raw(path: Path) -> list[tuple[str, int, bytes]]:
    with Reader(path) as reader:
        return [(c.topic, t, bytes(m)) for c, t, m in reader.messages()]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--decisions", type=int, default=2500)
    ap.add_argument("--controller", default="mb")
    ap.add_argument("--repeat", type=int, default=3, help="best of N (default: 3)")
    args = ap.parse_args()
    records = record_decisions(RunSpec(controller=args.controller, decisions=args.decisions))
    with tempfile.TemporaryDirectory() as tmp:
        paths = {"memo": Path(tmp) / "memo.bag", "fresh": Path(tmp) / "fresh.bag"}

        def write(kind: str) -> None:
            paths[kind].unlink(missing_ok=True)
            with BagRecorder(paths[kind]) as bag:
                for d in records:
                    if kind == "memo":
                        bag.write_decision(d)
                    else:
                        write_fresh(bag, d)

        t_fresh = timed(lambda: write("fresh"), args.repeat)
        t_memo = timed(lambda: write("memo"), args.repeat)
        identical = raw(paths["memo"]) == raw(paths["fresh"])
        t_full = timed(lambda: read_run(paths["memo"]), args.repeat)
        t_part = timed(lambda: read_run(paths["memo"], topics=ANALYSED_TOPICS), args.repeat)
    n = len(records)
    print(
        json.dumps(
            {
                "controller": args.controller,
                "decisions": n,
                "messages_per_decision": 10,
                "write_s": {"fresh": round(t_fresh, 4), "direct": round(t_memo, 4)},
                "write_speedup": round(t_fresh / t_memo, 2),
                "bags_byte_identical": identical,
                "read_s": {"all_topics": round(t_full, 4), "analysis_topics": round(t_part, 4)},
                "read_speedup": round(t_full / t_part, 2),
                "write_us_per_decision": round(t_memo / n * 1e6, 1),
                "read_us_per_decision": round(t_part / n * 1e6, 1),
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
