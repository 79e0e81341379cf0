"""The Ray executor on a real cluster: a 2-CPU Ray head started as a separate process
(``ray start --head``), the protocol sent to it with ``--executor ray --address``, gives the
same summaries and report as the local process pool.

The head runs in its own session and is stopped, whatever the test's outcome, by signalling
its process group and the processes it started (by their ids; never ``ray stop``, which would
stop every Ray instance of the machine).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
from rosutil import REPO, free_port

pytestmark = pytest.mark.slow

RAY = Path(sys.executable).with_name("ray")


def _descendants(pid: int) -> set[int]:
    """Every process below ``pid`` (Ray's workers start sessions of their own)."""
    out: set[int] = set()
    todo = [pid]
    while todo:
        p = todo.pop()
        try:
            children = Path(f"/proc/{p}/task/{p}/children").read_text().split()
        except OSError:
            continue
        for c in map(int, children):
            if c not in out:
                out.add(c)
                todo.append(c)
    return out


def _signal_all(pids: set[int], pgid: int, sig: int) -> None:
    try:
        os.killpg(pgid, sig)
    except ProcessLookupError:
        pass
    for p in pids:
        try:
            os.kill(p, sig)
        except ProcessLookupError:
            pass


@pytest.fixture
def ray_head(tmp_path: Path) -> Iterator[tuple[str, int]]:
    """A local Ray head with 2 CPUs on free ports; yields its address and process id."""
    if not RAY.exists():
        pytest.skip("ray is not installed (pip install 'habitbench[ray]')")
    port = free_port()
    ports = {
        "--ray-client-server-port": free_port(),
        "--dashboard-port": free_port(),
        "--dashboard-agent-listen-port": free_port(),
        "--runtime-env-agent-port": free_port(),
    }
    cmd = [str(RAY), "start", "--head", "--block", "--num-cpus", "2", "--port", str(port)]
    cmd += ["--include-dashboard", "false", "--disable-usage-stats"]
    # Ray's socket paths must stay below 108 bytes: a short directory of our own
    temp = Path(tempfile.mkdtemp(prefix="hbray-", dir="/tmp"))
    cmd += ["--temp-dir", str(temp)]
    for k, v in ports.items():
        cmd += [k, str(v)]
    env = {**os.environ, "PYTHONPATH": str(REPO), "RAY_USAGE_STATS_ENABLED": "0"}
    head = subprocess.Popen(
        cmd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    started = threading.Event()
    log: list[str] = []

    def watch() -> None:
        assert head.stdout is not None
        for line in head.stdout:
            log.append(line)
            if "Ray runtime started" in line:
                started.set()
        started.set()  # the head ended: let the test see why

    threading.Thread(target=watch, daemon=True).start()
    known: set[int] = set()
    try:
        started.wait(180)
        known |= _descendants(head.pid)
        if head.poll() is not None or not any("Ray runtime started" in x for x in log):
            pytest.fail("the Ray head did not start:\n" + "".join(log[-30:]))
        yield f"127.0.0.1:{port}", head.pid
        known |= _descendants(head.pid)
    finally:
        known |= _descendants(head.pid)
        _signal_all(known, head.pid, signal.SIGTERM)
        try:
            head.wait(20)
        except subprocess.TimeoutExpired:
            pass
        _signal_all(known, head.pid, signal.SIGKILL)
        head.wait(10)
        shutil.rmtree(temp, ignore_errors=True)
        alive = [p for p in known if Path(f"/proc/{p}").exists() and not _zombie(p)]
        assert not alive, f"Ray processes survived: {alive}"


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def _zombie(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except OSError:
        return True


def _paper(out: Path, *extra: str) -> None:
    cmd = [sys.executable, "-m", "habitbench_cli", "paper", "--quick", "--jobs", "2"]
    cmd += ["--no-progress", "--out", str(out), *extra]
    env = {**os.environ, "PYTHONPATH": str(REPO), "PYTHONHASHSEED": "0"}
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]


def _summaries(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("summary.json"))}


def test_a_separate_ray_head_gives_the_local_pools_summaries_and_report(
    tmp_path: Path, ray_head: tuple[str, int]
) -> None:
    address, head = ray_head
    _paper(tmp_path / "local")
    _paper(tmp_path / "ray", "--executor", "ray", "--address", address)
    # the runs went to the head's workers (they stay, idle, after their tasks)
    workers = [p for p in _descendants(head) if _cmdline(p).startswith("ray::")]
    assert workers, "no Ray worker process under the head"
    local, ray_ = _summaries(tmp_path / "local"), _summaries(tmp_path / "ray")
    assert len(local) == 58  # --quick: 16 search + 30 paper (12 of them controls) + 12 best
    assert ray_ == local
    report = {d: (tmp_path / d / "report.md").read_text() for d in ("local", "ray")}
    # the report names its command (and so the executor) in its first lines; the rest is equal
    strip = [
        "\n".join(x for x in r.splitlines() if "habitbench paper" not in x) for r in report.values()
    ]
    assert strip[0] == strip[1]
