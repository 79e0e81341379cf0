"""Helpers for tests against a real ROS 1 master: a private rosmaster on a free port, node
processes with captured logs, and waiting on conditions with deadlines (never fixed sleeps).

Every child (rosmaster, nodes, ``rosbag record``, ``rostopic``, ``rosservice``) starts in a
session and process group of its own, and is stopped by signalling the whole group: SIGINT,
then SIGTERM, then SIGKILL, each with a bounded wait for *every* member of the group to go
(``rosbag record`` is a Python wrapper around a C++ ``record`` child, for one). The
``ros_master`` fixture lives in ``conftest.py``; tests get it without importing it.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PYTHON = sys.executable
DEBIAN_PYTHON = "/usr/bin/python3"


def ros_available() -> bool:
    try:
        import rospy  # noqa: F401
    except ImportError:
        return False
    return all(shutil.which(t) for t in ("rosmaster", "rostopic", "rosbag", "rosservice"))


requires_ros = pytest.mark.skipif(not ros_available(), reason="ROS 1 (Debian ros-core) missing")


def free_port() -> int:
    """A TCP port nobody listens on now (never 11311: the OS picks an ephemeral one)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    assert port != 11311
    return port


def wait_for(
    predicate: Callable[[], bool], timeout_s: float, what: str, poll_s: float = 0.02
) -> None:
    """Poll until ``predicate()`` holds; fail the test naming ``what`` after the deadline."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(poll_s)


def _interruptible() -> None:
    """In the child: SIGINT back to its default. A test suite started in the background of a
    non-interactive shell inherits SIGINT *ignored*; a child inheriting that would not stop on
    :meth:`Proc.interrupt` (and ``rosbag record``'s own handler then fails calling it)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


# stop_group's signals, each followed by a bounded wait for the group to be gone
STOP_SEQUENCE = ((signal.SIGINT, 5.0), (signal.SIGTERM, 5.0), (signal.SIGKILL, 10.0))
KILL_SEQUENCE = ((signal.SIGKILL, 10.0),)  # a crash: no SIGINT or SIGTERM first


def popen_group(args: Sequence[str], **kwargs) -> subprocess.Popen:
    """``Popen`` in a new session (its pid is the group id), SIGINT at its default."""
    return subprocess.Popen(list(args), start_new_session=True, preexec_fn=_interruptible, **kwargs)


def group_members(pgid: int) -> list[int]:
    """Live (not zombie) processes in process group ``pgid``, from /proc."""
    out = []
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        try:
            stat = Path(entry.path, "stat").read_text()
        except OSError:
            continue
        # "pid (comm) state ppid pgrp ...": comm may hold spaces or parentheses
        fields = stat[stat.rindex(")") + 2 :].split()
        if fields[0] != "Z" and int(fields[2]) == pgid:
            out.append(int(entry.name))
    return out


def signal_group(pgid: int, sig: int) -> None:
    try:
        os.killpg(pgid, sig)
    except ProcessLookupError:
        pass


def stop_group(p: subprocess.Popen, sequence: Sequence[tuple[int, float]] = STOP_SEQUENCE) -> None:
    """Stop ``p``'s whole process group: SIGINT, SIGTERM, SIGKILL, each followed by a bounded
    wait until no member is left (the leader reaped, no grandchild alive). Raises if one
    survives the last signal."""
    pgid = p.pid  # start_new_session: the leader's pid is the group's id
    for sig, wait_s in sequence:
        p.poll()  # reap the leader if it has exited, so it is not counted
        if not group_members(pgid):
            break
        signal_group(pgid, sig)
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline:
            p.poll()
            if not group_members(pgid):
                break
            time.sleep(0.02)
    p.poll()
    left = group_members(pgid)
    if left:
        raise AssertionError(f"process group {pgid} ({p.args!r}) outlived its stop: {left}")


class Proc:
    """A child process whose stdout and stderr go to files the test can search."""

    def __init__(self, args: Sequence[str], env: dict[str, str], logdir: Path, name: str):
        self.name = name
        self.out_path = logdir / f"{name}.out"
        self.err_path = logdir / f"{name}.err"
        self._out = open(self.out_path, "w")
        self._err = open(self.err_path, "w")
        self.p = popen_group(args, env=env, stdout=self._out, stderr=self._err, cwd=REPO)

    @property
    def stdout(self) -> str:
        return self.out_path.read_text()

    @property
    def stderr(self) -> str:
        return self.err_path.read_text()

    def wait_log(self, text: str, timeout_s: float = 20.0, stream: str = "stderr") -> None:
        def seen() -> bool:
            if self.p.poll() is not None and text not in getattr(self, stream):
                raise AssertionError(
                    f"{self.name} exited ({self.p.returncode}) before "
                    f"logging {text!r}:\n{self.stderr[-3000:]}"
                )
            return text in getattr(self, stream)

        wait_for(seen, timeout_s, f"{self.name} to log {text!r}")

    def wait(self, timeout_s: float = 60.0) -> int:
        try:
            return self.p.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.kill()
            raise AssertionError(
                f"{self.name} still running after {timeout_s} s:\n{self.stderr[-3000:]}"
            ) from None

    def interrupt(self) -> None:
        """SIGINT to the whole group, as Ctrl-C in a terminal sends it."""
        if self.p.poll() is None:
            signal_group(self.p.pid, signal.SIGINT)

    def kill(self) -> None:
        """SIGKILL to the whole group (a crash: no goodbye), and wait until it is gone."""
        stop_group(self.p, KILL_SEQUENCE)

    def close(self) -> None:
        try:
            stop_group(self.p)
        finally:
            self._out.close()
            self._err.close()


class RosMaster:
    """``rosmaster --core -p PORT`` on a free port, with the environment for its clients."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.port = free_port()
        self.uri = f"http://127.0.0.1:{self.port}"
        (tmp / "ros_home").mkdir(exist_ok=True)
        self.env = {
            **os.environ,
            "ROS_MASTER_URI": self.uri,
            "ROS_IP": "127.0.0.1",
            "ROS_HOME": str(tmp / "ros_home"),
            "ROS_LOG_DIR": str(tmp / "ros_home"),
            "PYTHONUNBUFFERED": "1",
        }
        self.env.pop("ROS_HOSTNAME", None)
        self.proc: subprocess.Popen | None = None
        self._masters: list[subprocess.Popen] = []  # every start, restarts included
        self.procs: list[Proc] = []
        self._n = 0

    def start(self) -> None:
        self.proc = popen_group(
            ["rosmaster", "--core", "-p", str(self.port)],
            env=self.env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        self._masters.append(self.proc)
        wait_for(self.online, 20.0, f"rosmaster on port {self.port}", poll_s=0.05)

    def online(self) -> bool:
        import xmlrpc.client

        try:
            code, _, _ = xmlrpc.client.ServerProxy(self.uri).getPid("/test")
            return code == 1
        except OSError:
            return False

    def kill(self) -> None:
        """Kill the master as a crash would (SIGKILL), and wait until it is gone."""
        if self.proc is not None:
            stop_group(self.proc, KILL_SEQUENCE)
        wait_for(lambda: not self.online(), 10.0, "the master to go away")

    def stop(self) -> None:
        """Stop every spawned process group, then the master's; raise if any survived."""
        failures = []
        for p in [*self.procs, *self._masters]:
            try:
                if isinstance(p, Proc):
                    p.close()
                else:
                    stop_group(p)
            except AssertionError as e:
                failures.append(str(e))
        if failures:
            raise AssertionError("\n".join(failures))

    def spawn(self, args: Sequence[str], name: str | None = None) -> Proc:
        self._n += 1
        p = Proc(args, self.env, self.tmp, name or f"proc{self._n}")
        self.procs.append(p)
        return p

    def habitbench(self, *args: str, name: str | None = None) -> Proc:
        return self.spawn([PYTHON, "-m", "habitbench_cli", *args], name)

    def run(
        self, args: Sequence[str], timeout_s: float = 60.0, python: str | None = None
    ) -> subprocess.CompletedProcess:
        """Run a short command (``rostopic pub -1``, ``rosservice call``) in a group of its
        own until it exits; then whatever it left in its group is stopped too (on timeout
        before the error). Output goes to files, so a leftover holding it cannot block."""
        with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
            p = popen_group(args, env=self.env, stdout=out, stderr=err, cwd=REPO)
            try:
                p.wait(timeout_s)
            finally:
                stop_group(p)  # nothing it started may outlive it
            out.seek(0)
            err.seek(0)
            return subprocess.CompletedProcess(p.args, p.returncode, out.read(), err.read())

    def system_state(self) -> tuple[list, list, list]:
        import xmlrpc.client

        code, msg, state = xmlrpc.client.ServerProxy(self.uri).getSystemState("/test")
        assert code == 1, msg
        return state

    def subscribers(self, topic: str) -> list[str]:
        return next((nodes for t, nodes in self.system_state()[1] if t == topic), [])

    def connected_subscribers(self, topic: str) -> set[str]:
        """Nodes that the publishers of ``topic`` really have a connection to (slave API)."""
        import xmlrpc.client

        master = xmlrpc.client.ServerProxy(self.uri)
        out: set[str] = set()
        for node in self.publishers(topic):
            code, _, node_uri = master.lookupNode("/test", node)
            if code != 1:
                continue
            try:
                _, _, bus = xmlrpc.client.ServerProxy(node_uri).getBusInfo("/test")
            except OSError:
                continue
            out |= {c[1] for c in bus if c[2] == "o" and c[4] == topic}
        return out

    def publishers(self, topic: str) -> list[str]:
        return next((nodes for t, nodes in self.system_state()[0] if t == topic), [])


class SilentNode:
    """A node registered at the master whose XML-RPC port is open but which never connects
    or serves a topic: a remote node whose connection is not up yet, held that way for as
    long as a test needs (no timing involved)."""

    def __init__(self, master_uri: str, name: str = "/silent") -> None:
        import threading
        import xmlrpc.server

        self.name = name
        self.master_uri = master_uri
        self._server = xmlrpc.server.SimpleXMLRPCServer(
            ("127.0.0.1", 0), logRequests=False, allow_none=True
        )
        # the master tells subscribers of new publishers; acknowledge and do nothing
        self._server.register_function(lambda *a: [1, "", 0], "publisherUpdate")
        self._server.register_function(lambda *a: [1, "", os.getpid()], "getPid")
        self.uri = f"http://127.0.0.1:{self._server.server_address[1]}/"
        self._thread = threading.Thread(target=self._server.serve_forever, daemon=True)
        self._thread.start()

    def _master(self):
        import xmlrpc.client

        return xmlrpc.client.ServerProxy(self.master_uri)

    def subscribe(self, topic: str, msgtype: str) -> None:
        code, msg, _ = self._master().registerSubscriber(self.name, topic, msgtype, self.uri)
        assert code == 1, msg

    def advertise(self, topic: str, msgtype: str) -> None:
        code, msg, _ = self._master().registerPublisher(self.name, topic, msgtype, self.uri)
        assert code == 1, msg

    def close(self) -> None:
        self._server.shutdown()
        self._server.server_close()
