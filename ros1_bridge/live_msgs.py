"""rospy (genpy) message builders and the node plumbing both live nodes share.

Import this module only after :func:`ros1_bridge.ros_env.require_ros` succeeded: it imports
the ROS message packages at module level.
"""

from __future__ import annotations

import sys
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
import rospy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, JointState, RegionOfInterest
from std_msgs.msg import (
    Float64,
    Float64MultiArray,
    Header,
    MultiArrayDimension,
    MultiArrayLayout,
    String,
    UInt8MultiArray,
    UInt32MultiArray,
)

from recording import topics as T
from recording.messages import build_with

# Publishers are synchronous on purpose (queue_size=None): a message is on the socket when
# publish() returns, so per-topic order holds and nothing is lost when a node exits.
warnings.filterwarnings("ignore", message="The publisher should be created", category=SyntaxWarning)

CLASSES: dict[str, Any] = {
    "rosgraph_msgs/msg/Clock": Clock,
    "std_msgs/msg/String": String,
    "std_msgs/msg/Float64": Float64,
    "std_msgs/msg/UInt8MultiArray": UInt8MultiArray,
    "std_msgs/msg/UInt32MultiArray": UInt32MultiArray,
    "std_msgs/msg/Float64MultiArray": Float64MultiArray,
    "sensor_msgs/msg/JointState": JointState,
    "sensor_msgs/msg/Image": Image,
    "sensor_msgs/msg/CameraInfo": CameraInfo,
}


def msg_class(topic: str) -> Any:
    return CLASSES[T.TYPES[topic]]


def publisher(topic: str, latch: bool = False, msgtype: str | None = None) -> Any:
    """A synchronous publisher; the type from the topic table unless given (a task's own
    topics carry their type in the task's declaration)."""
    cls = CLASSES[msgtype] if msgtype else msg_class(topic)
    return rospy.Publisher(topic, cls, queue_size=None, latch=latch, tcp_nodelay=True)


def build(msgtype: str, value: Any, t_ns: int) -> Any:
    """A task's per-decision datum as a rospy message (values as in ``recording.messages``,
    whose one list of types this module's builders serve)."""
    return build_with(sys.modules[__name__], msgtype, value, t_ns)


def float64(x: float) -> Any:
    return Float64(data=float(x))


def string(text: str) -> Any:
    return String(data=str(text))


def stamp(t_ns: int) -> Any:
    return rospy.Time(int(t_ns) // 1_000_000_000, int(t_ns) % 1_000_000_000)


def time_ns(t: Any) -> int:
    return int(t.secs) * 1_000_000_000 + int(t.nsecs)


_LAYOUTS: dict[tuple[tuple[str, int], ...], Any] = {}


def layout(dims: Sequence[tuple[str, int]]) -> Any:
    """A MultiArrayLayout (row-major strides); cached: the same few shapes recur every step,
    and messages are only read after publish, never modified."""
    key = tuple((str(label), int(size)) for label, size in dims)
    cached = _LAYOUTS.get(key)
    if cached is not None:
        return cached
    out = []
    stride = 1
    for _, size in key:
        stride *= size
    stride = stride if key else 0
    for label, size in key:
        out.append(MultiArrayDimension(label=label, size=size, stride=stride))
        stride //= max(size, 1)
    cached = _LAYOUTS[key] = MultiArrayLayout(dim=out, data_offset=0)
    return cached


def uint8_array(data: np.ndarray, dims: Sequence[tuple[str, int]]) -> Any:
    return UInt8MultiArray(
        layout=layout(dims), data=np.ascontiguousarray(data, dtype=np.uint8).tobytes()
    )


def uint32_array(data: Sequence[int], label: str) -> Any:
    return UInt32MultiArray(layout=layout([(label, len(data))]), data=[int(x) for x in data])


def float64_array(data: Sequence[float], label: str) -> Any:
    return Float64MultiArray(layout=layout([(label, len(data))]), data=[float(x) for x in data])


def header(t_ns: int, frame_id: str) -> Any:
    return Header(stamp=stamp(t_ns), frame_id=frame_id)


def joint_state(
    t_ns: int,
    names: Sequence[str],
    position: Sequence[float],
    velocity: Sequence[float],
    effort: Sequence[float],
) -> Any:
    return JointState(
        header=header(t_ns, "base_link"),
        name=list(names),
        position=[float(x) for x in position],
        velocity=[float(x) for x in velocity],
        effort=[float(x) for x in effort],
    )


def image(t_ns: int, rgb: np.ndarray, frame_id: str = "camera") -> Any:
    h, w = rgb.shape[:2]
    data = np.ascontiguousarray(rgb[..., :3], dtype=np.uint8).tobytes()
    return Image(
        header=header(t_ns, frame_id),
        height=h,
        width=w,
        encoding="rgb8",
        is_bigendian=0,
        step=3 * w,
        data=data,
    )


def camera_info(
    t_ns: int, width: int, height: int, k: Sequence[float], frame_id: str = "camera"
) -> Any:
    fx, fy, cx, cy = (float(x) for x in k)
    return CameraInfo(
        header=header(t_ns, frame_id),
        height=height,
        width=width,
        distortion_model="plumb_bob",
        D=[0.0] * 5,
        K=[fx, 0, cx, 0, fy, cy, 0, 0, 1],
        R=[1.0, 0, 0, 0, 1, 0, 0, 0, 1],
        P=[fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0],
        roi=RegionOfInterest(do_rectify=False),
    )


def as_class(msg: Any, cls: Any) -> Any:
    """``msg`` as an instance of ``cls``.

    rospy keeps one subscription per topic and process, typed by the first subscriber: when
    a raw recorder (``rospy.AnyMsg``) subscribed first, typed callbacks get raw messages.
    """
    if isinstance(msg, rospy.AnyMsg):
        out = cls()
        out.deserialize(msg._buff)
        out._connection_header = getattr(msg, "_connection_header", None)
        return out
    return msg


def raw_bytes(msg: Any) -> bytes:
    """The serialized form of a message, raw (``AnyMsg``) or typed."""
    if isinstance(msg, rospy.AnyMsg):
        return bytes(msg._buff)
    import io

    buf = io.BytesIO()
    msg.serialize(buf)
    return buf.getvalue()


def caller_of(msg: Any) -> str:
    """The node that published ``msg`` (from the TCPROS connection header)."""
    hdr = getattr(msg, "_connection_header", None) or {}
    return str(hdr.get("callerid", "unknown"))


def node_alive(master: Any, node: str, timeout_s: float = 2.0) -> bool:
    """Whether ``node`` still listens on its XML-RPC port (a process killed with ``kill -9``
    stays registered at the master, but its port is closed: a connection is refused).

    Only a refused connection counts as dead. A busy node (a sim inside a long PyBullet call
    holds the GIL and may not answer an XML-RPC call for seconds under load) still has its
    port open, and the kernel accepts the connection: asking it to *answer* within a timeout
    would unregister a live node and leave the run waiting for it forever."""
    import socket
    from urllib.parse import urlsplit

    try:
        uri = master.lookupNode(node)
    except Exception:  # noqa: BLE001 - unknown to the master: not alive for us
        return False
    parts = urlsplit(uri)
    if parts.hostname is None or parts.port is None:
        return True  # nothing to check it by: never unregister on a doubt
    try:
        with socket.create_connection((parts.hostname, parts.port), timeout=timeout_s):
            return True
    except ConnectionRefusedError:
        return False
    except OSError:
        return True  # a timeout or the like is not proof of death


#: when each node last answered (monotonic s), and how long that answer is trusted
_SEEN_ALIVE: dict[str, float] = {}
ALIVE_FOR_S = 2.0


def clean_dead_nodes(me: str, nodes: set[str], log: Any = None) -> set[str]:
    """Of ``nodes``, those that are alive; the registrations of the dead ones are removed
    from the master (what ``rosnode cleanup`` does), so that nobody waits on them.

    Why: a decide node killed with ``kill -9`` stays registered as a subscriber; a new node
    waiting for every registered subscriber to connect would wait for it in vain.
    """
    import time

    import rosgraph

    master = rosgraph.Master(me)
    now = time.monotonic()
    dead = set()
    for n in nodes:
        if n == me or now - _SEEN_ALIVE.get(n, -1e9) < ALIVE_FOR_S:
            continue  # answered a moment ago: waits poll often, nodes die seldom
        if node_alive(master, n):
            _SEEN_ALIVE[n] = now
        else:
            dead.add(n)
    if dead:
        pubs, subs, srvs = master.getSystemState()
        for node in sorted(dead):
            try:
                api = master.lookupNode(node)
            except Exception:  # noqa: BLE001 - already gone
                continue
            as_dead = rosgraph.Master(node)
            for topic, names in subs:
                if node in names:
                    as_dead.unregisterSubscriber(topic, api)
            for topic, names in pubs:
                if node in names:
                    as_dead.unregisterPublisher(topic, api)
            for service, names in srvs:
                if node in names:
                    try:
                        as_dead.unregisterService(service, master.lookupService(service))
                    except Exception:  # noqa: BLE001 - best effort, like rosnode cleanup
                        pass
            if log is not None:
                log(f"{node} does not answer (dead): its registrations removed from the master")
    return {n for n in nodes if n not in dead}


def subscribers_known_to_master(topic: str, me: str, log: Any = None) -> set[str]:
    """Live nodes the master lists as subscribers of ``topic``, ``me`` included when this
    node subscribes to its own topic (a ``--record`` recorder does); dead ones are cleaned
    from the master (:func:`clean_dead_nodes`)."""
    import rosgraph

    _, subs, _ = rosgraph.Master(me).getSystemState()
    for name, nodes in subs:
        if name == topic:
            return clean_dead_nodes(me, set(nodes), log)
    return set()


def connected_subscribers(pub: Any) -> set[str]:
    """Caller ids of the nodes ``pub`` has a live connection to (its bus info).

    Why names, not a count: a node that records its own topics holds a connection to
    itself, which a count of connections would take for the remote node still connecting.
    """
    impl = getattr(pub, "impl", None)
    if impl is None:
        return set()
    return {str(c[1]) for c in impl.get_stats_info()}


def subscribers_to_connect(pub: Any, topic: str, me: str, log: Any = None) -> set[str]:
    """The live subscribers of ``topic`` that ``pub`` is not connected to yet: ROS 1 drops
    a message published before a subscriber's connection is up."""
    return subscribers_known_to_master(topic, me, log) - connected_subscribers(pub)


def connected_publishers(sub: Any) -> set[str]:
    """XML-RPC URIs of the publishers ``sub`` has a live connection to (its bus info)."""
    impl = getattr(sub, "impl", None)
    if impl is None:
        return set()
    return {str(c[1]) for c in impl.get_stats_info()}


#: the frame markers are drawn in: the arm's base, which is the world frame of the scene
SCENE_FRAME = "base_link"
_RGBA = {
    "cube": (0.8, 0.12, 0.12, 1.0),
    "belt": (0.16, 0.16, 0.18, 1.0),
    "camera_zone": (0.27, 0.51, 0.78, 0.45),
    "arm_zone": (0.9, 0.55, 0.16, 0.45),
}


def marker_array(scene: Any) -> Any:
    """A ``visualization_msgs/MarkerArray`` of a :class:`habitbench.loop.render.Scene`: a
    DELETEALL, then the belt, the zones C_c and C_a (namespace ``zones``) and one cube per
    cube on the belt (namespace ``cubes``, ids 0..n-1), in :data:`SCENE_FRAME`, stamped 0
    (RViz draws them with the latest transform)."""
    from geometry_msgs.msg import Point, Pose, Quaternion, Vector3
    from std_msgs.msg import ColorRGBA
    from visualization_msgs.msg import Marker, MarkerArray

    hdr = Header(stamp=rospy.Time(0), frame_id=SCENE_FRAME)

    def box(
        ns: str,
        i: int,
        centre: Sequence[float],
        size: Sequence[float],
        colour: str,
        orientation: Sequence[float] = (0.0, 0.0, 0.0, 1.0),
    ) -> Any:
        return Marker(
            header=hdr,
            ns=ns,
            id=i,
            type=Marker.CUBE,
            action=Marker.ADD,
            pose=Pose(position=Point(*centre), orientation=Quaternion(*orientation)),
            scale=Vector3(*size),
            color=ColorRGBA(*_RGBA[colour]),
            frame_locked=True,
        )

    s = scene
    thin = 0.002
    belt_len = s.belt[1] - s.belt[0]
    out = [
        Marker(header=hdr, action=Marker.DELETEALL),
        box(
            "belt",
            0,
            ((s.belt[0] + s.belt[1]) / 2, 0.0, s.belt_top - thin / 2),
            (belt_len, s.belt_width, thin),
            "belt",
        ),
    ]
    for i, (name, (lo, hi)) in enumerate(
        (("camera_zone", s.camera_zone), ("arm_zone", s.arm_zone))
    ):
        out.append(
            box(
                "zones",
                i,
                ((lo + hi) / 2, 0.0, s.belt_top + thin / 2),
                (hi - lo, s.belt_width * 1.6, thin),
                name,
            )
        )
    for i, cube in enumerate(s.cubes):
        out.append(box("cubes", i, cube[:3], (s.cube_size,) * 3, "cube", cube[3:7]))
    return MarkerArray(markers=out)


def marker_publisher(topic: str) -> Any:
    from visualization_msgs.msg import MarkerArray

    return rospy.Publisher(topic, MarkerArray, queue_size=None, latch=True, tcp_nodelay=True)
