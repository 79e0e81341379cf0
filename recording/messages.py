"""The standard ROS messages habitbench writes, built and serialized with ``rosbags``.

Types are std_msgs, sensor_msgs and rosgraph_msgs only, so ``rosbag``, ``rostopic`` and rqt
read every bag without custom packages. :func:`build` makes a task's per-decision datum
(:class:`tasks.base.TopicDatum`) into its message.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_typestore

_STORE = get_typestore(Stores.ROS1_NOETIC)
_M = _STORE.types


def _time(t_ns: int) -> Any:
    return _M["builtin_interfaces/msg/Time"](
        sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000
    )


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
            layout=_layout(dims), data=np.ascontiguousarray(data, dtype=np.uint8).ravel()
        )

    @staticmethod
    def uint32_array(data: Sequence[int], label: str) -> Any:
        arr = np.asarray(data, dtype=np.uint32)
        return _M["std_msgs/msg/UInt32MultiArray"](layout=_layout([(label, len(arr))]), data=arr)

    @staticmethod
    def float64_array(data: Sequence[float], label: str) -> Any:
        arr = np.asarray(data, dtype=np.float64)
        return _M["std_msgs/msg/Float64MultiArray"](layout=_layout([(label, len(arr))]), data=arr)

    @staticmethod
    def joint_state(
        t_ns: int,
        names: Sequence[str],
        position: Sequence[float],
        velocity: Sequence[float],
        effort: Sequence[float],
    ) -> Any:
        return _M["sensor_msgs/msg/JointState"](
            header=Messages.header(t_ns, "base_link"),
            name=list(names),
            position=np.asarray(position, dtype=np.float64),
            velocity=np.asarray(velocity, dtype=np.float64),
            effort=np.asarray(effort, dtype=np.float64),
        )

    @staticmethod
    def image(t_ns: int, rgb: np.ndarray, frame_id: str = "camera") -> Any:
        h, w = rgb.shape[:2]
        return _M["sensor_msgs/msg/Image"](
            header=Messages.header(t_ns, frame_id),
            height=h,
            width=w,
            encoding="rgb8",
            is_bigendian=0,
            step=3 * w,
            data=np.ascontiguousarray(rgb[..., :3], dtype=np.uint8).ravel(),
        )

    @staticmethod
    def camera_info(
        t_ns: int, width: int, height: int, k: Sequence[float], frame_id: str = "camera"
    ) -> Any:
        fx, fy, cx, cy = k
        kmat = np.array([fx, 0, cx, 0, fy, cy, 0, 0, 1], dtype=np.float64)
        pmat = np.array([fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0], dtype=np.float64)
        roi = _M["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        )
        return _M["sensor_msgs/msg/CameraInfo"](
            header=Messages.header(t_ns, frame_id),
            height=height,
            width=width,
            distortion_model="plumb_bob",
            D=np.zeros(5),
            K=kmat,
            R=np.eye(3).ravel(),
            P=pmat,
            binning_x=0,
            binning_y=0,
            roi=roi,
        )


#: message types without a header: equal contents serialize to equal bytes (memoizable)
HEADERLESS = frozenset(
    {
        "std_msgs/msg/String",
        "std_msgs/msg/Float64",
        "std_msgs/msg/UInt8MultiArray",
        "std_msgs/msg/UInt32MultiArray",
        "std_msgs/msg/Float64MultiArray",
        "rosgraph_msgs/msg/Clock",
    }
)


def build(msgtype: str, value: Any, t_ns: int) -> Any:
    """The message of type ``msgtype`` for a task datum's ``value`` stamped ``t_ns``
    (:func:`build_with` the :class:`Messages` builders)."""
    return build_with(Messages, msgtype, value, t_ns)


def build_with(factories: Any, msgtype: str, value: Any, t_ns: int) -> Any:
    """A task datum as a message of ``factories`` (:class:`Messages` for a bag, the live
    bridge's rospy builders for the wire: both name their builders alike).

    Values: Float64 a number; String a text; UInt32/Float64MultiArray ``(values, label)``;
    JointState ``(names, position, velocity, effort)``; Image an RGB ``(H, W, 3)`` array;
    CameraInfo ``(width, height, (fx, fy, cx, cy))``.

    Why one list: the rosbags and the rospy builders each kept it, and had to agree on how a
    value unpacks for every type.
    """
    if msgtype == "std_msgs/msg/Float64":
        return factories.float64(value)
    if msgtype == "std_msgs/msg/UInt32MultiArray":
        return factories.uint32_array(*value)
    if msgtype == "std_msgs/msg/Float64MultiArray":
        return factories.float64_array(*value)
    if msgtype == "std_msgs/msg/String":
        return factories.string(value)
    if msgtype == "sensor_msgs/msg/JointState":
        return factories.joint_state(t_ns, *value)
    if msgtype == "sensor_msgs/msg/Image":
        return factories.image(t_ns, value)
    if msgtype == "sensor_msgs/msg/CameraInfo":
        return factories.camera_info(t_ns, *value)
    raise ValueError(f"no builder for message type {msgtype!r}")


def serialize(msg: Any, msgtype: str) -> bytes:
    return bytes(_STORE.serialize_ros1(msg, msgtype))


def deserialize(raw: bytes, msgtype: str) -> Any:
    return _STORE.deserialize_ros1(raw, msgtype)
