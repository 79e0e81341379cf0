"""Finding ROS 1 at run time, and the network defaults of the live nodes.

The bridge is optional: nothing in habitbench imports ``rospy`` at module level, and a user
without ROS who asks for a live node gets one line saying what to install.
"""

from __future__ import annotations

import os
from typing import Any

from habitbench.errors import HabitbenchError

#: Debian (bookworm) packages the live bridge and its tests need
DEBIAN_PACKAGES = (
    "ros-core",
    "python3-rospy",
    "python3-rosbag",
    "python3-rostopic",
    "python3-rosservice",
    "python3-std-msgs",
    "python3-sensor-msgs",
    "python3-rosgraph-msgs",
    "python3-std-srvs",
)
INSTALL_HINT = "apt-get install " + " ".join(DEBIAN_PACKAGES)
LOOPBACK = "127.0.0.1"


class RosUnavailable(HabitbenchError):
    """ROS 1 (rospy and the message packages) is not importable."""


#: modules the live nodes need, rospy first so that a missing ROS is named as such
REQUIRED_MODULES = (
    "rospy",
    "rosgraph",
    "std_msgs.msg",
    "sensor_msgs.msg",
    "rosgraph_msgs.msg",
    "std_srvs.srv",
)


def require_ros() -> Any:
    """Import and return ``rospy``; raise :class:`RosUnavailable` with the install line."""
    import importlib

    for name in REQUIRED_MODULES:
        try:
            importlib.import_module(name)
        except ImportError:
            raise RosUnavailable(
                f"the ROS bridge needs ROS 1 ({name.split('.')[0]} is missing): {INSTALL_HINT}"
            ) from None
    return importlib.import_module("rospy")


def loopback_by_default(environ: dict[str, str] | None = None) -> str:
    """Bind to loopback unless the user chose an address (ROS 1 has no authentication).

    rospy binds its XML-RPC and TCPROS servers to 127.0.0.1 when ROS_IP or ROS_HOSTNAME is a
    loopback address, and to every interface otherwise. Returns the address in effect.
    """
    env = os.environ if environ is None else environ
    if not env.get("ROS_IP") and not env.get("ROS_HOSTNAME"):
        env["ROS_IP"] = LOOPBACK
    return env.get("ROS_IP") or env.get("ROS_HOSTNAME", "")


def master_uri() -> str:
    return os.environ.get("ROS_MASTER_URI", "http://localhost:11311")


def wait_for_master(timeout_s: float, log: Any) -> None:
    """Wait (bounded) for the master at ROS_MASTER_URI; rospy alone would wait forever."""
    import time
    import xmlrpc.client

    from habitbench.errors import RunFailed

    uri = master_uri()
    deadline = time.monotonic() + timeout_s
    said = False
    while True:
        try:
            xmlrpc.client.ServerProxy(uri).getPid("/habitbench")
            return
        except OSError:
            pass
        if time.monotonic() > deadline:
            raise RunFailed(
                f"no ROS master at {uri} after {timeout_s:g} s (start one with "
                "`roscore`, or set ROS_MASTER_URI)"
            )
        if not said:
            log(f"waiting up to {timeout_s:g} s for a ROS master at {uri}")
            said = True
        time.sleep(0.1)


def start_node(name: str, anonymous: bool, master_timeout_s: float, log: Any) -> tuple[Any, str]:
    """Every habitbench node's start-up: ROS present, loopback by default, a master, a name.

    Returns:
        ``(rospy, address)``: the rospy module and the address the node binds to ('' = all).
    """
    rospy = require_ros()
    address = loopback_by_default()
    wait_for_master(master_timeout_s, log)
    rospy.init_node(name, anonymous=anonymous, disable_signals=True)
    return rospy, address


def check_record_path(record: str | None) -> None:
    """Refuse a ``--record`` file that exists (nothing is overwritten) or whose directory
    does not, before any ROS work starts."""
    if not record:
        return
    from pathlib import Path

    from habitbench.errors import ConfigError

    path = Path(record)
    if path.exists():
        raise ConfigError(f"--record {path} exists; choose a new file (nothing overwritten)")
    if not path.parent.is_dir():
        raise ConfigError(f"--record {path}: no directory {path.parent}")
