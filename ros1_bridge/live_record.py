"""Recording habitbench topics from the wire into a ROS 1 bag written with ``rosbags``.

Used by ``habitbench ros decide --record``: every topic of :mod:`recording.topics` and every
task's own (:func:`tasks.registry.task_topics`: the decide node does not know the sim's task
when it starts recording) is subscribed as raw bytes (``rospy.AnyMsg``) and written
unchanged, stamped with the latest ``/clock`` received, so the bag reads like a runner's bag
(:func:`recording.read_run`).
"""

from __future__ import annotations

import threading
from typing import Any

from recording import DEFAULT_COMPRESSION, BagRecorder, deserialize
from recording import topics as T
from ros1_bridge.live_msgs import raw_bytes
from tasks.registry import task_topics


def rosbags_type(ros1_type: str) -> str:
    """``std_msgs/String`` (ROS 1 spelling) -> ``std_msgs/msg/String`` (rosbags spelling)."""
    pkg, _, name = ros1_type.partition("/")
    return f"{pkg}/msg/{name}" if "/msg/" not in ros1_type else ros1_type


def _node_uris(master: Any, nodes: set[str]) -> dict[str, str]:
    """The XML-RPC URI of each node the master still knows (one gone meanwhile is left out)."""
    out = {}
    for n in nodes:
        try:
            out[n] = master.lookupNode(n)
        except Exception:  # noqa: BLE001 - unregistered since: nobody to wait for
            continue
    return out


class LiveRecorder:
    """Subscribes to every habitbench topic and writes what arrives; thread-safe."""

    def __init__(self, rospy: Any, path: str, compression: str = DEFAULT_COMPRESSION) -> None:
        self.bag = BagRecorder(path, compression)
        self._lock = threading.Lock()
        self._clock_seen = threading.Condition(self._lock)
        self._clock_ns = 0
        self._decisions: set[int] = set()  # indices of the decision records written
        self.first_message = threading.Event()  # set when anything at all was recorded
        self._open = False
        self._rospy = rospy
        self._subs: list[Any] = []
        #: what is recorded: topic -> its type (a message of another type is not ours)
        self.types = dict(T.TYPES)
        for topic, msgtype in task_topics(None).items():
            self.types.setdefault(topic, msgtype)

    def start(self) -> None:
        self.bag.open()
        self._open = True
        for topic in self.types:
            self._subs.append(
                self._rospy.Subscriber(
                    topic, self._rospy.AnyMsg, self._callback(topic), tcp_nodelay=True
                )
            )

    def _callback(self, topic: str) -> Any:
        expected = self.types[topic]

        def cb(msg: Any) -> None:
            hdr = getattr(msg, "_connection_header", None) or {}
            msgtype = rosbags_type(str(hdr.get("type", "")))
            if msgtype != expected:
                return  # a foreign type on a habitbench name: not ours to record
            raw = raw_bytes(msg)
            with self._lock:
                if not self._open:
                    return
                if topic == T.CLOCK:
                    c = deserialize(raw, msgtype).clock
                    self._clock_ns = max(self._clock_ns, c.sec * 1_000_000_000 + c.nanosec)
                    self._clock_seen.notify_all()
                elif topic == T.DECISION:
                    self._note_decision(raw, msgtype)
                self.bag.write_raw(topic, msgtype, self._clock_ns, raw)
                self.first_message.set()

        return cb

    def _note_decision(self, raw: bytes, msgtype: str) -> None:
        import json

        try:
            self._decisions.add(int(json.loads(deserialize(raw, msgtype).data)["i"]))
        except (ValueError, KeyError, TypeError):
            return  # not a record the reader can use; it reports that itself
        self._clock_seen.notify_all()

    @property
    def decisions_recorded(self) -> int:
        with self._lock:
            return len(self._decisions)

    def wait_decisions(self, upto: int, timeout_s: float) -> bool:
        """Wait (bounded) until the records of every decision from the first recorded up to
        ``upto - 1`` are written (each topic has its own connection: the last records may
        come after the sim's final info)."""

        def done() -> bool:
            if not self._decisions:
                return upto <= 0
            return all(i in self._decisions for i in range(min(self._decisions), upto))

        with self._clock_seen:
            return self._clock_seen.wait_for(done, timeout_s)

    def wait_connected(self, timeout_s: float) -> bool:
        """Wait until every live publisher the master knows of is connected to us and a
        message has been recorded (bounded): what is published before a connection is up is
        lost to the recording. Dead publishers (``kill -9``) are cleaned from the master."""
        import time

        import rosgraph

        me = self._rospy.get_name()
        deadline = time.monotonic() + timeout_s
        from ros1_bridge.live_msgs import clean_dead_nodes, connected_publishers

        master = rosgraph.Master(me)
        while True:
            pubs, _, _ = master.getSystemState()
            alive = clean_dead_nodes(me, {n for _, nodes in pubs for n in nodes})
            known = {t: {n for n in nodes if n in alive} for t, nodes in pubs}
            uris = _node_uris(master, set().union(*known.values()))
            # by name, not by count: our own publications reach us on a connection of their
            # own, which a count would take for a sim still connecting
            connected = all(
                {uris[n] for n in known.get(s.resolved_name, ()) if n in uris}
                <= connected_publishers(s)
                for s in self._subs
            )
            # and a message really received: the sim's latched topics (run info, state)
            # arrive as soon as a connection is up, so this waits for data, not registration
            if connected and (self.first_message.is_set() or not any(known.values())):
                return True
            if time.monotonic() > deadline:
                return False
            time.sleep(0.02)

    def wait_clock(self, t_ns: int, timeout_s: float) -> bool:
        """Wait (bounded) until a ``/clock`` of at least ``t_ns`` has been recorded."""
        with self._clock_seen:
            return self._clock_seen.wait_for(lambda: self._clock_ns >= t_ns, timeout_s)

    def close(self) -> int:
        for sub in self._subs:
            sub.unregister()
        with self._lock:
            self._open = False
            self.bag.close()
        return self.bag.count
