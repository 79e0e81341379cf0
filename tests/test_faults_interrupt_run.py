"""Interruptions that lose nothing (issue 26, "data lost"): SIGINT or SIGTERM during a long
``run`` leaves a readable, indexed bag of every decision made, marked incomplete, and one
line; ``kill -9`` of a parallel command's parent takes its workers with it. Every wait is
for an event (a file, a process), with a deadline."""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from recording import read_run

HB = [sys.executable, "-m", "habitbench_cli"]


def _wait(
    cond: Callable[[], bool],
    what: str,
    proc: subprocess.Popen[str] | None = None,
    limit: float = 120,
) -> None:
    deadline = time.monotonic() + limit
    while not cond():
        if proc is not None:
            assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, f"{what} did not happen in {limit} s"
        time.sleep(0.05)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
@pytest.mark.parametrize("controller", ["mb", "mf"])
def test_a_signal_during_a_long_run_leaves_a_readable_marked_bag(
    tmp_path: Path, sig: signal.Signals, controller: str
) -> None:
    out = tmp_path / "run"
    bag = out / "run.bag"
    proc = subprocess.Popen(
        HB + ["run", "--controller", controller, "--decisions", "2000000", "--no-progress"]
        + ["--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    # the event: the bag holds a first chunk of decisions (it is opened after the run's
    # signal handlers are in place; a chunk is flushed every few hundred decisions)
    _wait(lambda: bag.exists() and bag.stat().st_size > 100_000, "a chunk of the bag", proc)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + sig, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert f"interrupted by {sig.name}" in lines[0] and "marked incomplete" in lines[0]
    rec = read_run(bag)  # indexed, readable: the reader's own checks
    assert rec.status == "stopped" and 0 < rec.decisions < 2_000_000
    assert rec.declared == rec.decisions and not rec.gaps  # every decision made, no gap
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "stopped" and "interrupted" in summary["stop_reason"]
    if shutil.which("rosbag"):  # Debian's rosbag: the other reader
        info = subprocess.run(["rosbag", "info", str(bag)], capture_output=True, text=True)
        assert info.returncode == 0 and "messages:" in info.stdout, info.stderr


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc and PDEATHSIG")
def test_workers_die_with_their_parent_on_kill_9(tmp_path: Path) -> None:
    out = tmp_path / "p"
    proc = subprocess.Popen(
        HB + ["paper", "--phases", "paper", "--seeds", "10", "--decisions", "1500"]
        + ["--jobs", "2", "--no-progress", "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )  # fmt: skip

    def children() -> list[int]:
        path = Path(f"/proc/{proc.pid}/task/{proc.pid}/children")
        try:
            return [int(p) for p in path.read_text().split()]
        except OSError:
            return []

    # the event: a first run finished, so both workers are up and busy
    _wait(lambda: any(out.rglob("summary.json")) and len(children()) >= 2, "a finished run")
    workers = children()
    proc.kill()
    proc.wait(timeout=30)

    def alive(pid: int) -> bool:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            return False
        return state != "Z"  # a zombie is dead, waiting for PID 1 to reap it

    _wait(lambda: not any(alive(w) for w in workers), "the workers' death", limit=20)
    # (on the old code they ran on under PID 1 for over 40 s: the wait above fails)
    assert not any(alive(w) for w in workers)
