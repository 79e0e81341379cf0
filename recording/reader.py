"""Reading a habitbench run back from any ROS 1 bag holding its topics, whether the runner
wrote it or ``rosbag record`` did, into per-decision arrays for offline analysis."""

from __future__ import annotations

import json
import struct
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag1 import Reader

from recording import topics as T
from recording.errors import BagError
from recording.messages import _M, deserialize


@dataclass
class RunRecord:
    """A run read back from a bag: per-decision arrays aligned by decision index."""

    path: Path
    info: dict[str, Any]
    rewards: np.ndarray
    actions: list[str]
    experts: list[str]
    latencies: np.ndarray
    blocks: np.ndarray  # (decisions, 2) cumulative pushed, missed
    belt_speed: np.ndarray
    expert_cost: np.ndarray  # (decisions, n_roles), −1 when not consulted
    cost_roles: list[str]
    clock_ns: np.ndarray  # sim time of every /clock message (its content), in bag order
    decision_times_ns: np.ndarray  # bag stamps of the rewards (receive time in live bags)
    extra_topics: dict[str, int] = field(default_factory=dict)
    #: each decision's state, as its bytes (read only when asked for: topic ``T.STATE``)
    states: list[bytes] = field(default_factory=list)

    @property
    def decisions(self) -> int:
        return len(self.rewards)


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


def _clock(raw: Any) -> Any:
    sec, nanosec = _CLOCK.unpack_from(raw)
    return _M["rosgraph_msgs/msg/Clock"](clock=_M["builtin_interfaces/msg/Time"](sec, nanosec))


def _string(raw: Any) -> Any:
    (n,) = struct.unpack_from("<I", raw)
    if n != len(raw) - 4:
        return deserialize(raw, "std_msgs/msg/String")  # let rosbags say what is wrong
    return _M["std_msgs/msg/String"](data=bytes(raw[4:]).decode())


#: message types decoded here, not by rosbags: the ones that differ in every message, so the
#: memo of :func:`_messages` would only cost (the same objects rosbags builds)
_DECODERS = {"rosgraph_msgs/msg/Clock": _clock, "std_msgs/msg/String": _string}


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


#: the per-decision topics a :class:`RunRecord` holds (state and perception it does not)
RECORD_TOPICS = (T.REWARD, T.ACTION, T.EXPERT, T.LATENCY, T.BLOCKS, T.BELT_SPEED, T.EXPERT_COST)


def read_run(path: str | Path, topics: Iterable[str] = RECORD_TOPICS) -> RunRecord:
    """Read a habitbench run from any ROS 1 bag holding its topics.

    ``topics``: the per-decision topics to read (of :data:`RECORD_TOPICS`; rewards are always
    read). The columns of the others are left empty: analysis that needs only some of them
    reads a bag faster.

    Raises:
        BagError: the file is missing, unreadable (truncated, corrupt), or not a run.
    """
    path = Path(path)
    if not path.is_file():
        raise BagError(f"{path}: no such bag")
    chosen = {T.REWARD, *topics}
    unknown = chosen - set(RECORD_TOPICS) - {T.STATE}
    if unknown:
        raise ValueError(f"not per-decision topics of a run record: {sorted(unknown)}")
    wanted = [T.RUN_INFO, T.CLOCK, T.CONTROLLER_INFO, *sorted(chosen)]
    try:
        with Reader(path) as reader:
            msgs = _messages(reader, wanted)
            counts = {c.topic: c.msgcount for c in reader.connections}
    except BagError:
        raise
    except Exception as exc:  # rosbags raises several types for damaged files
        raise BagError(f"{path}: unreadable bag ({type(exc).__name__}: {exc})") from None
    if not msgs[T.REWARD]:
        raise BagError(f"{path}: no {T.REWARD} messages, not a habitbench run")
    info = json.loads(msgs[T.RUN_INFO][0][1].data) if msgs[T.RUN_INFO] else {}
    if msgs[T.CONTROLLER_INFO]:  # a live run: the controller ran in its own node
        info = _merge_controller(info, json.loads(msgs[T.CONTROLLER_INFO][0][1].data))
    n = len(msgs[T.REWARD])

    def col(topic: str, conv: Any, default: Any) -> list[Any]:
        if topic not in chosen:
            return []
        vals = [conv(m) for _, m in msgs[topic]]
        if len(vals) < n:
            vals += [default] * (n - len(vals))
        return vals[:n]

    cost_roles: list[str] = []
    if msgs.get(T.EXPERT_COST):
        dims = msgs[T.EXPERT_COST][0][1].layout.dim
        cost_roles = dims[0].label.split(",") if dims and dims[0].label else []
    costs = col(
        T.EXPERT_COST, lambda m: np.asarray(m.data, dtype=float), np.full(len(cost_roles), -1.0)
    )
    blocks = col(T.BLOCKS, lambda m: list(m.data[:2]), [0, 0])
    return RunRecord(
        path=path,
        info=info,
        rewards=np.array(col(T.REWARD, lambda m: m.data, 0.0), dtype=float),
        actions=col(T.ACTION, lambda m: m.data, ""),
        experts=col(T.EXPERT, lambda m: m.data, ""),
        latencies=np.array(col(T.LATENCY, lambda m: m.data, 0.0), dtype=float),
        blocks=np.array(blocks, dtype=np.int64).reshape(len(blocks), 2),
        belt_speed=np.array(col(T.BELT_SPEED, lambda m: m.data, np.nan), dtype=float),
        expert_cost=np.array(costs, dtype=float).reshape(len(costs), len(cost_roles)),
        cost_roles=cost_roles,
        # the clock's content, not the bag's receive stamps: a live `rosbag record` stamps
        # messages with its own (wall) time, a runner's bag with sim time; both carry sim time
        clock_ns=np.array(
            [m.clock.sec * 1_000_000_000 + m.clock.nanosec for _, m in msgs[T.CLOCK]],
            dtype=np.int64,
        ),
        decision_times_ns=np.array([t for t, _ in msgs[T.REWARD]], dtype=np.int64),
        states=[
            bytes(np.asarray(m.data, dtype=np.uint8))
            for m in col(T.STATE, lambda m: m, None)
            if m is not None
        ],
        extra_topics={
            k: v for k, v in counts.items() if k not in wanted and k not in T.PER_DECISION
        },
    )
