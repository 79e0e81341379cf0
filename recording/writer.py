"""Writing a run's ROS 1 bag (with ``rosbags``; no ROS installation needed).

One :class:`DecisionRecord` per decision, the same for a headless run and a live sim node,
so their bags are analysed alike.
"""

from __future__ import annotations

import errno
import functools
import io
import struct
from collections import defaultdict
from collections.abc import Callable, Hashable, Iterable, Sequence
from dataclasses import dataclass, field
from itertools import chain
from pathlib import Path
from typing import Any

import lz4.frame
import numpy as np
import orjson
from rosbags.rosbag1 import Writer, WriterError
from rosbags.rosbag1.writer import MAXSIZE, Header, RecordType, WriteChunk

from habitbench_errors import ConfigError
from recording import topics as T
from recording.errors import WriteFailed
from recording.messages import _STORE, Messages, build, serialize
from tasks.base import TopicDatum

#: chunk compressions a bag can be written with (``rosbag`` reads all three; LZ4 needs
#: Debian's ``python3-roslz4``)
COMPRESSIONS = ("none", "lz4", "bz2")
DEFAULT_COMPRESSION = "lz4"

#: uncompressed bytes buffered per chunk. Measured on a 2,500-decision reference run (25,002
#: messages): LZ4 chunks of 64 KiB / 256 KiB / 1 MiB / 4 MiB give 575 / 550 / 544 / 543 KB,
#: so 1 MiB (also rosbags' default, near rosbag's 768 KiB) is where larger stops paying and
#: a live recording still holds little in memory (docs/paper.md "Bags").
CHUNK_BYTES = 1 << 20
#: the message records of decisions batched before they are handed to the writer (a few
#: dozen decisions' at ``full``, ~128 at ``decisions``; see :meth:`BagRecorder.write_decision`)
BATCH_RECORDS = 256

#: recording levels: ``full`` every topic the live bridge publishes; ``decisions`` what the
#: analysis reads, for sweeps: the decision records (which hold every per-decision value),
#: ``/clock``, the run info and any task datum a record does not hold, without the value
#: topics that repeat the records and without the per-physics-step joint states and the
#: camera's messages (``STEP_TYPES``)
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


class BagFile:
    """The one place a bag's bytes reach the disk: an unbuffered file whose every write is
    whole or raises ``OSError`` where it happens (a full disk: ``ENOSPC``).

    Why: rosbags writes through a buffered file and passes over short writes, so a full
    disk showed late (at the bag's close, a 43-line traceback) and left a cut, unindexed
    bag. Here a failed write is met at the chunk that failed, and :class:`SafeWriter` closes
    the bag as far as it got.
    """

    def __init__(self, path: Path, mode: str = "r+b") -> None:
        self.path = path
        self._f = open(path, mode, buffering=0)  # noqa: SIM115 - closed by close()

    def write(self, data: bytes | memoryview) -> int:
        view = memoryview(data).cast("B")
        total = len(view)
        while view:
            n = self._f.write(view)
            if not n:  # a regular file writes nothing only when it cannot grow
                raise OSError(errno.ENOSPC, "No space left on device", str(self.path))
            view = view[n:]
        return total

    def tell(self) -> int:
        return self._f.tell()

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        return self._f.seek(offset, whence)

    def truncate(self, size: int) -> int:
        return self._f.truncate(size)

    def flush(self) -> None:
        """Nothing buffered."""

    def close(self) -> None:
        self._f.close()


class SafeWriter(Writer):
    """rosbags' bag writer, writing through a :class:`BagFile`, one write per chunk (with
    its index data), so that a failed write (a full disk) leaves the bag closed and indexed
    as far as it got: the file cut back to its last whole chunk, then the index of the
    chunks before it (the last chunks dropped until the index fits), then
    :class:`~recording.errors.WriteFailed` naming the path, the condition and the decision
    records kept. An index that fits nowhere leaves a bag that its header marks unindexed:
    every reader refuses it in one line.
    """

    #: the file offset after the last chunk written whole (the header's end at first)
    whole = 0

    def write(self, connection: Any, timestamp: int, data: bytes | memoryview) -> None:
        """A message record, as ``Writer.write`` writes it (:meth:`write_many` of one)."""
        self.write_many(((connection, timestamp, data),))

    def write_many(self, records: Iterable[tuple[Any, int, bytes | memoryview]]) -> None:
        """Message records ``(connection, timestamp, data)`` in order, each as ``Writer.write``
        writes it (rosbags 0.10-0.11: a header of the fields ``op``, ``conn`` and ``time``,
        then the data's length and the data), with the header's constant part built once per
        connection instead of field by field for every message (~27,500 per 2,500-decision
        run at ``full``), and a decision's dozen messages in one call. The chunk is closed
        after the message that takes it past the threshold, as rosbags does.
        ``tests/test_bag.py`` compares the bytes with rosbags' own writer."""
        if not self.bio:
            raise WriterError("Bag was not opened.")
        prefixes, pack = self._prefixes, _TIME_AND_LENGTH.pack
        threshold = self.chunk_threshold
        chunk = self.chunks[-1]
        out, index = chunk.data, chunk.connections
        pos = out.tell()  # where the next record starts: the chunk's bytes so far, then parts'
        parts: list[bytes | memoryview] = []  # the records' bytes, written at once
        add = parts.append
        start, end = chunk.start, chunk.end  # the chunk's time span, kept here until written
        try:
            for connection, timestamp, data in records:
                cid = connection.id
                prefix = prefixes.get(cid)
                if prefix is None:
                    if connection not in self.connections:
                        raise WriterError(f"There is no connection {connection!r}.") from None
                    prefix = prefixes[cid] = _message_prefix(cid)
                index[cid].append((timestamp, pos))
                if timestamp < start:
                    start = timestamp
                if timestamp > end:
                    end = timestamp
                size = len(data)
                head = prefix + pack(timestamp // 1_000_000_000, timestamp % 1_000_000_000, size)
                add(head)
                add(data)
                pos += len(head) + size
                if pos > threshold:
                    out.write(b"".join(parts))
                    parts.clear()
                    chunk.start, chunk.end = start, end
                    self.write_chunk(chunk)
                    chunk = self.chunks[-1]
                    out, index = chunk.data, chunk.connections
                    pos, start, end = 0, chunk.start, chunk.end
        finally:  # the records before a refused one are written
            chunk.start, chunk.end = start, end
            if parts:
                out.write(b"".join(parts))

    def open(self) -> None:
        self._prefixes: dict[int, bytes] = {}  # connection id -> its records' header start
        try:
            super().open()  # creates the file ('xb': never overwrites), writes the header
            assert self.bio is not None
            self.bio.close()
        except OSError as exc:
            if self.bio is None:  # not created (a refusal of the place: the caller's)
                raise
            self.bio = None  # created, then its header did not fit: nothing of a run yet
            self.path.unlink(missing_ok=True)
            what = exc.strerror or type(exc).__name__
            raise WriteFailed(f"{what} writing {self.path}: the bag could not be begun") from None
        bio = BagFile(self.path)
        bio.seek(0, io.SEEK_END)
        self.bio = bio  # type: ignore[assignment]
        self.whole = bio.tell()

    def write_chunk(self, chunk: Any) -> None:
        """The chunk record and its index records, as ``Writer.write_chunk`` writes them
        (rosbags 0.10-0.11), in one write to the file; each index's entries (a message's
        time and offset) packed at once rather than one ``struct.pack`` pair per message."""
        file = self.bio
        assert file is not None
        size = chunk.data.tell()
        if not size:
            return
        chunk.pos = file.tell()
        buf = io.BytesIO()
        header = Header()
        header.set_string("compression", self.compression_format)
        header.set_uint32("size", size)
        header.write(buf, RecordType.CHUNK)
        data = self.compressor(chunk.data.getvalue())
        buf.write(_U32.pack(len(data)))
        buf.write(data)
        for cid, items in chunk.connections.items():
            header = Header()
            header.set_uint32("ver", 1)
            header.set_uint32("conn", cid)
            header.set_uint32("count", len(items))
            header.write(buf, RecordType.IDXDATA)
            buf.write(_U32.pack(len(items) * 12))
            buf.write(_index_entries(items))
        chunk.data.close()
        self.chunks.append(WriteChunk(io.BytesIO(), -1, MAXSIZE, 0, defaultdict(list)))
        try:
            file.write(buf.getbuffer())
        except OSError as exc:
            self._fail(exc)
        self.whole = file.tell()

    def close(self) -> None:
        if self.bio is None:  # closed already (or closed as far as it got after a fault)
            return
        try:
            super().close()
        except OSError as exc:
            self._fail(exc)
        finally:
            # each connection holds its writer (rosbags' ``Connection.owner``) and the writer
            # their list: a cycle that kept a closed run's chunk index (~27,500 tuples at
            # ``full``) until a full collection. Without the list the recorder's own
            # connections still reach the writer, and all is freed with the recorder.
            self.connections = []

    def _fail(self, exc: OSError) -> None:
        """Close the bag as far as it got, then raise :class:`WriteFailed`."""
        file = self.bio
        assert file is not None
        kept = [c for c in self.chunks if 0 <= c.pos < self.whole]
        indexed = False
        while not indexed:
            file.truncate(self.whole)
            file.seek(self.whole)
            self.chunks = list(kept)
            try:
                super().close()  # the index and the header (the file is closed after them)
                indexed = True
            except OSError:
                if not kept:
                    break
                self.whole = kept.pop().pos
        if not indexed:  # the header still says "not indexed" (index_pos 0)
            file.truncate(self.whole)
            file.close()
            self.bio = None
        what = exc.strerror or type(exc).__name__
        n = 0
        if indexed:
            ids = {c.id for c in self.connections if c.topic == T.DECISION}
            n = sum(len(items) for c in kept for i, items in c.connections.items() if i in ids)
            held = (
                f"the bag is closed and indexed with the {n} decision records written before "
                f"({len(kept)} of its chunks; the rest is lost), readable as an incomplete run"
            )
        if indexed and not n:
            held = "the bag is closed and indexed, without a decision record (none fitted)"
        elif not indexed:
            held = "nothing of the bag could be kept (not even its index fitted)"
        raise WriteFailed(f"{what} writing {self.path}: {held}") from None


#: a message record's time (seconds, nanoseconds) and its data's length, little-endian uint32
_TIME_AND_LENGTH = struct.Struct("<LLL")
_MSGDATA_OP = 2  # rosbag's record opcode of a message


def _index_entries(items: list[tuple[int, int]]) -> bytes:
    """A chunk's index entries of one connection, ``(time, offset)`` each, as rosbag writes
    them: per message a uint32 time in seconds, its nanoseconds and the offset, little-endian
    (numpy: a run's ~27,500 entries at ``full`` packed by the thousand, not one by one; the
    pairs flattened into ``np.fromiter``, 3x faster than ``np.array`` finding their shape)."""
    flat = np.fromiter(chain.from_iterable(items), dtype=np.int64, count=2 * len(items))
    stamps, offsets = flat.reshape(-1, 2).T
    if stamps.min() < 0 or max(stamps.max() // 1_000_000_000, offsets.max()) > 0xFFFFFFFF:
        raise WriterError("a message time or offset does not fit the bag's index")
    sec, nsec = np.divmod(stamps, 1_000_000_000)
    return np.stack([sec, nsec, offsets], axis=1).astype("<u4").tobytes()


def _message_prefix(conn_id: int) -> bytes:
    """A message record's header up to its time value: the header's length, then the
    fields ``op`` and ``conn`` and the name of ``time`` (each field a length and ``name=``)."""
    u32 = struct.Struct("<L").pack
    op = b"op=" + bytes((_MSGDATA_OP,))
    conn = b"conn=" + u32(conn_id)
    fields = u32(len(op)) + op + u32(len(conn)) + conn + u32(len(b"time=") + 8) + b"time="
    return u32(len(fields) + 8) + fields


def bag_writer(path: Path, compression: str = DEFAULT_COMPRESSION) -> SafeWriter:
    """A rosbags writer (not yet opened) configured as every bag of the project is written:
    the chunk compression, LZ4 in the frames ``roslz4`` reads, :data:`CHUNK_BYTES` chunks,
    a failed write closing the bag as far as it got (:class:`SafeWriter`)."""
    writer = SafeWriter(path)
    if compression != "none":
        writer.set_compression(Writer.CompressionFormat[compression.upper()])
    if compression == "lz4":
        writer.compressor = roslz4_frame
    writer.chunk_threshold = CHUNK_BYTES
    return writer


#: what a run's record is read from (:func:`recording.reader.read_written`)
KEPT_TOPICS = (T.RUN_INFO, T.CLOCK, T.CONTROLLER_INFO, T.DECISION)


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
        level: one of :data:`RECORD_LEVELS`; ``decisions`` leaves :data:`STEP_TYPES` and
            the value topics that repeat the decision records out.
        keep: also keep the bytes of what a run's record is read from (:data:`KEPT_TOPICS`),
            so that :func:`recording.reader.read_written` gives the run without reading
            the bag back.
    """

    def __init__(
        self,
        path: str | Path,
        compression: str = DEFAULT_COMPRESSION,
        level: str = "full",
        keep: bool = False,
    ) -> None:
        check_recording(compression, level)
        self.path = Path(path)
        self.compression = compression
        self.level = level
        self._writer = bag_writer(self.path, compression)
        self._conns: dict[str, Any] = {}
        self._prefixes: dict[Hashable, bytes] = {}
        #: (names, lengths) -> the joint states' constant bytes and packer (:meth:`_joint_state`)
        self._joint_packers: dict[tuple, tuple[bytes, Callable[..., bytes]]] = {}
        self._generic_conns: dict[str, Any] = {}
        self._open = False
        self._written = 0  # message records handed to the writer
        #: the decisions' message records not handed to the writer yet (:meth:`_flush`)
        self._batch: list[tuple[Any, int, bytes | memoryview]] = []
        #: the task data types this level leaves out (camera types: by the record's ``images``)
        self._skipped = frozenset() if level == "full" else RECORDED_TASK_TYPES | STEP_TYPES
        #: with ``keep``: every message written on :data:`KEPT_TOPICS`, (stamp, bytes)
        self.kept: dict[str, list[tuple[int, bytes]]] | None = (
            {t: [] for t in KEPT_TOPICS} if keep else None
        )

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
            try:
                self._flush()
            finally:
                self._writer.close()  # (after a failed write it closed the bag: a no-op)
                self._open = False

    @property
    def count(self) -> int:
        """Messages recorded so far (written, or batched to be)."""
        return self._written + len(self._batch)

    def counts(self) -> dict[str, int]:
        """Messages written per topic (what a reader finds in the bag's index)."""
        self._flush()
        by_id: dict[int, int] = {}
        for chunk in self._writer.chunks:
            for cid, items in chunk.connections.items():
                by_id[cid] = by_id.get(cid, 0) + len(items)
        return {c.topic: by_id.get(c.id, 0) for c in self._conns.values()}

    def _connection(self, topic: str, msgtype: str, ours: bool = True) -> Any:
        """The topic's connection, added on first use; ``ours``: published by habitbench
        (caller id, latched run info), else recorded from the wire as it came."""
        conn = self._conns.get(topic)
        if conn is None:
            self._flush()  # rosbags writes the connection's record into the chunk: after
            # the messages before it, as a message-by-message writer leaves it
            header: dict[str, Any] = {}
            if ours:
                header = {"callerid": "/habitbench", "latching": 1 if topic == T.RUN_INFO else None}
            conn = self._writer.add_connection(topic, msgtype, typestore=_STORE, **header)
            self._conns[topic] = conn
        return conn

    def write(self, topic: str, t_ns: int, msg: Any, msgtype: str | None = None) -> None:
        """Write ``msg`` on ``topic`` (its type from the topic table unless given)."""
        msgtype = msgtype or T.TYPES[topic]
        self._write_one(topic, msgtype, t_ns, serialize(msg, msgtype), ours=True)

    def write_raw(self, topic: str, msgtype: str, t_ns: int, raw: bytes) -> None:
        """Write already-serialized data (used by the live bridge's recorder)."""
        self._write_one(topic, msgtype, t_ns, raw, ours=False)

    def _write_one(self, topic: str, msgtype: str, t_ns: int, raw: bytes, ours: bool) -> None:
        """One message, after the decisions' records batched before it."""
        self._flush()
        self._writer.write(self._connection(topic, msgtype, ours), int(t_ns), raw)
        self._written += 1
        if self.kept is not None and topic in self.kept:
            self.kept[topic].append((int(t_ns), bytes(raw)))

    def _datum_record(self, datum: TopicDatum, t_ns: int) -> tuple[Any, int, bytes]:
        """A task's per-decision datum as a message record: numbers, strings and joint
        states serialized directly (:meth:`_fast`, :meth:`_joint_state`), other types built
        and serialized by rosbags."""
        raw: bytes | memoryview | None
        if datum.msgtype == _JOINT_STATE:
            raw = self._joint_state(datum.value, t_ns)
        else:
            raw = self._fast(datum.msgtype, datum.value)
        if raw is None:
            raw = serialize(build(datum.msgtype, datum.value, t_ns), datum.msgtype)
        return (self._connection(datum.topic, datum.msgtype), int(t_ns), raw)

    def _fast(self, msgtype: str, value: Any) -> bytes | None:
        """The ROS 1 serialization of a task datum's ``value`` for the header-less number
        and string types, else None. A multi-array's layout is serialized once by rosbags
        per (type, label, length) and reused as the message's prefix."""
        if msgtype == "std_msgs/msg/Float64":
            return _F64.pack(float(value))
        if msgtype == "std_msgs/msg/String":
            return _string_bytes(value)
        fmt = _ARRAYS.get(msgtype)
        if fmt is None:
            return None
        values, label = value
        return self._array_bytes(msgtype, values, label, fmt)

    def _array_bytes(
        self, msgtype: str, values: Sequence[Any], label: str, fmt: str | None = None
    ) -> bytes:
        """A one-dimensional multi-array of :data:`_ARRAYS`: its layout and length
        (:meth:`_prefix`), its elements packed (struct format ``fmt``, by default the type's)."""
        n = len(values)
        return self._prefix(msgtype, label, n) + _packer(fmt or _ARRAYS[msgtype], n)(*values)

    def _joint_state(self, value: Any, t_ns: int) -> bytes:
        """sensor_msgs/JointState ``(names, position, velocity, effort)`` stamped ``t_ns``,
        serialized directly (a PyBullet run at ``full`` writes ~13 per decision): the header
        (seq 0, the stamp, frame ``base_link``, as :meth:`Messages.joint_state` builds it),
        the names, then the three float64 arrays, in one ``struct`` call (1.5 us; 2.5 as one
        call per part), its format and the names' bytes made once per tuple of names and
        lengths. ``tests/test_bag.py`` compares the bytes with rosbags' serialization."""
        names, position, velocity, effort = value
        key = (tuple(names), len(position), len(velocity), len(effort))
        packer = self._joint_packers.get(key)
        if packer is None:
            n_p, n_v, n_e = key[1:]
            fixed = _BASE_LINK + _U32.pack(len(names))
            fixed += b"".join(_prefixed(name.encode()) for name in names)
            fmt = f"<III{len(fixed)}sI{n_p}dI{n_v}dI{n_e}d"
            packer = self._joint_packers[key] = (fixed, struct.Struct(fmt).pack)
        fixed, pack = packer
        t = int(t_ns)
        return pack(
            0,  # seq
            t // 1_000_000_000,
            t % 1_000_000_000,
            fixed,  # frame id, names
            key[1],
            *position,
            key[2],
            *velocity,
            key[3],
            *effort,
        )

    def _prefix(self, msgtype: str, label: str, n: int) -> bytes:
        """A one-dimensional multi-array's serialized layout and length (its bytes up to its
        elements), serialized by rosbags once per (type, label, length)."""
        key = (msgtype, label, n)
        prefix = self._prefixes.get(key)
        if prefix is None:
            if msgtype == "std_msgs/msg/UInt8MultiArray":
                msg = Messages.uint8_array(np.zeros(n, np.uint8), [(label, n)])
            else:
                msg = build(msgtype, ([0] * n, label), 0)
            raw = serialize(msg, msgtype)
            prefix = self._prefixes[key] = raw[: len(raw) - n * _SIZES[msgtype]]
        return prefix

    def _state_prefix(self, dims: Sequence[tuple[str, int]]) -> bytes:
        key = ("state", tuple(dims))
        prefix = self._prefixes.get(key)
        if prefix is None:
            raw = serialize(Messages.uint8_array(np.zeros(0, np.uint8), dims), T.TYPES[T.STATE])
            prefix = self._prefixes[key] = raw[:-4]  # the layout, then an empty data
        return prefix

    def _topic_connection(self, topic: str) -> Any:
        """The connection of one of our topics (added on first use, as :meth:`write`)."""
        conn = self._generic_conns.get(topic)
        if conn is None:
            conn = self._generic_conns[topic] = self._connection(topic, T.TYPES[topic])
        return conn

    def write_decision(self, d: DecisionRecord) -> bytes:
        """Write one decision's topics: its record (:data:`recording.topics.DECISION`), the
        generic value topics, then the task's, then ``/clock``, batched for
        :meth:`SafeWriter.write_many` (a topic's first use, any other write, and
        :meth:`close` write the batch first: the records stay in order). A ``decisions``
        recording leaves out the value topics, the task's data the record holds (it repeats
        them) and the per-step and camera types.
        Returns the record's JSON (a live sim publishes the same bytes).

        Why serialized here: ten small messages per decision; building each as a rosbags
        message object and serializing it (or even looking it up in a memo) cost more than
        the bag writing itself. The bytes are those rosbags gives (tests/test_bag.py).

        Why batched over decisions (:data:`BATCH_RECORDS`): the writer's code then runs once
        for many decisions, not between each decision's other work (the loop's pieces cost
        up to twice as much run between one another as run alone: the CPU's caches hold
        little of each). Nothing reaches the disk later for it: a chunk (:data:`CHUNK_BYTES`)
        is written whole, and it holds many batches.
        """
        conn, batch = self._topic_connection, self._batch
        add = batch.append
        en = int(d.done_ns)
        text = decision_record_bytes(d)
        record = _prefixed(text)
        clock = _CLOCK.pack(en // 1_000_000_000, en % 1_000_000_000)
        # what was serialized is written (at the next flush), even if a later datum cannot be
        add((conn(T.DECISION), int(d.decided_ns), record))
        if self.level == "full":
            self._add_values(d)
        skipped = self._skipped
        for datum in d.task_data:
            msgtype = datum.msgtype
            if msgtype in skipped or (not d.images and msgtype in IMAGE_TYPES):
                continue
            add(self._datum_record(datum, d.stamp_of(datum)))
        add((conn(T.CLOCK), en, clock))
        if len(batch) >= BATCH_RECORDS:
            self._flush()
        if self.kept is not None:
            self.kept[T.DECISION].append((int(d.decided_ns), record))
            self.kept[T.CLOCK].append((en, clock))
        return text

    def _flush(self) -> None:
        """Write the batched message records (:meth:`SafeWriter.write_many`)."""
        batch = self._batch
        if batch:
            self._written += len(batch)
            try:
                self._writer.write_many(batch)
            finally:
                batch.clear()

    def _add_values(self, d: DecisionRecord) -> None:
        """Batch the generic value topics of a decision (what its record holds, in standard
        types), one by one: a topic's first use writes its connection after the messages
        before it (:meth:`_connection`)."""
        conn, add = self._topic_connection, self._batch.append
        dn, an, en = int(d.decided_ns), int(d.action_ns), int(d.done_ns)
        state = np.ascontiguousarray(d.state, dtype=np.uint8).tobytes()
        add((conn(T.STATE), dn, self._state_prefix(d.state_dims) + _U32.pack(len(state)) + state))
        add((conn(T.EXPERT), dn, _string_bytes(d.expert)))
        add((conn(T.LATENCY), dn, _F64.pack(float(d.latency_s))))
        cost = list(map(float, d.expert_cost))
        add((conn(T.EXPERT_COST), dn, self._array_bytes(_F64S, cost, d.cost_label)))
        add((conn(T.ACTION), an, _string_bytes(d.action)))
        perceptions = list(map(int, d.perceptions))
        add((conn(T.PERCEPTION), en, self._array_bytes(_U8S, perceptions, "perception")))
        add((conn(T.REWARD), en, _F64.pack(float(d.reward))))


_F64 = struct.Struct("<d")
_U32 = struct.Struct("<I")
_CLOCK = struct.Struct("<II")  # rosgraph_msgs/Clock: time = (sec, nsec)
_F64S = "std_msgs/msg/Float64MultiArray"
_U8S = "std_msgs/msg/UInt8MultiArray"
#: one-dimensional multi-arrays serialized directly: struct format and size of an element
_ARRAYS = {_F64S: "d", "std_msgs/msg/UInt32MultiArray": "I", _U8S: "B"}
_JOINT_STATE = "sensor_msgs/msg/JointState"
_SIZES = {_F64S: 8, "std_msgs/msg/UInt32MultiArray": 4, _U8S: 1}


@functools.cache
def _packer(fmt: str, n: int) -> Callable[..., bytes]:
    """The packer of ``n`` little-endian elements of struct format ``fmt`` (a multi-array's,
    a joint state's arrays: ~40 a decision), made once per shape."""
    return struct.Struct(f"<{n}{fmt}").pack


def _string_bytes(text: str) -> bytes:
    """std_msgs/String: a uint32 length, then the UTF-8 bytes."""
    return _prefixed(text.encode())


def _prefixed(data: bytes) -> bytes:
    """``data`` after its uint32 length (a std_msgs/String of UTF-8 ``data``)."""
    return _U32.pack(len(data)) + data


#: task datum types copied into the decision record (small and numeric; images are not)
RECORDED_TASK_TYPES = frozenset(
    {
        "std_msgs/msg/Float64",
        "std_msgs/msg/UInt32MultiArray",
        "std_msgs/msg/Float64MultiArray",
        "std_msgs/msg/String",
    }
)


#: how each of :data:`RECORDED_TASK_TYPES` is put in the record (a multi-array: its values)
_TASK_VALUES: dict[str, Callable[[Any], Any]] = {
    "std_msgs/msg/Float64": float,
    "std_msgs/msg/UInt32MultiArray": lambda value: list(map(int, value[0])),
    "std_msgs/msg/Float64MultiArray": lambda value: list(map(float, value[0])),
    "std_msgs/msg/String": str,
}
assert set(_TASK_VALUES) == RECORDED_TASK_TYPES


def _state_list(state: Any) -> Any:
    """The state array's elements in order as integers (the JSON of an int64 array's:
    an integer array's own ``tolist``, without the conversion to int64 and numpy's
    serializer)."""
    if isinstance(state, np.ndarray) and state.dtype.kind in "iu":
        return state.ravel().tolist()
    return np.asarray(state, dtype=np.int64).ravel()  # (booleans as 0 and 1, as before)


def decision_record_bytes(d: DecisionRecord) -> bytes:
    """The JSON of a decision's record, UTF-8: its index and every value analysis reads, in
    one message, so that a reader joins by index and a lost or shifted message shows.

    Why one message: the value topics (reward, expert, ...) are standard types without a
    field for an index; a bag that misses some of them (a late ``rosbag record``) used to
    be joined by position without notice.

    Why orjson: one record per decision, and ``json.dumps`` was most of what writing a
    ``decisions`` bag costs (3x slower). Its text is compact JSON in the fields' order, as
    ``json.dumps`` with tight separators writes it, but for the shortest spelling of a
    float's exponent (``4e-6``, not ``4e-06``): the values read back are the same.
    """
    if d.index < 0:
        raise ValueError("a decision record needs its index (DecisionRecord.index)")
    task = {}
    for datum in d.task_data:
        convert = _TASK_VALUES.get(datum.msgtype)
        if convert is not None:
            task[datum.topic] = convert(datum.value)
    record = {
        "i": int(d.index),
        "episode": int(d.episode),
        "t0": int(d.decided_ns),  # sim time the decision began, ns (as published)
        "t1": int(d.done_ns),  # sim time its action ended, ns
        "reward": float(d.reward),
        "action": d.action,
        "expert": d.expert,
        "latency": float(d.latency_s),
        "cost": list(map(float, d.expert_cost)),  # (map: no comprehension frame)
        "roles": d.cost_label,
        "state": _state_list(d.state),
        "perception": list(map(int, d.perceptions)),
        "task": task,
    }
    if d.by:  # the live sim's: the node whose action it executed, first
        record = {"by": d.by, **record}
    return orjson.dumps(record, option=orjson.OPT_SERIALIZE_NUMPY)


#: camera messages, left out of a recording made without images
IMAGE_TYPES = frozenset({"sensor_msgs/msg/Image", "sensor_msgs/msg/CameraInfo"})


@dataclass(slots=True)
class DecisionRecord:
    """What one decision puts in a bag: stamps (sim ns) and contents of the per-decision
    topics; ``task_data`` is what the task adds (:meth:`tasks.base.TaskPlugin.record`). A
    value, made once a decision; not frozen (see :class:`tasks.base.StepResult`)."""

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
    index: int = -1  # the decision's index in the run (from 0; the live sim counts on)
    episode: int = 0  # the episode it belongs to (a live sim's resets start new ones)
    by: str = ""  # the live sim: the node whose action it executed ('' headless)

    def stamp_of(self, datum: TopicDatum) -> int:
        if isinstance(datum.stamp, int):
            return self.done_ns + datum.stamp
        if datum.stamp == "sensed":
            return self.sensed_ns or self.done_ns
        return self.done_ns


_BASE_LINK = _prefixed(b"base_link")  # the joint states' frame id, serialized
