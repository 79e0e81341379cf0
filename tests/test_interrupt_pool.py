"""Ctrl-C during a parallel protocol: one line for the user, no traceback from the pool."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path


def test_sigint_during_a_two_job_protocol_prints_one_line_and_no_traceback(tmp_path: Path) -> None:
    out = tmp_path / "p"
    proc = subprocess.Popen(
        [sys.executable, "-m", "habitbench_cli", "paper", "--phases", "paper", "--seeds", "10"]
        + ["--decisions", "1500", "--jobs", "2", "--no-progress", "--out", str(out)],
        stderr=subprocess.PIPE,
        text=True,
    )
    # the event: a first run finished (both workers are then busy with later ones)
    deadline = time.monotonic() + 120
    while not any(out.rglob("summary.json")):
        assert proc.poll() is None, proc.communicate()[1]
        assert time.monotonic() < deadline, "no run finished in 120 s"
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "InvalidStateError" not in err, err
    assert err.strip().splitlines()[-1].startswith("habitbench: interrupted by SIGINT"), err
