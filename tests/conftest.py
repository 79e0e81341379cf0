"""Shared fixtures. ``ros_master``: a private rosmaster for one test, on a free port.

Tests ask for ``ros_master`` by name and get it from here, without importing it. The helper
classes (``RosMaster``, ``Proc``), ``requires_ros`` and ``wait_for`` stay in ``rosutil``.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from rosutil import RosMaster, ros_available


@pytest.fixture
def ros_master(tmp_path: Path) -> Iterator[RosMaster]:
    """A private rosmaster for one test. Afterwards every process group it spawned (nodes,
    ``rosbag record``, ``rostopic``) and the master's own are stopped, SIGINT, SIGTERM, then
    SIGKILL; the teardown fails if any member of a group survives."""
    if not ros_available():
        pytest.skip("ROS 1 (Debian ros-core, python3-rospy) is not installed")
    master = RosMaster(tmp_path)
    try:
        master.start()
        yield master
    finally:
        master.stop()
