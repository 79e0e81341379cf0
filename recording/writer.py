"""Writing a run's ROS 1 bag (with ``rosbags``; no ROS installation needed).

One :class:`DecisionRecord` per decision, the same for a headless run and a live sim node,
so their bags are analysed alike.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import lz4.frame
import numpy as np
from rosbags.rosbag1 import Writer

from recording import topics as T
from recording.messages import _STORE, HEADERLESS, Messages, build, serialize
from tasks.base import TopicDatum
from tasks.errors import ConfigError

#: chunk compressions a bag can be written with (``rosbag`` reads all three; LZ4 needs
#: Debian's ``python3-roslz4``)
COMPRESSIONS = ("none", "lz4", "bz2")
DEFAULT_COMPRESSION = "lz4"

#: uncompressed bytes buffered per chunk. Measured on a 2,500-decision reference run (25,002
#: messages): LZ4 chunks of 64 KiB / 256 KiB / 1 MiB / 4 MiB give 575 / 550 / 544 / 543 KB,
#: so 1 MiB (also rosbags' default, near rosbag's 768 KiB) is where larger stops paying and
#: a live recording still holds little in memory (docs/paper.md "Bags").
CHUNK_BYTES = 1 << 20

#: recording levels: ``full`` every topic the live bridge publishes; ``decisions`` only the
#: per-decision topics (and ``/clock``, the run info), without the per-physics-step joint
#: states and the camera's messages (``STEP_TYPES``), for sweeps
RECORD_LEVELS = ("full", "decisions")

#: message types a ``decisions`` recording leaves out: several per decision, or large, and
#: never read by the analysis
STEP_TYPES = frozenset(
    {"sensor_msgs/msg/JointState", "sensor_msgs/msg/Image", "sensor_msgs/msg/CameraInfo"}
)


#: LZ4 compression level: 4 is LZ4's high-compression mode (the frames any LZ4 decoder
#: reads). Measured on a 2,500-decision reference run with its decision records (27,503
#: messages, 2.3 MB of chunks): level 0/3/4/6/9 give 647/598/587/583/582 KB for 3/10/12/19/
#: 38 ms of compression per run: 4 is where more stops paying.
LZ4_LEVEL = 4


def roslz4_frame(data: bytes) -> bytes:
    """An LZ4 frame that ROS 1's own ``roslz4`` decompresses (``rosbag``, ``rostopic echo -b``).

    Why: rosbags compresses a chunk with ``lz4.frame.compress``'s defaults (linked blocks,
    content size stored, no content checksum), which ``roslz4`` refuses ("malformed data to
    decompress"); it reads only frames of independent blocks with a content checksum and no
    content size, as it writes them itself (1 MiB blocks). rosbags' Reader reads both.
    """
    return bytes(
        lz4.frame.compress(
            data,
            compression_level=LZ4_LEVEL,
            block_size=lz4.frame.BLOCKSIZE_MAX1MB,
            block_linked=False,
            content_checksum=True,
            store_size=False,
        )
    )


def check_recording(compression: str, level: str = "full") -> None:
    """Refuse an unknown compression or recording level (a user error)."""
    if compression not in COMPRESSIONS:
        raise ConfigError(
            f"unknown bag compression {compression!r}; choose {', '.join(COMPRESSIONS)}"
        )
    if level not in RECORD_LEVELS:
        raise ConfigError(f"unknown recording level {level!r}; choose {', '.join(RECORD_LEVELS)}")


class BagRecorder:
    """Writes a ROS 1 bag; topics are added on first use with their standard type.

    Used as a context manager, the bag is closed (and so indexed and readable) even when
    the run stops on an error.

    Args:
        path: the bag to create.
        compression: chunk compression, one of :data:`COMPRESSIONS` (LZ4 by default: a
            2,500-decision run's bag is about a quarter of its uncompressed size).
        level: one of :data:`RECORD_LEVELS`; ``decisions`` leaves :data:`STEP_TYPES` out.
    """

    def __init__(
        self, path: str | Path, compression: str = DEFAULT_COMPRESSION, level: str = "full"
    ) -> None:
        check_recording(compression, level)
        self.path = Path(path)
        self.compression = compression
        self.level = level
        self._writer = Writer(self.path)
        if compression != "none":
            self._writer.set_compression(Writer.CompressionFormat[compression.upper()])
        if compression == "lz4":
            self._writer.compressor = roslz4_frame
        self._writer.chunk_threshold = CHUNK_BYTES
        self._conns: dict[str, Any] = {}
        self._memo: dict[str, dict[Hashable, bytes]] = {}
        self._open = False
        self.count = 0

    def __enter__(self) -> BagRecorder:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def open(self) -> None:
        self._writer.open()
        self._open = True

    def close(self) -> None:
        if self._open:
            self._writer.close()
            self._open = False

    def _connection(self, topic: str, msgtype: str, ours: bool = True) -> Any:
        """The topic's connection, added on first use; ``ours``: published by habitbench
        (caller id, latched run info), else recorded from the wire as it came."""
        conn = self._conns.get(topic)
        if conn is None:
            header: dict[str, Any] = {}
            if ours:
                header = {"callerid": "/habitbench", "latching": 1 if topic == T.RUN_INFO else None}
            conn = self._writer.add_connection(topic, msgtype, typestore=_STORE, **header)
            self._conns[topic] = conn
        return conn

    def write(self, topic: str, t_ns: int, msg: Any, msgtype: str | None = None) -> None:
        """Write ``msg`` on ``topic`` (its type from the topic table unless given)."""
        msgtype = msgtype or T.TYPES[topic]
        self._writer.write(self._connection(topic, msgtype), int(t_ns), serialize(msg, msgtype))
        self.count += 1

    def write_memo(
        self,
        topic: str,
        t_ns: int,
        key: Hashable,
        build: Callable[[], Any],
        msgtype: str | None = None,
    ) -> None:
        """Write the message ``build()``, whose content ``key`` determines, serializing each
        distinct content once per topic.

        Why: most per-decision messages repeat (an expert's name, an action, a reward, the
        belt speed, a state), and building and serializing them dominated a run's time.
        """
        msgtype = msgtype or T.TYPES[topic]
        memo = self._memo.setdefault(topic, {})
        raw = memo.get(key)
        if raw is None:
            if len(memo) >= _MEMO_LIMIT:
                memo.clear()
            raw = memo[key] = serialize(build(), msgtype)
        self._writer.write(self._connection(topic, msgtype), int(t_ns), raw)
        self.count += 1

    def write_raw(self, topic: str, msgtype: str, t_ns: int, raw: bytes) -> None:
        """Write already-serialized data (used by the live bridge's recorder)."""
        self._writer.write(self._connection(topic, msgtype, ours=False), int(t_ns), raw)
        self.count += 1

    def write_datum(self, datum: TopicDatum, t_ns: int) -> None:
        """Write a task's per-decision datum; header-less contents are memoized. A
        ``decisions`` recording skips per-step and camera types."""
        if self.level == "decisions" and datum.msgtype in STEP_TYPES:
            return
        if datum.msgtype in HEADERLESS:
            key = _hashable(datum.value)
            self.write_memo(
                datum.topic,
                t_ns,
                key,
                lambda: build(datum.msgtype, datum.value, t_ns),
                datum.msgtype,
            )
        else:
            self.write(datum.topic, t_ns, build(datum.msgtype, datum.value, t_ns), datum.msgtype)

    def write_decision(self, d: DecisionRecord) -> None:
        """Write one decision's topics: the generic ones, then the task's, then ``/clock``."""
        state = np.ascontiguousarray(d.state, dtype=np.uint8)
        dims = tuple(d.state_dims)
        self.write_memo(
            T.STATE,
            d.decided_ns,
            (state.tobytes(), dims),
            lambda: Messages.uint8_array(state, dims),
        )
        self.write_memo(T.EXPERT, d.decided_ns, d.expert, lambda: Messages.string(d.expert))
        latency = float(d.latency_s)
        self.write_memo(T.LATENCY, d.decided_ns, latency, lambda: Messages.float64(latency))
        cost = tuple(float(c) for c in d.expert_cost)
        self.write_memo(
            T.EXPERT_COST, d.decided_ns, cost, lambda: Messages.float64_array(cost, d.cost_label)
        )
        self.write_memo(T.ACTION, d.action_ns, d.action, lambda: Messages.string(d.action))
        perceptions = tuple(int(x) for x in d.perceptions)
        self.write_memo(
            T.PERCEPTION,
            d.done_ns,
            perceptions,
            lambda: Messages.uint8_array(
                np.asarray(perceptions, dtype=np.uint8), [("perception", len(perceptions))]
            ),
        )
        reward = float(d.reward)
        self.write_memo(T.REWARD, d.done_ns, reward, lambda: Messages.float64(reward))
        for datum in d.task_data:
            if datum.msgtype in IMAGE_TYPES and not d.images:
                continue
            self.write_datum(datum, d.stamp_of(datum))
        self.write(T.CLOCK, d.done_ns, Messages.clock(d.done_ns))


def _hashable(value: Any) -> Hashable:
    if isinstance(value, tuple | list):
        return tuple(_hashable(v) for v in value)
    return value


#: camera messages, left out of a recording made without images
IMAGE_TYPES = frozenset({"sensor_msgs/msg/Image", "sensor_msgs/msg/CameraInfo"})


#: distinct contents remembered per topic before the memo starts afresh
_MEMO_LIMIT = 4096


@dataclass(frozen=True)
class DecisionRecord:
    """What one decision puts in a bag: stamps (sim ns) and contents of the per-decision
    topics; ``task_data`` is what the task adds (:meth:`tasks.base.TaskPlugin.record`)."""

    decided_ns: int  # state, expert, latency and cost: when the decision began
    action_ns: int  # when the action began (after the decision's latency)
    done_ns: int  # perception, reward, the task's data, clock: when the action ended
    sensed_ns: int  # the task's "sensed" data (camera image): when it perceived (0: done_ns)
    state: np.ndarray  # the state the decision was made in
    state_dims: Sequence[tuple[str, int]]
    expert: str
    latency_s: float
    expert_cost: Sequence[float]  # per role, -1 when not consulted
    cost_label: str  # the roles, comma-separated
    action: str
    perceptions: Sequence[int]
    reward: float
    task_data: Sequence[TopicDatum] = field(default_factory=tuple)
    images: bool = True  # False: camera messages are left out

    def stamp_of(self, datum: TopicDatum) -> int:
        if isinstance(datum.stamp, int):
            return self.done_ns + datum.stamp
        if datum.stamp == "sensed":
            return self.sensed_ns or self.done_ns
        return self.done_ns
