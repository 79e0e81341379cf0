"""ROS 1 bags written and read with ``rosbags`` (no ROS installation needed).

:class:`BagRecorder` writes the topics of :mod:`recording.topics`; :func:`read_run` reads
any bag with those topics, whether the runner wrote it or ``rosbag record`` did, into
per-decision arrays for offline analysis.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Hashable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag1 import Reader, Writer
from rosbags.typesys import Stores, get_typestore

from recording import topics as T

_STORE = get_typestore(Stores.ROS1_NOETIC)
_M = _STORE.types


class BagError(Exception):
    """A bag is missing, truncated, corrupt, or lacks the topics of a habitbench run."""


def _time(t_ns: int) -> Any:
    return _M["builtin_interfaces/msg/Time"](sec=t_ns // 1_000_000_000,
                                            nanosec=t_ns % 1_000_000_000)


def _layout(labels_sizes: Sequence[tuple[str, int]]) -> Any:
    dims = []
    stride = int(np.prod([s for _, s in labels_sizes])) if labels_sizes else 0
    for label, size in labels_sizes:
        dims.append(_M["std_msgs/msg/MultiArrayDimension"](label=label, size=size, stride=stride))
        stride //= max(size, 1)
    return _M["std_msgs/msg/MultiArrayLayout"](dim=dims, data_offset=0)


class Messages:
    """Builders of the standard messages habitbench publishes."""

    @staticmethod
    def header(t_ns: int, frame_id: str = "", seq: int = 0) -> Any:
        return _M["std_msgs/msg/Header"](seq=seq, stamp=_time(t_ns), frame_id=frame_id)

    @staticmethod
    def clock(t_ns: int) -> Any:
        return _M["rosgraph_msgs/msg/Clock"](clock=_time(t_ns))

    @staticmethod
    def string(text: str) -> Any:
        return _M["std_msgs/msg/String"](data=text)

    @staticmethod
    def float64(x: float) -> Any:
        return _M["std_msgs/msg/Float64"](data=float(x))

    @staticmethod
    def uint8_array(data: np.ndarray, dims: Sequence[tuple[str, int]]) -> Any:
        return _M["std_msgs/msg/UInt8MultiArray"](
            layout=_layout(dims), data=np.ascontiguousarray(data, dtype=np.uint8).ravel())

    @staticmethod
    def uint32_array(data: Sequence[int], label: str) -> Any:
        arr = np.asarray(data, dtype=np.uint32)
        return _M["std_msgs/msg/UInt32MultiArray"](layout=_layout([(label, len(arr))]), data=arr)

    @staticmethod
    def float64_array(data: Sequence[float], label: str) -> Any:
        arr = np.asarray(data, dtype=np.float64)
        return _M["std_msgs/msg/Float64MultiArray"](layout=_layout([(label, len(arr))]), data=arr)

    @staticmethod
    def joint_state(t_ns: int, names: Sequence[str], position: Sequence[float],
                    velocity: Sequence[float], effort: Sequence[float]) -> Any:
        return _M["sensor_msgs/msg/JointState"](
            header=Messages.header(t_ns, "base_link"), name=list(names),
            position=np.asarray(position, dtype=np.float64),
            velocity=np.asarray(velocity, dtype=np.float64),
            effort=np.asarray(effort, dtype=np.float64))

    @staticmethod
    def image(t_ns: int, rgb: np.ndarray, frame_id: str = "camera") -> Any:
        h, w = rgb.shape[:2]
        return _M["sensor_msgs/msg/Image"](
            header=Messages.header(t_ns, frame_id), height=h, width=w, encoding="rgb8",
            is_bigendian=0, step=3 * w, data=np.ascontiguousarray(rgb[..., :3],
                                                                  dtype=np.uint8).ravel())

    @staticmethod
    def camera_info(t_ns: int, width: int, height: int, k: Sequence[float],
                    frame_id: str = "camera") -> Any:
        fx, fy, cx, cy = k
        kmat = np.array([fx, 0, cx, 0, fy, cy, 0, 0, 1], dtype=np.float64)
        pmat = np.array([fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0], dtype=np.float64)
        roi = _M["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0,
                                                     do_rectify=False)
        return _M["sensor_msgs/msg/CameraInfo"](
            header=Messages.header(t_ns, frame_id), height=height, width=width,
            distortion_model="plumb_bob", D=np.zeros(5), K=kmat,
            R=np.eye(3).ravel(), P=pmat, binning_x=0, binning_y=0, roi=roi)


def serialize(msg: Any, msgtype: str) -> bytes:
    return bytes(_STORE.serialize_ros1(msg, msgtype))


def deserialize(raw: bytes, msgtype: str) -> Any:
    return _STORE.deserialize_ros1(raw, msgtype)


class BagRecorder:
    """Writes a ROS 1 bag; topics are added on first use with their standard type.

    Used as a context manager, the bag is closed (and so indexed and readable) even when
    the run stops on an error.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._writer = Writer(self.path)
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
                header = {"callerid": "/habitbench",
                          "latching": 1 if topic == T.RUN_INFO else None}
            conn = self._writer.add_connection(topic, msgtype, typestore=_STORE, **header)
            self._conns[topic] = conn
        return conn

    def write(self, topic: str, t_ns: int, msg: Any) -> None:
        msgtype = T.TYPES[topic]
        self._writer.write(self._connection(topic, msgtype), int(t_ns), serialize(msg, msgtype))
        self.count += 1

    def write_memo(self, topic: str, t_ns: int, key: Hashable, build: Callable[[], Any]) -> None:
        """Write the message ``build()``, whose content ``key`` determines, serializing each
        distinct content once per topic.

        Why: most per-decision messages repeat (an expert's name, an action, a reward, the
        belt speed, a state), and building and serializing them dominated a run's time.
        """
        msgtype = T.TYPES[topic]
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

    def write_decision(self, d: DecisionRecord) -> None:
        """Write one decision's per-decision topics (the same for a headless run and a live
        sim node, so their bags are analysed alike)."""
        state = np.ascontiguousarray(d.state, dtype=np.uint8)
        dims = tuple(d.state_dims)
        self.write_memo(T.STATE, d.decided_ns, (state.tobytes(), dims),
                        lambda: Messages.uint8_array(state, dims))
        self.write_memo(T.EXPERT, d.decided_ns, d.expert, lambda: Messages.string(d.expert))
        latency = float(d.latency_s)
        self.write_memo(T.LATENCY, d.decided_ns, latency, lambda: Messages.float64(latency))
        cost = tuple(float(c) for c in d.expert_cost)
        self.write_memo(T.EXPERT_COST, d.decided_ns, cost,
                        lambda: Messages.float64_array(cost, d.cost_label))
        self.write_memo(T.ACTION, d.action_ns, d.action, lambda: Messages.string(d.action))
        perceptions = tuple(int(x) for x in d.perceptions)
        self.write_memo(T.PERCEPTION, d.done_ns, perceptions, lambda: Messages.uint8_array(
            np.asarray(perceptions, dtype=np.uint8), [("perception", len(perceptions))]))
        reward = float(d.reward)
        self.write_memo(T.REWARD, d.done_ns, reward, lambda: Messages.float64(reward))
        blocks = (int(d.blocks[0]), int(d.blocks[1]))
        self.write_memo(T.BLOCKS, d.done_ns, blocks,
                        lambda: Messages.uint32_array(blocks, "pushed,missed"))
        info = d.info
        speed = float(info.get("belt_speed", 0.0))
        self.write_memo(T.BELT_SPEED, d.done_ns, speed, lambda: Messages.float64(speed))
        joints = info.get("joint_state")  # (names, position, velocity, effort)
        if joints is not None:
            self.write(T.JOINT_STATES, d.done_ns, Messages.joint_state(d.done_ns, *joints))
        image = info.get("image")  # RGB uint8 (H, W, 3), when the camera looked
        if image is not None and d.camera_images:
            ts = d.sensed_ns or d.done_ns
            self.write(T.IMAGE, ts, Messages.image(ts, image))
            intrinsics = info.get("camera_intrinsics")  # (fx, fy, cx, cy)
            if intrinsics is not None:
                h, w = image.shape[:2]
                self.write(T.CAMERA_INFO, ts, Messages.camera_info(ts, w, h, intrinsics))
        estimate = info.get("belt_estimate")  # (speed, variance) of the belt tracker
        if estimate is not None:  # changes only when the camera looked
            est = (float(estimate[0]), float(estimate[1]))
            self.write_memo(T.BELT_ESTIMATE, d.done_ns, est,
                            lambda: Messages.float64_array(est, "speed,variance"))
        self.write(T.CLOCK, d.done_ns, Messages.clock(d.done_ns))


#: distinct contents remembered per topic before the memo starts afresh
_MEMO_LIMIT = 4096


@dataclass(frozen=True)
class DecisionRecord:
    """What one decision puts in a bag: stamps (sim ns) and contents of the per-decision
    topics. ``info`` is the task step's info (belt speed, joint state, camera image and
    intrinsics, belt estimate, each optional)."""

    decided_ns: int  # state, expert, latency and cost: when the decision began
    action_ns: int  # when the action began (after the decision's latency)
    done_ns: int  # perception, reward, blocks, belt speed, clock: when the action ended
    sensed_ns: int  # camera image (0: at done_ns)
    state: np.ndarray
    state_dims: Sequence[tuple[str, int]]
    expert: str
    latency_s: float
    expert_cost: Sequence[float]  # per role, -1 when not consulted
    cost_label: str  # the roles, comma-separated
    action: str
    perceptions: Sequence[int]
    reward: float
    blocks: Sequence[int]  # cumulative (pushed, missed)
    info: Mapping[str, Any] = field(default_factory=dict)
    camera_images: bool = True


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
        key = (conn.id, bytes(raw))
        msg = memo.get(key)
        if msg is None:
            msg = memo[key] = deserialize(raw, conn.msgtype)
        by_topic[conn.topic].append((t_ns, msg))
    return by_topic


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
RECORD_TOPICS = (T.REWARD, T.ACTION, T.EXPERT, T.LATENCY, T.BLOCKS, T.BELT_SPEED,
                 T.EXPERT_COST)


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
    unknown = chosen - set(RECORD_TOPICS)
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
    costs = col(T.EXPERT_COST, lambda m: np.asarray(m.data, dtype=float),
                np.full(len(cost_roles), -1.0))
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
        clock_ns=np.array([m.clock.sec * 1_000_000_000 + m.clock.nanosec
                           for _, m in msgs[T.CLOCK]], dtype=np.int64),
        decision_times_ns=np.array([t for t, _ in msgs[T.REWARD]], dtype=np.int64),
        extra_topics={k: v for k, v in counts.items()
                      if k not in wanted and k not in T.PER_DECISION},
    )
