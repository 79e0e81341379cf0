"""Realtime mode, resets, and faults (master crash, controller crash) on a real rosmaster."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from rosutil import requires_ros, wait_for

from recording import read_run
from recording import topics as T

pytestmark = [pytest.mark.ros, requires_ros]


def last_json(text: str) -> dict:
    return json.loads(text.strip().splitlines()[-1])


def echo_n(m, topic: str, n: int, name: str):
    """`rostopic echo -n N TOPIC`, started and connected (returns the process)."""
    p = m.spawn(["rostopic", "echo", "-n", str(n), topic], name=name)
    wait_for(
        lambda: any("rostopic" in s for s in m.connected_subscribers(topic)),
        20.0,
        f"rostopic echo to connect to {topic}",
    )
    return p


def test_realtime_reset_keeps_clock_monotonic_and_charges_real_time(ros_master, tmp_path):
    m = ros_master
    sim = m.habitbench(
        "ros",
        "sim",
        "--mode",
        "realtime",
        "--rate",
        "4",
        "--decisions",
        "200",
        "--record",
        str(tmp_path / "sim.bag"),
        name="sim",
    )
    sim.wait_log("realtime mode")
    decide = m.habitbench(
        "ros",
        "decide",
        "--controller",
        "mf",
        "--record",
        str(tmp_path / "decide.bag"),
        name="decide",
    )
    decide.wait_log("deciding")
    progress = echo_n(m, T.REWARD, 2, "echo_reward")
    assert progress.wait(30) == 0  # the run is under way
    r = m.run(["rosservice", "call", T.RESET_SERVICE], timeout_s=30)
    assert r.returncode == 0 and "success: True" in r.stdout, r.stdout + r.stderr
    assert "episode 1 started" in r.stdout
    sim.wait_log("the controller's action for the old episode was dropped")
    assert sim.wait(60) == 0, sim.stderr
    assert decide.wait(30) == 0, decide.stderr
    summary = last_json(sim.stdout)
    assert summary["decisions"] == 200 and summary["episodes"] == 2
    assert summary["queued_max"] == 0  # the controller never got an action ahead
    wire = read_run(tmp_path / "decide.bag")  # /clock as it came over the wire
    assert len(wire.clock_ns) > 200 and np.all(np.diff(wire.clock_ns) >= 0)
    rec = read_run(tmp_path / "sim.bag")
    assert np.all(np.diff(rec.clock_ns) >= 0)
    # realtime charges the time that really passed before each action, never zero
    assert np.all(rec.latencies > 0)
    # ... and the controller reported its real (wall-clock) latency, not the modelled 4 us
    assert np.all(wire.latencies != 4e-6)


def test_master_killed_and_restarted_mid_run(ros_master, tmp_path):
    m = ros_master
    sim = m.habitbench(
        "ros",
        "sim",
        "--mode",
        "realtime",
        "--rate",
        "2",
        "--decisions",
        "100",
        "--record",
        str(tmp_path / "sim.bag"),
        name="sim",
    )
    sim.wait_log("realtime mode")
    decide = m.habitbench("ros", "decide", "--controller", "mf", name="decide")
    decide.wait_log("deciding")
    m.kill()
    sim.wait_log("lost the ROS master")
    decide.wait_log("lost the ROS master")
    m.start()  # same port, empty registry
    sim.wait_log("ROS master back")
    decide.wait_log("ROS master back")
    # the new master knows the sim again: a new subscriber finds it
    echo = echo_n(m, T.REWARD, 1, "echo_after_restart")
    assert echo.wait(30) == 0 and "data:" in echo.stdout
    assert sim.wait(60) == 0, sim.stderr
    assert decide.wait(30) == 0, decide.stderr
    assert last_json(sim.stdout)["decisions"] == 100
    assert read_run(tmp_path / "sim.bag").decisions == 100


def test_master_gone_for_good_stops_cleanly_with_bag_closed(ros_master, tmp_path):
    """The master gone for good: the sim exits with a failure status, the bag closed and
    naming its early stop (the master coming back is the test above)."""
    m = ros_master
    bag = tmp_path / "sim.bag"
    sim = m.habitbench("ros", "sim", "--master-timeout", "1", "--record", str(bag), name="sim")
    sim.wait_log("lockstep mode")
    r = m.run(["rostopic", "pub", "-1", T.ACTION_CMD, "std_msgs/String", "LC"], timeout_s=30)
    assert r.returncode == 0, r.stderr
    m.kill()
    sim.wait_log("lost the ROS master")
    assert sim.wait(30) == 1  # a run that could not finish: failure status, clean exit
    assert "gone for more than 1 s" in sim.stderr and "bag closed" in sim.stderr
    assert "Traceback" not in sim.stderr
    rec = read_run(bag)
    assert rec.actions == ["LC"]
    # the bag names its early stop (issue 13: never a silent partial run)
    assert rec.decisions == 1 and rec.status == "stopped"
    assert any("ROS master gone" in p for p in rec.problems), rec.problems
    summary = json.loads(sim.stdout.strip().splitlines()[-1])
    assert summary["decisions"] == 1


def test_controller_dies_lockstep_sim_waits_then_continues(ros_master, tmp_path):
    m = ros_master
    sim = m.habitbench("ros", "sim", "--decisions", "200000", name="sim")
    sim.wait_log("lockstep mode")
    decide = m.habitbench("ros", "decide", "--controller", "mf", name="decide")
    decide.wait_log("deciding")
    assert echo_n(m, T.REWARD, 1, "echo_reward").wait(30) == 0  # it has acted
    decide.kill()  # SIGKILL: no goodbye
    sim.wait_log("waiting for the next action")
    held = re.search(r"clock held at ([0-9.]+) s", sim.stderr)
    assert held and float(held.group(1)) > 0
    again = m.habitbench("ros", "decide", "--controller", "mf", "--decisions", "20", name="decide2")
    assert again.wait(60) == 0, again.stderr
    sim.interrupt()
    assert sim.wait(30) == 0, sim.stderr
    assert sim.stderr.count("publisher(s) connected") >= 2  # the second controller drove it


def test_controller_dies_realtime_clock_keeps_running(ros_master, tmp_path):
    m = ros_master
    sim = m.habitbench(
        "ros",
        "sim",
        "--mode",
        "realtime",
        "--rate",
        "2",
        "--record",
        str(tmp_path / "sim.bag"),
        name="sim",
    )
    sim.wait_log("realtime mode")
    decide = m.habitbench("ros", "decide", "--controller", "mf", name="decide")
    decide.wait_log("deciding")
    assert echo_n(m, T.REWARD, 1, "echo_reward").wait(30) == 0  # it has acted
    decide.kill()
    sim.wait_log("the belt and the clock keep running")
    clock = echo_n(m, T.CLOCK, 3, "echo_clock")
    assert clock.wait(30) == 0
    stamps = [
        (int(a), int(b))
        for a, b in re.findall(r"^\s*secs:\s*(\d+)\s*\n\s*nsecs:\s*(\d+)", clock.stdout, re.M)
    ]
    assert len(stamps) == 3 and stamps == sorted(stamps) and stamps[0] < stamps[-1]
    sim.interrupt()
    assert sim.wait(30) == 0
    rec = read_run(tmp_path / "sim.bag")
    assert rec.clock_ns.max() > rec.decision_times_ns.max()  # time ran on after the last action
