#!/usr/bin/env python3
"""ROS bridge speed: prints one JSON object.

Starts a private ``rosmaster --core`` on a free port, then for each controller a lockstep
``habitbench ros sim`` and a ``habitbench ros decide`` node talking over loopback, and reads
the sim's own account of the run:

* ``decisions_per_s``: executed decisions per wall second, from the first action to the last
  (node start-up excluded); target >= 500/s on the reference backend;
* ``round_trip_ms``: per decision, from the sim publishing a state to the sim receiving the
  controller's action (mean, median, p99, max);
* ``sim_execute_ms``: per decision, the sim's own time to execute and publish (mean, median);
* ``headless_decisions_per_s``: the same run without ROS (``habitbench.loop.runner.Run``, bag
  included, start-up excluded), measured in the same invocation, and ``ros_over_headless``,
  the ratio of the two;
* ``decisions_per_s_with_record``: the ROS run again with ``--record`` on the sim node.

Usage: ``python benchmarks/ros_bridge.py [--decisions 3000] [--controllers mf,random]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import xmlrpc.client
from pathlib import Path

PY = sys.executable


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_master(uri: str, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            xmlrpc.client.ServerProxy(uri).getPid("/bench")
            return
        except OSError:
            if time.monotonic() > deadline:
                raise SystemExit(f"no rosmaster at {uri} after {timeout_s} s") from None
            time.sleep(0.05)


def ros_run(env: dict, controller: str, decisions: int, record: Path | None) -> dict:
    sim_cmd = [PY, "-m", "habitbench_cli", "ros", "sim", "--decisions", str(decisions)]
    if record is not None:
        sim_cmd += ["--record", str(record)]
    sim = subprocess.Popen(
        sim_cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    decide = subprocess.Popen(
        [PY, "-m", "habitbench_cli", "ros", "decide", "--controller", controller],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    out, err = sim.communicate(timeout=600)
    _, derr = decide.communicate(timeout=60)
    if sim.returncode or decide.returncode:
        raise SystemExit(f"nodes failed:\n{err[-2000:]}\n{derr[-2000:]}")
    return json.loads(out.strip().splitlines()[-1])


def headless(controller: str, decisions: int, tmp: Path) -> tuple[float, dict]:
    """The same run without ROS, in this process: wall time of the decision loop (bag
    included), start-up excluded, like the ROS figure."""
    from habitbench.loop.runner import Run, RunSpec, prepare_output

    runner = Run(RunSpec(controller=controller, decisions=decisions))
    out = prepare_output(tmp / f"headless_{controller}")
    t0 = time.perf_counter()
    summary = runner.execute(out)
    return time.perf_counter() - t0, summary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--decisions", type=int, default=3000)
    ap.add_argument("--controllers", default="mf,random")
    args = ap.parse_args()
    if not shutil.which("rosmaster"):
        raise SystemExit("rosmaster not found: apt-get install ros-core python3-rospy ...")
    port = free_port()
    uri = f"http://127.0.0.1:{port}"
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        env = {
            **os.environ,
            "ROS_MASTER_URI": uri,
            "ROS_IP": "127.0.0.1",
            "ROS_HOME": str(tmp),
            "ROS_LOG_DIR": str(tmp),
        }
        master = subprocess.Popen(
            ["rosmaster", "--core", "-p", str(port)],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            wait_master(uri)
            results = {}
            for controller in args.controllers.split(","):
                live = ros_run(env, controller, args.decisions, None)
                recorded = ros_run(env, controller, args.decisions, tmp / f"{controller}.bag")
                wall, ref = headless(controller, args.decisions, tmp)
                results[controller] = {
                    "decisions": live["decisions"],
                    "decisions_per_s": round(live["decisions_per_s"], 1),
                    "round_trip_ms": {k: round(v, 3) for k, v in live["round_trip_ms"].items()},
                    "sim_execute_ms": {k: round(v, 3) for k, v in live["execute_ms"].items()},
                    "decisions_per_s_with_record": round(recorded["decisions_per_s"], 1),
                    "headless_decisions_per_s": round(args.decisions / wall, 1),
                    "headless_note": "Run.execute in-process (bag included), start-up excluded",
                    "ros_over_headless": round(live["decisions_per_s"] * wall / args.decisions, 3),
                    "same_cumulative_reward_as_headless": live["cumulative_reward"]
                    == ref["cumulative_reward"],
                }
        finally:
            master.terminate()
            master.wait(10)
    print(
        json.dumps(
            {
                "benchmark": "ros_bridge",
                "mode": "lockstep",
                "backend": "reference",
                "transport": "TCPROS over loopback (127.0.0.1)",
                "machine": {
                    "cpu": platform.processor() or platform.machine(),
                    "cores": os.cpu_count(),
                    "python": platform.python_version(),
                    "load_average_1min": round(os.getloadavg()[0], 2),
                },
                "target_decisions_per_s": 500,
                "results": results,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
