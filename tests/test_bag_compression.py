"""Compressed bags and recording levels: every reader reads what the runner writes.

``rosbag info``, ``rostopic echo -b`` and Debian's ``rosbag`` Python API read LZ4 and BZ2
bags (LZ4 through ``python3-roslz4``); the project's reader gives the same run from each
compression; a ``decisions`` recording keeps the decision records, the clock and the run
info (what the analysis reads) and drops the value topics that repeat the records and the
per-step and camera topics.
"""

from __future__ import annotations

import json
import subprocess
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag1 import Reader
from rosutil import DEBIAN_PYTHON, requires_ros

import recording.writer as writer_module
from habitbench.analysis import read_record
from habitbench.loop.runner import RunSpec, run
from habitbench.studies.protocol import Protocol, write_protocol_file
from habitbench_cli import main
from recording import BagRecorder, Messages, read_run
from recording import topics as T
from recording.reader import RECORD_TOPICS
from tasks.conveyor import (
    BELT_SPEED_TOPIC,
    BLOCKS_TOPIC,
    CAMERA_INFO_TOPIC,
    IMAGE_TOPIC,
    JOINT_STATES_TOPIC,
)

DECISIONS = 300


def _run(tmp: Path, name: str, **changes: object) -> Path:
    spec = replace(RunSpec(controller="mf", decisions=DECISIONS, seed=3), **changes)
    run(spec, tmp / name)
    return tmp / name / "run.bag"


def _raw(bag: Path) -> list[tuple[str, int, bytes]]:
    with Reader(bag) as r:
        return [(c.topic, t, bytes(raw)) for c, t, raw in r.messages()]


@pytest.fixture
def small_chunks(monkeypatch: pytest.MonkeyPatch) -> None:
    """Chunks of 4 KiB, so a short run's bag has many chunks (as a long run's has)."""
    monkeypatch.setattr(writer_module, "CHUNK_BYTES", 4096)


def test_the_runner_writes_lz4_by_default_and_every_compression_holds_the_same_messages(
    tmp_path: Path, small_chunks: None
) -> None:
    bags = {c: _run(tmp_path, c, bag_compression=c) for c in ("none", "lz4", "bz2")}
    assert _run(tmp_path, "default").read_bytes() == bags["lz4"].read_bytes()
    messages = {c: _raw(b) for c, b in bags.items()}
    # run info at the start and the end, clock 0, 11 per decision (the record and 10 values)
    assert len(messages["none"]) == 2 + 1 + 11 * DECISIONS
    # the same messages but the run info, whose spec names the compression
    same = {c: [m for m in ms if m[0] != T.RUN_INFO] for c, ms in messages.items()}
    assert same["lz4"] == same["none"] == same["bz2"]
    assert [read_run(b).info["spec"]["bag_compression"] for b in bags.values()] == list(bags)
    size = {c: b.stat().st_size for c, b in bags.items()}
    assert size["bz2"] < size["lz4"] < size["none"] / 2
    runs = {c: read_run(b, topics=(T.REWARD, T.ACTION)) for c, b in bags.items()}
    assert runs["lz4"].actions == runs["none"].actions
    assert np.array_equal(runs["bz2"].rewards, runs["none"].rewards)


def test_an_unknown_compression_or_level_is_a_one_line_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["run", "--bag-compression", "zip", "--out", str(tmp_path / "a")])
    assert exc.value.code == 2
    assert "invalid choice: 'zip'" in capsys.readouterr().err
    with pytest.raises(ValueError, match="unknown bag compression 'zip'"):
        BagRecorder(tmp_path / "b.bag", compression="zip")
    with pytest.raises(ValueError, match="unknown recording level 'some'"):
        RunSpec(record="some").validate()
    assert not (tmp_path / "a").exists() and not (tmp_path / "b.bag").exists()


def _debian_rosbag(bag: Path) -> dict:
    code = (
        "import rosbag, sys, json\n"
        "b = rosbag.Bag(sys.argv[1])\n"
        "n = sum(1 for _ in b.read_messages())\n"
        "rewards = [m.data for _, m, _ in b.read_messages(topics=['/habitbench/reward'])]\n"
        "comp = b.get_compression_info().compression\n"
        "print(json.dumps({'file': rosbag.__file__, 'n': n, 'rewards': rewards, 'comp': comp}))\n"
    )
    r = subprocess.run([DEBIAN_PYTHON, "-c", code, str(bag)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


@requires_ros
@pytest.mark.ros
@pytest.mark.parametrize("compression", ["lz4", "bz2", "none"])
def test_debian_rosbag_info_echo_and_api_read_every_compression(
    tmp_path: Path, small_chunks: None, compression: str
) -> None:
    bag = _run(tmp_path, compression, bag_compression=compression)
    rec = read_run(bag)
    info = subprocess.run(["rosbag", "info", str(bag)], capture_output=True, text=True)
    assert info.returncode == 0, info.stderr
    line = next(x for x in info.stdout.splitlines() if x.startswith("compression:"))
    assert line.split()[1] == compression
    assert f"{DECISIONS} msgs" in info.stdout
    out = _debian_rosbag(bag)
    assert out["file"].startswith("/usr/lib/python3/dist-packages/rosbag")
    assert out["comp"] == compression and out["n"] == 3 + 11 * DECISIONS
    assert out["rewards"] == rec.rewards.tolist()
    echo = subprocess.run(
        ["rostopic", "echo", "-b", str(bag), "-p", T.REWARD],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert echo.returncode == 0, echo.stderr
    rows = [x for x in echo.stdout.splitlines() if x and not x.startswith("%")]
    assert [float(x.split(",")[1]) for x in rows] == rec.rewards.tolist()


@requires_ros
@pytest.mark.ros
def test_debian_rosbag_reads_an_lz4_bag_of_a_live_recorder(tmp_path: Path) -> None:
    """The raw path (``write_raw``, the live bridge's recorders) is compressed alike."""
    bag = tmp_path / "live.bag"
    with BagRecorder(bag) as rec:
        for i in range(2000):
            rec.write(T.CLOCK, i, Messages.clock(i))
            raw = writer_module.serialize(Messages.float64(i / 8), T.TYPES[T.REWARD])
            rec.write_raw(T.REWARD, T.TYPES[T.REWARD], i, raw)
    out = _debian_rosbag(bag)
    assert out["comp"] == "lz4" and out["rewards"] == [i / 8 for i in range(2000)]


#: what a ``decisions`` recording holds: the records, the clock and the run info
DECISIONS_LEVEL_TOPICS = {T.DECISION, T.CLOCK, T.RUN_INFO}


def _same_analysis(full: Path, dec: Path) -> None:
    """Every column the reader fills, the records' bytes and the summary are the same."""
    topics = (*RECORD_TOPICS, BLOCKS_TOPIC, BELT_SPEED_TOPIC, T.STATE)
    a, b = read_run(full, topics), read_run(dec, topics)
    assert a.texts == b.texts and a.states == b.states and len(a.texts) > 0
    for name in ("rewards", "latencies", "expert_cost", "clock_ns"):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    assert a.columns.keys() == b.columns.keys() == {"blocks", "belt_speed"}
    for name, column in a.columns.items():
        assert np.array_equal(column, b.columns[name], equal_nan=True), name
    assert (a.actions, a.experts, a.cost_roles) == (b.actions, b.experts, b.cost_roles)
    assert np.array_equal(a.decision_times_ns, b.decision_times_ns)
    assert a.problems == b.problems == [] and a.topics_missing == b.topics_missing == []
    assert b.report() == a.report()
    ra, rb = read_record(full.parent), read_record(dec.parent)
    assert ra.summary == rb.summary and ra.spec["record"] == "full"
    assert rb.spec["record"] == "decisions"


def test_a_decisions_recording_holds_the_records_and_reads_as_the_full_one(
    tmp_path: Path,
) -> None:
    """Reference backend: ``decisions`` keeps the decision records (which hold every value
    the value topics repeat), ``/clock`` and the run info, message for message as ``full``
    has them; the reader gives the same run from both."""
    kw = {"controller": "random", "case": "speed-shift", "sets": {"task.shift_decision": "150"}}
    full = _run(tmp_path, "full", **kw)
    dec = _run(tmp_path, "dec", record="decisions", **kw)
    with Reader(dec) as r:
        dec_counts = {c.topic: c.msgcount for c in r.connections}
    assert dec_counts == {T.DECISION: DECISIONS, T.CLOCK: DECISIONS + 1, T.RUN_INFO: 2}
    kept = [m for m in _raw(full) if m[0] in DECISIONS_LEVEL_TOPICS - {T.RUN_INFO}]
    assert [m for m in _raw(dec) if m[0] != T.RUN_INFO] == kept
    assert dec.stat().st_size < full.stat().st_size / 2
    _same_analysis(full, dec)


@pytest.mark.bullet
def test_a_decisions_recording_of_the_pybullet_world_leaves_out_per_step_topics(
    tmp_path: Path,
) -> None:
    """PyBullet world: ``full`` records joint states at the driver's rate and the camera's
    frames; ``decisions`` leaves those and the value topics out; the analysis of both is
    the same."""
    pytest.importorskip("pybullet")
    kw = {"backend": "bullet", "decisions": 40, "camera_images": True}
    full = _run(tmp_path, "full", **kw)
    dec = _run(tmp_path, "dec", record="decisions", **kw)
    with Reader(full) as r:
        full_counts = {c.topic: c.msgcount for c in r.connections}
    with Reader(dec) as r:
        dec_counts = {c.topic: c.msgcount for c in r.connections}
    assert {JOINT_STATES_TOPIC, IMAGE_TOPIC, CAMERA_INFO_TOPIC} <= set(full_counts)
    assert full_counts[JOINT_STATES_TOPIC] > 40  # several joint states per decision
    assert set(dec_counts) == DECISIONS_LEVEL_TOPICS
    assert {t: full_counts[t] for t in DECISIONS_LEVEL_TOPICS} == dec_counts
    kept = [m for m in _raw(full) if m[0] in DECISIONS_LEVEL_TOPICS - {T.RUN_INFO}]
    assert [m for m in _raw(dec) if m[0] != T.RUN_INFO] == kept
    _same_analysis(full, dec)


def test_recording_options_are_not_part_of_a_protocols_identity(tmp_path: Path) -> None:
    """Finished runs of the same protocol are reused whatever format their bags have."""
    p = Protocol.quick_version()
    write_protocol_file(p, tmp_path, None)
    write_protocol_file(replace(p, record="full", bag_compression="bz2"), tmp_path, None)
    assert "record" not in json.loads((tmp_path / "protocol.json").read_text())["protocol"]
    spec = replace(p, bag_compression="bz2").spec("mf", "regular", 0, {})
    assert spec.bag_compression == "bz2" and spec.record == "decisions"
    with pytest.raises(ValueError, match="different protocol"):
        write_protocol_file(replace(p, seeds=4), tmp_path, None)
