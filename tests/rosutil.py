"""Helpers for tests against a real ROS 1 master: a private rosmaster on a free port, node
processes with captured logs, and waiting on conditions with deadlines (never fixed sleeps).
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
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


def wait_for(predicate: Callable[[], bool], timeout_s: float, what: str,
             poll_s: float = 0.02) -> None:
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


class Proc:
    """A child process whose stdout and stderr go to files the test can search."""

    def __init__(self, args: Sequence[str], env: dict[str, str], logdir: Path, name: str):
        self.name = name
        self.out_path = logdir / f"{name}.out"
        self.err_path = logdir / f"{name}.err"
        self._out = open(self.out_path, "w")
        self._err = open(self.err_path, "w")
        self.p = subprocess.Popen(list(args), env=env, stdout=self._out, stderr=self._err,
                                  cwd=REPO, start_new_session=True,
                                  preexec_fn=_interruptible)

    @property
    def stdout(self) -> str:
        return self.out_path.read_text()

    @property
    def stderr(self) -> str:
        return self.err_path.read_text()

    def wait_log(self, text: str, timeout_s: float = 20.0, stream: str = "stderr") -> None:
        def seen() -> bool:
            if self.p.poll() is not None and text not in getattr(self, stream):
                raise AssertionError(f"{self.name} exited ({self.p.returncode}) before "
                                     f"logging {text!r}:\n{self.stderr[-3000:]}")
            return text in getattr(self, stream)
        wait_for(seen, timeout_s, f"{self.name} to log {text!r}")

    def wait(self, timeout_s: float = 60.0) -> int:
        try:
            return self.p.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.kill()
            raise AssertionError(f"{self.name} still running after {timeout_s} s:\n"
                                 f"{self.stderr[-3000:]}") from None

    def interrupt(self) -> None:
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGINT)

    def kill(self) -> None:
        if self.p.poll() is None:
            self.p.kill()
            self.p.wait(10)

    def close(self) -> None:
        if self.p.poll() is None:
            self.p.terminate()
            try:
                self.p.wait(10)
            except subprocess.TimeoutExpired:
                self.kill()
        self._out.close()
        self._err.close()


class RosMaster:
    """``rosmaster --core -p PORT`` on a free port, with the environment for its clients."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.port = free_port()
        self.uri = f"http://127.0.0.1:{self.port}"
        (tmp / "ros_home").mkdir(exist_ok=True)
        self.env = {**os.environ, "ROS_MASTER_URI": self.uri, "ROS_IP": "127.0.0.1",
                    "ROS_HOME": str(tmp / "ros_home"), "ROS_LOG_DIR": str(tmp / "ros_home"),
                    "PYTHONUNBUFFERED": "1"}
        self.env.pop("ROS_HOSTNAME", None)
        self.proc: subprocess.Popen | None = None
        self.procs: list[Proc] = []
        self._n = 0

    def start(self) -> None:
        self.proc = subprocess.Popen(
            ["rosmaster", "--core", "-p", str(self.port)], env=self.env,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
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
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)
        wait_for(lambda: not self.online(), 10.0, "the master to go away")

    def stop(self) -> None:
        for p in self.procs:
            p.close()
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)

    def spawn(self, args: Sequence[str], name: str | None = None) -> Proc:
        self._n += 1
        p = Proc(args, self.env, self.tmp, name or f"proc{self._n}")
        self.procs.append(p)
        return p

    def habitbench(self, *args: str, name: str | None = None) -> Proc:
        return self.spawn([PYTHON, "-m", "habitbench.cli", *args], name)

    def run(self, args: Sequence[str], timeout_s: float = 60.0,
            python: str | None = None) -> subprocess.CompletedProcess:
        return subprocess.run(list(args), env=self.env, capture_output=True, text=True,
                              timeout=timeout_s, cwd=REPO)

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


@pytest.fixture
def ros_master(tmp_path: Path):
    """A private rosmaster for one test, stopped (with every node it spawned) afterwards."""
    if not ros_available():
        pytest.skip("ROS 1 (Debian ros-core, python3-rospy) is not installed")
    master = RosMaster(tmp_path)
    master.start()
    try:
        yield master
    finally:
        master.stop()
