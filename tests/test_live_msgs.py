"""A task's datum published live is, byte for byte, the message its bag holds: the rospy
builders of the live bridge and the rosbags builders of the recorder serve one list of
types (``recording.messages.build_with``)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from rosutil import requires_ros

from recording.messages import build, serialize

T_NS = 3_000_000_007
DATA: list[tuple[str, Any]] = [
    ("std_msgs/msg/Float64", 8.25),
    ("std_msgs/msg/String", "PA"),
    ("std_msgs/msg/UInt32MultiArray", ((4, 1), "pushed,missed")),
    ("std_msgs/msg/Float64MultiArray", ((8.0, 0.5), "speed,variance")),
    ("sensor_msgs/msg/JointState", (("j1", "j2"), (0.1, -0.2), (0.0, 1.5), (2.0, 3.0))),
    ("sensor_msgs/msg/Image", np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)),
    ("sensor_msgs/msg/CameraInfo", (3, 2, (50.0, 51.0, 1.5, 1.0))),
]


@requires_ros
@pytest.mark.parametrize(("msgtype", "value"), DATA, ids=[m for m, _ in DATA])
def test_a_task_datum_on_the_wire_is_the_bags_message(msgtype: str, value: Any) -> None:
    from ros1_bridge import live_msgs as L

    assert L.raw_bytes(L.build(msgtype, value, T_NS)) == serialize(
        build(msgtype, value, T_NS), msgtype
    )


@requires_ros
def test_a_type_without_a_builder_is_refused_alike() -> None:
    from ros1_bridge import live_msgs as L

    for make in (build, L.build):
        with pytest.raises(ValueError, match="no builder for message type 'x/msg/Y'"):
            make("x/msg/Y", 0, 0)
