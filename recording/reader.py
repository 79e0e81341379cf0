"""Reading a habitbench run back from any ROS 1 bag holding its topics, whether the runner
wrote it or ``rosbag record`` did, into per-decision arrays for offline analysis."""

from __future__ import annotations

import gc
import json
import math
import struct
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import orjson
from rosbags.rosbag1 import Reader

from recording import topics as T
from recording.errors import BagError, IncompleteBag
from recording.messages import deserialize
from recording.run_log import RecordsDigest
from recording.writer import BagRecorder
from tasks.base import Column
from tasks.registry import task_columns


@dataclass
class RunRecord:
    """A run read back from a bag: per-decision arrays joined by decision index.

    ``problems`` names what makes the bag not a whole run (incomplete, failed, gaps, mixed
    controllers, joined by position); analysis leaves such a bag out of its statistics.
    ``unknown``: per-decision topics the bag does not hold (their columns are not zeros but
    unknown: analysis shows them as unknown). ``columns``: the task's own columns, as its
    plugin declares them (:attr:`tasks.base.TaskPlugin.columns`), by name.
    """

    path: Path
    info: dict[str, Any]
    rewards: np.ndarray
    actions: list[str]
    experts: list[str]
    latencies: np.ndarray
    expert_cost: np.ndarray  # (decisions, n_roles), −1 when not consulted, NaN when unknown
    cost_roles: list[str]
    clock_ns: np.ndarray  # sim time of every /clock message (its content), in bag order
    decision_times_ns: np.ndarray  # bag stamps of the records (receive time in live bags)
    extra_topics: dict[str, int] = field(default_factory=dict)
    #: the task's columns by name: (decisions,) floats or (decisions, width) integers, empty
    #: when not read (their topic not asked for); unknown values NaN or -1
    columns: dict[str, np.ndarray] = field(default_factory=dict)
    #: each decision's state, as its bytes (read only when asked for: topic ``T.STATE``)
    states: list[bytes] = field(default_factory=list)
    #: the decision indices held, ascending (what the rows are)
    indices: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    #: decisions the run says it made (its end record), or its declared length, or None
    declared: int | None = None
    status: str | None = None  # the run's final status (None: no end record)
    end_clock_ns: int | None = None  # the run's final sim time, from its end record
    #: sim time the first decision held began (ns): 0 for a whole run, later for a recording
    #: that joined a running sim (what a deciding share is a share of)
    start_ns: int = 0
    gaps: list[tuple[int, int]] = field(default_factory=list)  # missing [first, last]
    topics_missing: list[str] = field(default_factory=list)  # per-decision, none at all
    topics_short: dict[str, int] = field(default_factory=dict)  # topic: messages, < rows
    joined: str = "index"  # "index" (decision records) or "position" (old or filtered bag)
    unknown: set[str] = field(default_factory=set)
    problems: list[str] = field(default_factory=list)
    texts: list[str] = field(default_factory=list)  # the records' JSON, as in the bag

    @property
    def decisions(self) -> int:
        return len(self.rewards)

    @property
    def complete(self) -> bool:
        """The bag holds a whole run, joined by index, of one controller."""
        return not self.problems

    def report(self) -> str:
        """One line: declared, present, gaps, topics missing, problems."""
        parts = [
            f"decisions declared {self.declared if self.declared is not None else 'unknown'}",
            f"present {self.decisions}",
            f"gaps {_ranges(self.gaps) or 'none'}",
            f"topics missing {', '.join(self.topics_missing) or 'none'}",
            f"joined by {self.joined}",
        ]
        if self.topics_short:
            parts.append(
                "topics short " + ", ".join(f"{t} ({n})" for t, n in self.topics_short.items())
            )
        return "; ".join(parts)


def _ranges(gaps: Iterable[tuple[int, int]]) -> str:
    return ", ".join(f"{a}" if a == b else f"{a}-{b}" for a, b in gaps)


def _messages(reader: Reader, wanted: Iterable[str]) -> dict[str, list[tuple[int, Any]]]:
    """Deserialized messages by topic. Identical payloads are deserialized once (most
    per-decision messages repeat); the messages are read, never modified."""
    by_topic: dict[str, list[tuple[int, Any]]] = {t: [] for t in wanted}
    conns = [c for c in reader.connections if c.topic in by_topic]
    memo: dict[tuple[int, bytes], Any] = {}
    for conn, t_ns, raw in reader.messages(connections=conns):
        fast = _DECODERS.get(conn.msgtype)
        if fast is not None:  # unique per message (a clock, a decision record): no memo
            msg = fast(raw)
        else:
            key = (conn.id, bytes(raw))
            msg = memo.get(key)
            if msg is None:
                msg = memo[key] = deserialize(raw, conn.msgtype)
        by_topic[conn.topic].append((t_ns, msg))
    return by_topic


_CLOCK = struct.Struct("<II")


def _clock(raw: Any) -> int:
    """A ``/clock`` message's time, in nanoseconds (all a run record reads of it)."""
    sec, nanosec = _CLOCK.unpack_from(raw)
    return sec * 1_000_000_000 + nanosec


def _string(raw: Any) -> str:
    """A std_msgs/String message's text (all a run record reads of it)."""
    (n,) = struct.unpack_from("<I", raw)
    if n != len(raw) - 4:
        return str(deserialize(raw, "std_msgs/msg/String").data)  # let rosbags say what is wrong
    return bytes(raw[4:]).decode()


#: message types decoded here, not by rosbags, to the one value a run record reads of them:
#: the ones that differ in every message (a clock, a decision record), where building
#: rosbags' message objects cost more than the rest of reading a run
_DECODERS: dict[str, Callable[[Any], Any]] = {
    "rosgraph_msgs/msg/Clock": _clock,
    "std_msgs/msg/String": _string,
}


def _merge_controller(info: dict[str, Any], controller: dict[str, Any]) -> dict[str, Any]:
    """Fold a live decide node's description into the sim's run info, so that a live bag's
    ``spec`` names the controller and its settings as a runner's bag does."""
    info = {**info, "controller_info": controller}
    spec = dict(info.get("spec", {}))
    spec.setdefault("controller", controller.get("controller", "?"))
    spec["sets"] = {**dict(spec.get("sets") or {}), **dict(controller.get("sets") or {})}
    if "time_model" in controller:
        spec.setdefault("time_model", controller["time_model"])
    info["spec"] = spec
    return info


#: the generic per-decision topics a :class:`RunRecord` holds as columns (state and
#: perception it does not; a task adds its own, :attr:`tasks.base.TaskPlugin.columns`)
RECORD_TOPICS = (T.REWARD, T.ACTION, T.EXPERT, T.LATENCY, T.EXPERT_COST)


#: run_info statuses that end a run (the runner's ok/failed, the live sim's finished/stopped)
END_STATUSES = ("ok", "failed", "finished", "stopped")
#: the generic per-decision value topics (a task adds its own)
VALUE_TOPICS = (T.STATE, T.ACTION, T.EXPERT, T.LATENCY, T.EXPERT_COST, T.PERCEPTION, T.REWARD)


@contextmanager
def _collector_paused() -> Iterator[None]:
    """The cyclic garbage collector paused while a run is read (restarted after, if it ran).

    Why: reading a run makes a few dicts and lists per decision, tens of thousands that live
    until the record is made, and no reference cycles. Their number set off the collector's
    full passes over the whole heap: in ``habitbench paper`` (163 runs in one process, Python's
    thresholds), 42 of its 66 full collections came while a run was read, 2.6 of the
    protocol's 53 s. (habitbench's own processes also collect less often:
    ``parallel.COLLECTOR_THRESHOLDS``; this is for a library caller's.) What the reading
    leaves is freed by reference counting as before."""
    if not gc.isenabled():
        yield
        return
    gc.disable()
    try:
        yield
    finally:
        gc.enable()


@_collector_paused()
def read_run(path: str | Path, topics: Iterable[str] | None = None) -> RunRecord:
    """Read a habitbench run from any ROS 1 bag holding its topics.

    The rows are the bag's decision records (:data:`recording.topics.DECISION`), joined by
    their index; a bag without them (an old or filtered one) is read by position and says
    so in ``problems``. ``topics``: the per-decision columns to fill (of
    :data:`RECORD_TOPICS`, :data:`recording.topics.STATE` and the topics of the tasks'
    columns; rewards always; None: all but the states); the others are left empty.

    Raises:
        BagError: the file is missing, unreadable (truncated, corrupt), or not a run.
    """
    path = Path(path)
    if not path.is_file():
        raise BagError(f"{path}: no such bag")
    chosen = _chosen(topics)
    try:
        with Reader(path) as reader:
            counts: dict[str, int] = {}
            for c in reader.connections:
                counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
            msgs = _messages(reader, _wanted(counts, chosen))
    except BagError:
        raise
    except Exception as exc:  # rosbags raises several types for damaged files
        raise BagError(f"{path}: unreadable bag ({type(exc).__name__}: {exc})") from None
    return _assemble(path, counts, msgs, chosen, topics is None)


def check_whole(rec: RunRecord) -> RunRecord:
    """The one check every reader of a run applies to what it read: ``rec`` if its bag holds
    a whole run, else :class:`IncompleteBag` with the one line every reader gives (analyze,
    compare, paper and sweep through :func:`habitbench.analysis.runs.read_record`, render's
    replay, the studies): the bag, that it is an incomplete run, how many decisions it
    holds, why (stopped by a signal, failed, cut, gaps, mixed controllers, joined by
    position) and its report. A bag that is not readable or not a run at all is refused
    earlier, by :func:`read_run` (:class:`BagError`)."""
    if rec.problems:
        raise IncompleteBag(
            f"{rec.path}: an incomplete run holding {rec.decisions} decisions: "
            f"{'; '.join(rec.problems)} ({rec.report()})"
        )
    return rec


def read_whole_run(path: str | Path, topics: Iterable[str] | None = None) -> RunRecord:
    """:func:`read_run`, then :func:`check_whole`: a whole run, or one line saying why not.

    Raises:
        BagError: the bag is missing, unreadable or not a run (:func:`read_run`).
        IncompleteBag: it does not hold a whole run (:func:`check_whole`).
    """
    return check_whole(read_run(path, topics))


@_collector_paused()
def read_written(recorder: BagRecorder, topics: Iterable[str] | None = None) -> RunRecord:
    """The run a closed :class:`BagRecorder` (made with ``keep=True``) wrote, as
    :func:`read_run` would read it from the bag: the same decoding and checks, applied to
    the very bytes written, without reading the file back.

    Why: a sweep's worker reads every fresh run for its result; reading the bag it has just
    written through rosbags cost ~13 % of a reference MF run's instructions. A resumed run,
    an analysed directory or a live bag is still read from its file.
    """
    if recorder.kept is None:
        raise ValueError("the recorder was made without keep=True: nothing kept to read")
    chosen = _chosen(topics)
    counts = recorder.counts()
    msgs: dict[str, list[tuple[int, Any]]] = {t: [] for t in _wanted(counts, chosen)}
    for topic, items in recorder.kept.items():
        if topic in msgs:
            decode = _DECODERS[T.TYPES[topic]]
            msgs[topic] = [(t_ns, decode(raw)) for t_ns, raw in items]
    return _assemble(recorder.path, counts, msgs, chosen, topics is None)


def _chosen(topics: Iterable[str] | None) -> set[str]:
    every = {c.topic for c in task_columns(None)}
    if topics is None:
        return {*RECORD_TOPICS, *every}
    chosen = {T.REWARD, *topics}
    unknown = chosen - set(RECORD_TOPICS) - {T.STATE} - every
    if unknown:
        raise ValueError(f"not per-decision topics of a run record: {sorted(unknown)}")
    return chosen


def _wanted(counts: dict[str, int], chosen: set[str]) -> list[str]:
    """The topics to read: the run's descriptions and clock, then its decision records (or,
    in a bag without them, the chosen value topics)."""
    by_index = counts.get(T.DECISION, 0) > 0
    return [T.RUN_INFO, T.CLOCK, T.CONTROLLER_INFO, *([T.DECISION] if by_index else sorted(chosen))]


def _assemble(
    path: Path,
    counts: dict[str, int],
    msgs: dict[str, list[tuple[int, Any]]],
    chosen: set[str],
    every_column: bool = False,
) -> RunRecord:
    """The record of a run from its messages by topic (and every topic's message count);
    ``every_column``: all the task's columns are filled, not only the ``chosen`` ones."""
    problems: list[str] = []
    infos = _json_messages(msgs[T.RUN_INFO], problems, "run_info")
    info = infos[0] if infos else {}
    controllers = _json_messages(msgs[T.CONTROLLER_INFO], problems, "controller_info")
    if controllers:  # a live run: the controller ran in its own node
        info = _merge_controller(info, controllers[0])
    ends = [i for i in infos if i.get("status") in END_STATUSES]
    end = ends[-1] if ends else None
    clock_ns = np.array([t for _, t in msgs[T.CLOCK]], dtype=np.int64)
    spec = info.get("spec")
    task = spec.get("task") if isinstance(spec, dict) else None
    columns = task_columns(task if isinstance(task, str) else None)
    if every_column:  # the run's task's too (a task not registered, named module:attribute)
        chosen = chosen | {c.topic for c in columns}
    if counts.get(T.DECISION, 0) > 0:
        rows = _by_index(path, info, msgs[T.DECISION], columns, counts, problems)
    else:
        rows = _by_position(path, msgs, chosen, columns, counts, problems)
    rec = _record(path, info, rows, chosen, columns, problems)
    rec.clock_ns = clock_ns
    per_decision = {T.DECISION, *VALUE_TOPICS, *(c.topic for c in columns)}
    rec.extra_topics = {
        k: v
        for k, v in counts.items()
        if k not in (T.RUN_INFO, T.CLOCK, T.CONTROLLER_INFO)
        and k not in per_decision
        and k not in rec.topics_short
    }
    _judge(rec, infos[0] if infos else {}, end, controllers)
    return rec


def _json_record(text: str) -> Any:
    """A decision record's JSON. orjson (4x faster than ``json.loads``, one record per
    decision); a record it refuses is read by ``json`` (older records may spell a
    non-finite float ``NaN``), so what only ``json`` reads still counts."""
    try:
        return orjson.loads(text)
    except orjson.JSONDecodeError:
        return json.loads(text)


def _json_messages(items: list[tuple[int, Any]], problems: list[str], what: str) -> list[dict]:
    out = []
    for _, text in items:
        try:
            value = json.loads(text)
        except ValueError:
            problems.append(f"a {what} message is not JSON")
            continue
        if isinstance(value, dict):
            out.append(value)
    return out


@dataclass
class _Rows:
    """A run's decisions as decision records (dicts of :func:`writer.decision_record_bytes`'s
    fields), in row order, and what their bag says of them: what both ways of reading a bag
    (:func:`_by_index`, :func:`_by_position`) give the one construction, :func:`_record`."""

    records: list[dict[str, Any]]
    stamps: list[int]  # bag stamp of each row
    indices: list[int]
    joined: str
    texts: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    short: dict[str, int] = field(default_factory=dict)
    #: per-decision topics the bag does not hold
    unknown: set[str] = field(default_factory=set)


def _by_index(
    path: Path,
    info: dict[str, Any],
    items: list[tuple[int, Any]],
    columns: tuple[Column, ...],
    counts: dict[str, int],
    problems: list[str],
) -> _Rows:
    """Rows from the decision records, joined by their index."""
    joined = _in_index_order(items)
    if joined is None:  # out of order, or twice: the join by index
        joined = _joined_by_index(items)
    order, recs, stamps, texts, bad, twice = joined
    if bad:
        problems.append(f"{bad} malformed decision records")
    if twice:
        problems.append(f"{twice} decisions recorded twice with different contents")
    if not recs:
        raise BagError(f"{path}: no readable {T.DECISION} records, not a habitbench run")
    for r in recs:
        r.setdefault("state", [])  # a record without a state holds the empty one
    n = len(recs)
    task_topics = sorted({k for r in recs for k in (r.get("task") or {})})
    # a ``decisions`` recording leaves out the value topics: its records hold their values
    spec = info.get("spec")
    level = spec.get("record") if isinstance(spec, dict) else None
    per_topic = [] if level == "decisions" else [*VALUE_TOPICS, *task_topics]
    return _Rows(
        records=recs,
        stamps=stamps,
        indices=order,
        joined="index",
        texts=texts,
        missing=[t for t in per_topic if counts.get(t, 0) == 0],
        short={t: counts[t] for t in per_topic if 0 < counts.get(t, 0) < n},
        unknown={c.topic for c in columns if c.topic not in task_topics},
    )


#: a join of decision records: (indices ascending, records, their stamps, their texts, how
#: many were malformed, how many came twice with other contents)
_Joined = tuple[list[int], list[dict[str, Any]], list[int], list[str], int, int]


def _readable(text: str) -> tuple[int, dict[str, Any]] | None:
    """A decision record's index and the record, or None for a malformed one (not JSON,
    without an index or a reward that are numbers, or a negative index)."""
    try:
        r = _json_record(text)
        i = int(r["i"])
        float(r["reward"])
    except (ValueError, KeyError, TypeError):
        return None
    return (i, r) if i >= 0 else None


def _in_index_order(items: list[tuple[int, Any]]) -> _Joined | None:
    """The join when the readable records come in ascending index order, each once (as the
    runner writes them): kept in order as read, no lookup. None as soon as one does not:
    then :func:`_joined_by_index`, from the start, makes the join."""
    order: list[int] = []
    recs: list[dict[str, Any]] = []
    stamps: list[int] = []
    texts: list[str] = []
    bad, last = 0, -1
    loads, malformed = orjson.loads, orjson.JSONDecodeError
    for t_ns, text in items:  # (:func:`_readable`, inline: the loop runs once a decision)
        try:
            try:
                r = loads(text)
            except malformed:  # (:func:`_json_record`'s second reading)
                r = json.loads(text)
            i = int(r["i"])
            float(r["reward"])
        except (ValueError, KeyError, TypeError):
            bad += 1
            continue
        if i < 0:
            bad += 1
            continue
        if i <= last:
            return None
        last = i
        order.append(i)
        recs.append(r)
        stamps.append(t_ns)
        texts.append(text)
    return order, recs, stamps, texts, bad, 0


def _joined_by_index(items: list[tuple[int, Any]]) -> _Joined:
    """The join of records in any order: by index, the first of a repeated one kept (the
    repeats that differ from it counted)."""
    rows: dict[int, tuple[int, dict[str, Any]]] = {}
    by_text: dict[int, str] = {}
    bad = twice = 0
    for t_ns, text in items:
        read = _readable(text)
        if read is None:
            bad += 1
            continue
        i, r = read
        if i in rows:
            twice += 1 if rows[i][1] != r else 0
        else:
            rows[i] = (t_ns, r)
            by_text[i] = text
    order = sorted(rows)
    recs = [rows[i][1] for i in order]
    stamps = [rows[i][0] for i in order]
    return order, recs, stamps, [by_text[i] for i in order], bad, twice


def _by_position(
    path: Path,
    msgs: dict[str, list[tuple[int, Any]]],
    chosen: set[str],
    columns: tuple[Column, ...],
    counts: dict[str, int],
    problems: list[str],
) -> _Rows:
    """The records of a bag without decision records (an old or filtered one): its value
    topics joined by position, into records as the runner writes them; the topics it lacks
    are unknown, never zeros (a row a topic does not reach lacks that field)."""
    if not msgs[T.REWARD]:
        raise BagError(f"{path}: no {T.REWARD} messages, not a habitbench run")
    n = len(msgs[T.REWARD])
    per_topic = (*VALUE_TOPICS, *(c.topic for c in columns))
    missing = [t for t in per_topic if counts.get(t, 0) == 0]
    short = {t: counts[t] for t in per_topic if counts.get(t, 0) and counts[t] != n}
    problems.append(
        f"no decision records ({T.DECISION}): an old or filtered bag, its topics joined by position"
    )
    if short:
        problems.append(
            "topics of different lengths ("
            + ", ".join(f"{t} {c}" for t, c in short.items())
            + f" against {n} rewards): rows may be shifted"
        )
    recs: list[dict[str, Any]] = [{"reward": m.data, "task": {}} for _, m in msgs[T.REWARD]]

    def fill(topic: str, put: Any) -> None:
        for r, (_, m) in zip(recs, msgs.get(topic, ()), strict=False):
            put(r, m)

    fill(T.ACTION, lambda r, text: r.update(action=text))  # (strings: their text)
    fill(T.EXPERT, lambda r, text: r.update(expert=text))
    fill(T.LATENCY, lambda r, m: r.update(latency=m.data))
    fill(T.STATE, lambda r, m: r.update(state=m.data))
    if msgs.get(T.EXPERT_COST):  # the roles of the first message, for every row
        dims = msgs[T.EXPERT_COST][0][1].layout.dim
        label = dims[0].label if dims and dims[0].label else ""
        width = len(label.split(",")) if label else 0
        for r in recs:
            r["roles"] = label
        fill(T.EXPERT_COST, lambda r, m: r.update(cost=m.data) if len(m.data) == width else None)
    for c in columns:
        fill(c.topic, lambda r, m, topic=c.topic: r["task"].update({topic: m.data}))
    return _Rows(
        records=recs,
        stamps=[t for t, _ in msgs[T.REWARD]],
        indices=list(range(n)),
        joined="position",
        missing=missing,
        short=short,
        unknown={t for t in chosen if counts.get(t, 0) == 0},
    )


def _record(
    path: Path,
    info: dict[str, Any],
    rows: _Rows,
    chosen: set[str],
    columns: tuple[Column, ...],
    problems: list[str],
) -> RunRecord:
    """The one construction of a :class:`RunRecord`: its columns from the rows' records
    (only the ``chosen`` ones filled), and the controllers that made them."""
    recs, order = rows.records, rows.indices
    n = len(recs)

    role_labels = [str(r.get("roles", "")) for r in recs]
    cost_roles: list[str] = []
    for label in dict.fromkeys(role_labels):  # each label once, in order of first use
        for role in label.split(",") if label else []:
            if role not in cost_roles:
                cost_roles.append(role)
    width = len(cost_roles)
    costs = np.full((0, width), np.nan)
    if T.EXPERT_COST in chosen:  # each row's costs under its label's roles (NaN: not given)
        # a label's roles' columns, found once, and whether they are all the columns in order
        columns_of: dict[str, tuple[list[int], bool]] = {}
        every = list(range(width))
        by_row = []
        for label, r in zip(role_labels, recs, strict=True):
            found = columns_of.get(label)
            if found is None:
                roles = label.split(",") if label else []
                at = [cost_roles.index(role) for role in roles]
                found = columns_of[label] = (at, at == every)
            at, whole = found
            given = r.get("cost", [])
            if whole and type(given) is list and len(given) == width:
                by_row.append(list(map(float, given)))  # (the loop below's row, made at once)
                continue
            row = [math.nan] * width
            for j, c in zip(at, given, strict=False):
                row[j] = float(c)
            by_row.append(row)
        costs = np.array(by_row, dtype=float).reshape(n, width)
    drivers = sorted({str(r["by"]) for r in recs if r.get("by")})
    if len(drivers) > 1:
        problems.append(
            f"mixed controllers: {len(drivers)} nodes drove the sim in turn ({', '.join(drivers)})"
        )
    mixed = sorted(set(role_labels))
    if len(mixed) > 1:
        k = next(j for j, label in enumerate(role_labels) if label != role_labels[0])
        problems.append(
            f"mixed controllers: the cost roles change at decision {order[k]} "
            f"({role_labels[0] or '-'} -> {role_labels[k] or '-'})"
        )
    task_data = [r.get("task") or {} for r in recs] if chosen & {c.topic for c in columns} else []
    return RunRecord(
        path=path,
        info=info,
        rewards=np.array([float(r["reward"]) for r in recs], dtype=float),
        actions=[str(r.get("action", "")) for r in recs] if T.ACTION in chosen else [],
        experts=[str(r.get("expert", "")) for r in recs] if T.EXPERT in chosen else [],
        latencies=np.array(
            [float(r.get("latency", np.nan)) for r in recs] if T.LATENCY in chosen else [], float
        ),
        columns={c.name: _column(c, task_data if c.topic in chosen else []) for c in columns},
        expert_cost=costs,
        cost_roles=cost_roles,
        clock_ns=np.zeros(0, dtype=np.int64),
        decision_times_ns=np.array(rows.stamps, dtype=np.int64),
        states=[_state_bytes(r["state"]) for r in recs if "state" in r]
        if T.STATE in chosen
        else [],
        indices=np.array(order, dtype=np.int64),
        start_ns=int(recs[0].get("t0", 0)) if order[0] > 0 else 0,
        texts=rows.texts,
        topics_missing=rows.missing,
        topics_short=rows.short,
        joined=rows.joined,
        unknown=rows.unknown,
        problems=problems,
    )


def _state_bytes(state: Any) -> bytes:
    """A record's state as the bytes of its uint8 array. A list of ints 0-255 (every
    record the runner writes) is its own bytes; anything else goes through numpy, which
    converts or refuses it as it always did."""
    if type(state) is list:
        try:
            return bytes(state)  # only whole numbers 0-255 pass: numpy's very bytes
        except (TypeError, ValueError):
            pass
    return bytes(np.asarray(state, dtype=np.uint8))


def _column(column: Column, data: list[dict[str, Any]]) -> np.ndarray:
    """A task's column from each row's task data (its values, or unknown where absent)."""
    if not column.width:
        return np.array([d.get(column.topic, np.nan) for d in data], dtype=float)
    none = [-1] * column.width
    values = [list(d.get(column.topic, none)[: column.width]) or none for d in data]
    return np.array(values, dtype=np.int64).reshape(len(values), column.width)


def _judge(
    rec: RunRecord,
    info: dict[str, Any],
    end: dict[str, Any] | None,
    controllers: list[dict[str, Any]],
) -> None:
    """Compare what the bag holds with what the run says it made; name each difference."""
    spec = info.get("spec") or {}
    target = spec.get("decisions") if isinstance(spec.get("decisions"), int) else None
    if end is not None and isinstance(end.get("decisions_done"), int):
        rec.declared = int(end["decisions_done"])
        rec.status = str(end["status"])
    else:
        rec.declared = target if target else None
    p = rec.problems
    if end is not None:
        if end.get("spec") != info.get("spec") and end is not info:
            p.append("the run_info at the start and at the end name different runs")
        clock = end.get("clock_ns")
        if isinstance(clock, int) and clock >= 0:
            rec.end_clock_ns = clock
            if rec.clock_ns.size and int(rec.clock_ns.max()) > clock:
                p.append(f"a {T.CLOCK} beyond the run's end ({clock} ns)")
        digest = end.get("records_sha256")
        first = int(rec.indices[0]) if rec.indices.size else -1
        if rec.joined == "index" and isinstance(digest, str) and first == 0 and rec.texts:
            records = RecordsDigest.of_texts(rec.texts)
            if records.hexdigest(int(clock if isinstance(clock, int) else -1)) != digest:
                p.append("the decision records do not match the run's digest (a damaged bag)")
    if end is None:
        p.append("no end record: the run did not finish (killed, crashed or still running)")
    elif rec.status == "failed":
        p.append(
            f"the run failed at decision {end.get('failed_at_decision', '?')}: "
            f"{end.get('error', 'no reason given')}"
        )
    elif rec.status == "stopped":
        reason = str(end.get("stop_reason") or "no reason given")
        if target and rec.declared is not None and rec.declared < target:
            p.append(f"stopped at {rec.declared} of {target} declared decisions: {reason}")
        elif not reason.startswith("interrupted by signal"):
            p.append(f"stopped early: {reason}")
    if rec.joined == "index" and rec.indices.size:
        upto = rec.declared if rec.declared is not None else int(rec.indices[-1]) + 1
        rec.gaps = _gaps(rec.indices, upto)
        lost = sum(b - a + 1 for a, b in rec.gaps)
        if lost:
            p.append(
                f"{lost} of {upto} decisions missing (decisions {_ranges(rec.gaps[:5])}"
                + (", ..." if len(rec.gaps) > 5 else "")
                + ")"
            )
        beyond = int((rec.indices >= upto).sum())
        if beyond:
            p.append(f"{beyond} decisions beyond the {upto} the run declared")
    elif rec.declared is not None and rec.decisions != rec.declared:
        p.append(f"{rec.decisions} of {rec.declared} declared decisions present")
    callers = {json.dumps(c, sort_keys=True) for c in controllers}
    if len(callers) > 1:
        p.append(f"mixed controllers: {len(callers)} decide nodes drove the sim in turn")


def _gaps(indices: np.ndarray, upto: int) -> list[tuple[int, int]]:
    """The missing ``[first, last]`` ranges of ``0 .. upto-1`` (``indices`` ascending)."""
    idx = indices[indices < upto]
    edges = np.concatenate([[-1], idx, [upto]]).astype(np.int64)
    jumps = np.nonzero(np.diff(edges) > 1)[0]
    return [(int(edges[k] + 1), int(edges[k + 1] - 1)) for k in jumps]
