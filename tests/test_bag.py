"""ROS 1 bags: what the recorder writes is what a fresh serialization gives, and partial
reads equal full ones."""

from __future__ import annotations

import gc
import json
import weakref
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag1 import Reader
from rosbags.serde import SerdeError

import recording.writer as bag_module
from recording import BagRecorder, DecisionRecord, Messages, deserialize, read_run, serialize
from recording import topics as T
from tasks.base import TopicDatum
from tasks.conveyor import BELT_ESTIMATE_TOPIC, BELT_SPEED_TOPIC, BLOCKS_TOPIC
from tasks.registry import get_task


def _decision(i: int, expert: str, reward: float, state: list[int]) -> DecisionRecord:
    return DecisionRecord(
        decided_ns=10 * i,
        action_ns=10 * i + 3,
        done_ns=10 * i + 9,
        sensed_ns=0,
        state=np.array(state, dtype=np.uint8),
        state_dims=[("state", len(state))],
        expert=expert,
        latency_s=1e-4 * (i % 2),
        expert_cost=[1e-4 * (i % 2), -1.0],
        cost_label="mf,mb",
        action=("DN", "LC", "PA")[i % 3],
        perceptions=(i % 2, 0),
        reward=reward,
        task_data=(
            TopicDatum(
                BLOCKS_TOPIC, "std_msgs/msg/UInt32MultiArray", ((i // 2, i // 3), "pushed,missed")
            ),
            TopicDatum(BELT_SPEED_TOPIC, "std_msgs/msg/Float64", 8.0 + (i > 3)),
            TopicDatum(
                BELT_ESTIMATE_TOPIC,
                "std_msgs/msg/Float64MultiArray",
                ((8.0, 0.5 ** (i // 4)), "speed,variance"),
            ),
        ),
        index=i,
    )


def _expected(d: DecisionRecord) -> list[tuple[str, int, bytes]]:
    """The decision's messages, each built and serialized afresh."""
    record = {
        "i": d.index,
        "episode": 0,
        "t0": d.decided_ns,
        "t1": d.done_ns,
        "reward": d.reward,
        "action": d.action,
        "expert": d.expert,
        "latency": d.latency_s,
        "cost": list(d.expert_cost),
        "roles": d.cost_label,
        "state": [int(x) for x in d.state],
        "perception": list(d.perceptions),
        "task": {
            BLOCKS_TOPIC: list(d.task_data[0].value[0]),
            BELT_SPEED_TOPIC: d.task_data[1].value,
            BELT_ESTIMATE_TOPIC: list(d.task_data[2].value[0]),
        },
    }
    msgs = [
        (T.DECISION, d.decided_ns, Messages.string(json.dumps(record, separators=(",", ":")))),
        (T.STATE, d.decided_ns, Messages.uint8_array(d.state, d.state_dims)),
        (T.EXPERT, d.decided_ns, Messages.string(d.expert)),
        (T.LATENCY, d.decided_ns, Messages.float64(d.latency_s)),
        (T.EXPERT_COST, d.decided_ns, Messages.float64_array(d.expert_cost, d.cost_label)),
        (T.ACTION, d.action_ns, Messages.string(d.action)),
        (
            T.PERCEPTION,
            d.done_ns,
            Messages.uint8_array(np.array(d.perceptions, np.uint8), [("perception", 2)]),
        ),
        (T.REWARD, d.done_ns, Messages.float64(d.reward)),
        (BLOCKS_TOPIC, d.done_ns, Messages.uint32_array(*d.task_data[0].value)),
        (BELT_SPEED_TOPIC, d.done_ns, Messages.float64(d.task_data[1].value)),
        (BELT_ESTIMATE_TOPIC, d.done_ns, Messages.float64_array(*d.task_data[2].value)),
        (T.CLOCK, d.done_ns, Messages.clock(d.done_ns)),
    ]
    types = {**T.TYPES, **get_task("conveyor").topics}
    return [(topic, t, serialize(m, types[topic])) for topic, t, m in msgs]


def test_decisions_serialized_directly_are_the_messages_rosbags_serializes(
    tmp_path: Path,
) -> None:
    decisions = [
        _decision(i, ("mf", "mb")[i % 2], (0.0, 0.97, -0.03)[i % 3], [i % 2, (i // 2) % 3])
        for i in range(12)
    ]
    with BagRecorder(tmp_path / "a.bag") as bag:
        for d in decisions:
            bag.write_decision(d)
    with Reader(tmp_path / "a.bag") as reader:
        got = sorted((c.topic, t, bytes(raw)) for c, t, raw in reader.messages())
    want = sorted(m for d in decisions for m in _expected(d))
    assert got == want


def test_a_decision_record_is_compact_json_of_its_values_that_reads_back_exactly(
    tmp_path: Path,
) -> None:
    """The record is written with orjson: the text ``json.dumps`` gives with tight separators
    but for a float's exponent (``4e-6`` for ``4e-06``), and the same values read back, by
    ``json`` and by the reader."""
    d = replace(
        _decision(5, "mb", -0.03, [0, 2, 1]),
        decided_ns=257_516_524_745,
        done_ns=257_621_238_358,
        latency_s=4e-06,
        expert_cost=[4e-06, -1.0],
    )
    text = bag_module.decision_record_bytes(d)
    want = {
        "i": 5,
        "episode": 0,
        "t0": 257_516_524_745,
        "t1": 257_621_238_358,
        "reward": -0.03,
        "action": "PA",
        "expert": "mb",
        "latency": 4e-06,
        "cost": [4e-06, -1.0],
        "roles": "mf,mb",
        "state": [0, 2, 1],
        "perception": [1, 0],
        "task": {BLOCKS_TOPIC: [2, 1], BELT_SPEED_TOPIC: 9.0, BELT_ESTIMATE_TOPIC: [8.0, 0.5]},
    }
    assert json.loads(text) == want
    assert text == json.dumps(want, separators=(",", ":")).replace("e-06", "e-6").encode()
    with BagRecorder(tmp_path / "a.bag") as bag:
        bag.write_decision(d)
    rec = read_run(tmp_path / "a.bag")
    assert rec.texts == [text.decode()]
    assert rec.latencies.tolist() == [4e-06] and rec.rewards.tolist() == [-0.03]
    assert rec.expert_cost.tolist() == [[4e-06, -1.0]]


def test_a_partial_read_equals_the_full_read_on_what_it_reads(tmp_path: Path) -> None:
    with BagRecorder(tmp_path / "a.bag") as bag:
        bag.write(T.RUN_INFO, 0, Messages.string("{}"))
        for i in range(9):
            bag.write_decision(_decision(i, "mf", 0.97 * (i % 2), [i % 4]))
    full = read_run(tmp_path / "a.bag")  # its task unnamed: every task's columns
    part = read_run(tmp_path / "a.bag", topics=(T.EXPERT, BLOCKS_TOPIC))
    speed = full.columns["belt_speed"]
    assert full.actions == ["DN", "LC", "PA"] * 3 and speed.tolist()[3:5] == [8, 9]
    np.testing.assert_array_equal(part.rewards, full.rewards)
    np.testing.assert_array_equal(part.columns["blocks"], full.columns["blocks"])
    np.testing.assert_array_equal(part.clock_ns, full.clock_ns)
    assert part.experts == full.experts == ["mf"] * 9
    assert part.actions == [] and part.columns["belt_speed"].size == 0
    assert part.expert_cost.size == 0
    # state and perception are per-decision topics, not "extra"; the belt estimate is
    assert part.extra_topics == full.extra_topics == {BELT_ESTIMATE_TOPIC: 9}
    with pytest.raises(ValueError, match="/habitbench/perception"):
        read_run(tmp_path / "a.bag", topics=(T.PERCEPTION,))
    # the states are read when asked for: one per decision, as their bytes
    states = read_run(tmp_path / "a.bag", topics=(T.STATE,)).states
    assert len(states) == 9 and full.states == []


def test_the_readers_own_decoders_give_what_rosbags_gives() -> None:
    """Clocks and strings (unique per message, so not memoized) are decoded by the reader
    itself, to the one value a run record reads of them: the time in nanoseconds and the
    text of what rosbags' deserialization gives."""
    from recording.reader import _DECODERS

    clocks = [3_000_000_007, 0, 2_147_483_647 * 1_000_000_000 + 999_999_999]
    for t_ns in clocks:
        raw = serialize(Messages.clock(t_ns), "rosgraph_msgs/msg/Clock")
        msg = deserialize(raw, "rosgraph_msgs/msg/Clock")
        assert _DECODERS["rosgraph_msgs/msg/Clock"](raw) == t_ns
        assert msg.clock.sec * 1_000_000_000 + msg.clock.nanosec == t_ns
    for text in ['{"i": 7, "action": "PA", "é": 1}', ""]:
        raw = serialize(Messages.string(text), "std_msgs/msg/String")
        assert _DECODERS["std_msgs/msg/String"](raw) == deserialize(raw, "std_msgs/msg/String").data
        assert _DECODERS["std_msgs/msg/String"](raw) == text
    with pytest.raises(SerdeError):  # a truncated string is refused, as rosbags refuses it
        _DECODERS["std_msgs/msg/String"](
            serialize(Messages.string("abc"), "std_msgs/msg/String")[:-1]
        )


SCORE_PLUGIN = """
from tasks.base import Column, ObservationSpec, TaskPlugin


class ScoreTask(TaskPlugin):
    name = "score"
    Config = dict
    cases = {}
    topics = {"/habitbench/score": "std_msgs/msg/Float64"}
    columns = (Column("score", "/habitbench/score"),)

    def make_reference(self, config, seed):
        raise NotImplementedError

    def make_perception(self, task):
        raise NotImplementedError

    def observation(self, config):
        return ObservationSpec((1,))
"""


def test_a_runs_task_columns_are_those_its_task_declares(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The reader names no task's data: a task from outside the project declares a column
    and the record has it; a conveyor run's columns are the conveyor's."""
    (tmp_path / "score_task.py").write_text(SCORE_PLUGIN)
    monkeypatch.syspath_prepend(str(tmp_path))
    for task in ("score_task:ScoreTask", "conveyor"):
        with BagRecorder(tmp_path / f"{task[:5]}.bag") as bag:
            bag.write(T.RUN_INFO, 0, Messages.string(json.dumps({"spec": {"task": task}})))
            for i in range(4):
                d = _decision(i, "mf", 1.0, [i])
                score = TopicDatum("/habitbench/score", "std_msgs/msg/Float64", 0.5 * i)
                bag.write_decision(replace(d, task_data=(*d.task_data, score)))
    scored = read_run(tmp_path / "score.bag")
    assert list(scored.columns) == ["score"] and scored.columns["score"].tolist() == [
        0,
        0.5,
        1,
        1.5,
    ]
    # the conveyor's data are recorded in that run too, but are not its task's columns
    assert scored.extra_topics[BLOCKS_TOPIC] == 4
    conveyor = read_run(tmp_path / "conve.bag")
    assert list(conveyor.columns) == ["blocks", "belt_speed"] and conveyor.unknown == set()
    assert conveyor.columns["blocks"].tolist() == [[0, 0], [0, 0], [1, 0], [1, 1]]


def test_the_run_log_keeps_one_digest_with_or_without_a_bag(tmp_path: Path) -> None:
    """A live sim publishes its status from the same books it writes to its bag: the digest
    it publishes (no bag) is the one in the bag's end record, which the reader checks."""
    from recording.run_log import RunLog

    info = {"spec": {"decisions": 3}}
    with BagRecorder(tmp_path / "a.bag") as bag:
        logs = RunLog(lambda: info, bag), RunLog(lambda: info)
        for log in logs:
            log.begin()
            texts = [log.decision(_decision(i, "mb", 0.25 * i, [i])) for i in range(3)]
        logs[0].end(29, status="ok", decisions_done=3)
    rec = read_run(tmp_path / "a.bag")
    assert rec.complete and rec.texts == [t.decode() for t in texts]
    assert logs[1].status(29, status="ok", decisions_done=3) == json.loads(
        _end_record(tmp_path / "a.bag")
    )
    assert logs[1].rewards == rec.rewards.tolist() == [0, 0.25, 0.5]
    assert logs[1].experts == ["mb"] * 3 and logs[1].latencies == rec.latencies.tolist()


def test_records_handed_over_in_batches_make_the_same_bag(tmp_path: Path) -> None:
    """The runner hands its records over to be recorded a batch at a time (``RunLog.add``);
    the bag must be byte for byte the one recorded one decision at a time, with a record made
    at once (``decision``) and a batch cut short by the end in between, and the series and
    the count the same at every point."""
    from recording.run_log import RECORD_BATCH, RunLog

    n = 2 * RECORD_BATCH + 7
    records = [_decision(i, "mf" if i % 3 else "mb", 0.5 * (i % 4), [i % 2, 1]) for i in range(n)]
    logs = []
    for name, batched in (("one.bag", False), ("batched.bag", True)):
        with BagRecorder(tmp_path / name, level="full") as bag:
            log = RunLog(lambda: {"spec": {"decisions": n}}, bag)
            log.begin()
            for i, record in enumerate(records):
                if batched and i != RECORD_BATCH + 3:
                    log.add(record)
                else:
                    log.decision(record)
                assert log.decisions == i + 1
            log.end(10 * n, status="ok", decisions_done=n)
        logs.append(log)
    assert (tmp_path / "one.bag").read_bytes() == (tmp_path / "batched.bag").read_bytes()
    assert logs[0].rewards == logs[1].rewards and logs[0].experts == logs[1].experts
    assert len(logs[1].rewards) == n and read_run(tmp_path / "batched.bag").complete


def _end_record(bag: Path) -> str:
    with Reader(bag) as reader:
        *_, (conn, _, raw) = reader.messages(
            [c for c in reader.connections if c.topic == T.RUN_INFO]
        )
        return str(deserialize(raw, conn.msgtype).data)


@pytest.mark.parametrize("batched", [False, True])
def test_the_writers_message_records_are_rosbags_own_bytes(tmp_path: Path, batched: bool) -> None:
    """The bag writer builds a message record's header once per connection (fast path), and
    writes a decision's messages in one ``write_many`` (``batched``); the file must be byte
    for byte what rosbags' own ``Writer.write`` gives for the same messages: several topics,
    a connection added mid-run (its record inside a chunk), times across seconds, chunks
    split by size, batches of 1 to 13 that cross a chunk's end."""
    from rosbags.rosbag1 import Writer

    from recording.messages import _STORE

    topics = [
        (T.CLOCK, T.TYPES[T.CLOCK]),
        (T.REWARD, T.TYPES[T.REWARD]),
        ("/x", "std_msgs/msg/String"),
        ("/late", "std_msgs/msg/String"),
    ]
    rng = np.random.default_rng(3)
    messages = [
        (i % 3 if i < 200 else i % 4, int(t), bytes(rng.integers(0, 256, int(n), dtype=np.uint8)))
        for i, (t, n) in enumerate(
            zip(np.cumsum(rng.integers(1, 3 * 10**8, 400)), rng.integers(0, 9000, 400), strict=True)
        )
    ]
    sizes = rng.integers(1, 14, 400)

    def groups(part: list) -> list[list]:
        """``part`` in consecutive groups of 1 to 13 messages (a decision's)."""
        cuts = np.cumsum(sizes)
        return [part[a:b] for a, b in zip([0, *cuts], cuts, strict=False) if a < len(part)]

    def write(writer: Writer, many: bool) -> bytes:
        writer.chunk_threshold = 1 << 16
        with writer:
            conns = [writer.add_connection(t, m, typestore=_STORE) for t, m in topics[:3]]
            for k, part in enumerate((messages[:200], messages[200:])):
                if k == 1:  # a topic first used mid-run
                    conns.append(writer.add_connection(*topics[3], typestore=_STORE))
                for group in groups(part):
                    if many:
                        writer.write_many([(conns[c], t, data) for c, t, data in group])
                    else:
                        for c, t, data in group:
                            writer.write(conns[c], t, data)
        return writer.path.read_bytes()

    ours = write(bag_module.bag_writer(tmp_path / "ours.bag", "none"), batched)
    theirs = write(Writer(tmp_path / "theirs.bag"), False)
    assert len(ours) > 3 * (1 << 16)  # several chunks
    assert ours == theirs


def test_a_batch_with_an_unknown_connection_keeps_the_records_before_it(tmp_path: Path) -> None:
    """``write_many`` writes a batch's records at once: one whose connection the bag does not
    have is refused (rosbags' ``WriterError``) and the records before it are written, as
    message by message, and the bag closes readable with them."""
    from rosbags.rosbag1 import Reader, WriterError

    from recording.messages import _STORE

    writer = bag_module.bag_writer(tmp_path / "b.bag", "none")
    with writer:
        conn = writer.add_connection(T.REWARD, T.TYPES[T.REWARD], typestore=_STORE)
        stranger = type(conn)(
            99, "/stranger", conn.msgtype, conn.msgdef, conn.digest, 0, conn.ext, None
        )
        good = [(conn, t, bytes([t] * 8)) for t in (1, 2, 3)]
        with pytest.raises(WriterError, match="no connection"):
            writer.write_many([*good, (stranger, 4, b"x" * 8), (conn, 5, b"y" * 8)])
    with Reader(tmp_path / "b.bag") as reader:
        assert [(t, raw) for _, t, raw in reader.messages()] == [(t, d) for _, t, d in good]


def test_joint_states_serialized_directly_are_the_messages_rosbags_serializes(
    tmp_path: Path,
) -> None:
    """The writer packs sensor_msgs/JointState itself (a PyBullet run writes ~13 a
    decision): its bytes are rosbags' for the message Messages.joint_state builds, for
    stamps across second boundaries, two name sets, awkward floats and other lengths, and a
    reader decodes them back."""
    names = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint")
    other = ("a", "joint_with_ünïcode")
    cases = [
        (0, names, (0.0, -0.0, 1.5), (1e-300, -2.5, 3.0), (float("inf"), -1.0, 0.25)),
        (999_999_999, names, (0.1, 0.2, 0.3), (0.4, 0.5, 0.6), (0.7, 0.8, 0.9)),
        (1_000_000_000, other, (np.pi, -np.e), (7.0, 8.0), (float("nan"), 1.0)),
        (123_456_789_012, names, (0.1, 0.2, 0.3), (0.4, 0.5, 0.6), (0.7, 0.8, 0.9)),
    ]
    bag = BagRecorder(tmp_path / "j.bag")
    bag.open()
    try:
        for t_ns, *value in cases:
            mine = bag._joint_state(tuple(value), t_ns)
            theirs = serialize(Messages.joint_state(t_ns, *value), "sensor_msgs/msg/JointState")
            assert mine == bytes(theirs)
            back = deserialize(mine, "sensor_msgs/msg/JointState")
            assert list(back.name) == list(value[0])
            assert back.header.stamp.sec * 1_000_000_000 + back.header.stamp.nanosec == t_ns
            np.testing.assert_array_equal(back.position, np.array(value[1]))
    finally:
        bag.close()


def test_a_state_s_json_is_that_of_its_int64_array_whatever_its_dtype() -> None:
    """The record writes an integer state array through its own ``tolist`` (no int64 copy,
    no numpy serializer): the JSON must be the one of the array converted to int64, for
    every dtype a task's perception may hand over (booleans as 0 and 1)."""
    import orjson

    from recording.writer import _state_list

    states = [
        np.array([[0, 1, 1], [1, 0, 0]], dtype=np.uint8),
        np.array([3, 255], dtype=np.uint8),
        np.array([-5, 7], dtype=np.int32),
        np.array([True, False]),
        [1, 0],
    ]
    for state in states:
        as_int64 = np.asarray(state, dtype=np.int64).ravel()
        expected = orjson.dumps(as_int64, option=orjson.OPT_SERIALIZE_NUMPY)
        assert orjson.dumps(_state_list(state), option=orjson.OPT_SERIALIZE_NUMPY) == expected


def test_a_closed_recorder_is_freed_without_the_cycle_collector(tmp_path: Path) -> None:
    """rosbags' connections hold their writer; the writer's list of them made a cycle that
    kept every closed run's chunk index alive until a full collection (habitbench's own
    processes collect rarely: ``parallel.COLLECTOR_THRESHOLDS``). Closed, the recorder, its
    writer and their index go with the last reference to the recorder."""
    gc.disable()
    try:
        with BagRecorder(tmp_path / "a.bag") as bag:
            bag.write(T.RUN_INFO, 0, Messages.string("{}"))
            for i in range(50):
                bag.write_decision(_decision(i, "mf", 0.5, [i % 4]))
        assert bag.counts()[T.DECISION] == 50  # what the closed recorder still tells
        writer, chunk = weakref.ref(bag._writer), bag._writer.chunks[0]
        index = weakref.ref(chunk.data)
        del bag, chunk
        assert writer() is None and index() is None
    finally:
        gc.enable()
    assert read_run(tmp_path / "a.bag").decisions == 50
