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
    # set but empty is unset: rospy (rosgraph.network) would take an empty ROS_HOSTNAME as an
    # address, bind every interface and advertise the machine's hostname
    for name in ("ROS_HOSTNAME", "ROS_IP"):
        if name in env and not env[name].strip():
            del env[name]
    if not env.get("ROS_IP") and not env.get("ROS_HOSTNAME"):
        env["ROS_IP"] = LOOPBACK
    return env.get("ROS_HOSTNAME") or env.get("ROS_IP", "")


def listening_addresses(pid: int | None = None) -> list[str]:
    """``host:port`` of every TCP socket the process listens on, from ``/proc`` (Linux):
    what the node is really bound to, not what it was asked to bind to. Empty when it
    cannot be read."""
    import socket
    import struct

    pid = os.getpid() if pid is None else pid
    inodes = set()
    try:
        for fd in os.listdir(f"/proc/{pid}/fd"):
            try:
                target = os.readlink(f"/proc/{pid}/fd/{fd}")
            except OSError:
                continue
            if target.startswith("socket:["):
                inodes.add(target[8:-1])
    except OSError:
        return []
    out = []
    for table, family in (("/proc/net/tcp", socket.AF_INET), ("/proc/net/tcp6", socket.AF_INET6)):
        try:
            lines = open(table).read().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            f = line.split()
            if len(f) < 10 or f[3] != "0A" or f[9] not in inodes:  # 0A: LISTEN
                continue
            hexaddr, hexport = f[1].split(":")
            raw = bytes.fromhex(hexaddr)
            # /proc prints each 32-bit word in host order
            words = [
                struct.pack("=I", struct.unpack(">I", raw[i : i + 4])[0])
                for i in range(0, len(raw), 4)
            ]
            host = socket.inet_ntop(family, b"".join(words))
            out.append(f"{host}:{int(hexport, 16)}")
    return sorted(set(out))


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
        ``(rospy, bound)``: the rospy module and what the node's sockets are bound to, read
        from the sockets (``/proc``), e.g. ``127.0.0.1:41235, 127.0.0.1:45001``; the address
        asked for when they cannot be read.
    """
    rospy = require_ros()
    address = loopback_by_default()
    wait_for_master(master_timeout_s, log)
    rospy.init_node(name, anonymous=anonymous, disable_signals=True)
    bound = listening_addresses()
    return rospy, ", ".join(bound) if bound else address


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
