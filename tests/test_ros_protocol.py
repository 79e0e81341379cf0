"""The bridge's pure-Python half (no ROS needed): what the action topic accepts, how
messages from independently ordered topics are paired, the monotonic clock, and the
bridge's behaviour when ROS is not installed."""

from __future__ import annotations

import subprocess
import sys
import threading

import pytest

from ros1_bridge.protocol import (
    STEP_KIND_RESET,
    STEP_KIND_STEP,
    ActionQueue,
    MonotonicClock,
    PerCallerFifo,
    TransitionAssembler,
    decode_step,
    encode_step,
    parse_action,
)


@pytest.mark.parametrize("text, expected", [("DN", 0), ("LC", 1), ("PA", 2)])
def test_the_three_actions_are_accepted(text, expected):
    assert parse_action(text) == expected


@pytest.mark.parametrize(
    "text",
    [
        "pa",
        " PA",
        "PA\n",
        "2",
        "",
        "PA; rm -rf /",
        "__import__('os')",
        "../../etc/passwd",
        None,
        2,
        b"PA",
    ],
)
def test_anything_else_is_refused(text):
    assert parse_action(text) is None


def test_action_queue_is_fifo_bounded_and_events_come_first():
    q = ActionQueue(2)
    assert q.offer(2, "/a") and q.offer(0, "/b")
    assert not q.offer(1, "/c") and q.refused == 1  # full: refused, not queued
    q.post("reset", "r")
    assert q.take(0.0) == ("reset", "r")
    kind, (action, caller, _) = q.take(0.0)
    assert (kind, action, caller) == ("action", 2, "/a")
    assert q.take(0.0, accept_actions=False) is None  # paused: actions wait
    assert q.take(0.0)[1][0] == 0
    assert q.take(0.01) is None


def test_clearing_the_queue_returns_the_dropped_actions_with_their_senders():
    q = ActionQueue(4)
    q.offer(1, "/ctl")
    q.offer(2, "/shell")
    assert [(a, c) for a, c, _ in q.clear()] == [(1, "/ctl"), (2, "/shell")]
    assert len(q) == 0 and q.take(0.0) is None


def test_per_caller_fifo_keeps_a_bounded_backlog_per_node():
    f = PerCallerFifo()
    for i in range(PerCallerFifo.MAX_PER_CALLER + 10):
        f.put("/flood", i)
    assert f.take("/flood", 0.0) == 10  # the oldest were let go


def test_per_caller_fifo_pairs_by_order_per_node_and_waits_with_a_deadline():
    f = PerCallerFifo()
    f.put("/ctl", 1.0)
    f.put("/other", 9.0)
    f.put("/ctl", 2.0)
    assert f.take("/ctl", 0.0) == 1.0 and f.take("/ctl", 0.0) == 2.0
    assert f.take("/ctl", 0.01) is None
    threading.Timer(0.05, f.put, ("/ctl", 3.0)).start()
    assert f.take("/ctl", 5.0) == 3.0  # woken by the put, well before the deadline


def marker(kind, episode=0, decision=0, terminal=False, signals=None):
    return encode_step(kind, episode, decision, terminal, signals or {})


def test_step_marker_round_trip_and_rejects_foreign_arrays():
    data, label = marker(STEP_KIND_STEP, 2, 7, True, {"belt_innovation": 0.5})
    assert label == "kind,episode,decision,terminal,belt_innovation"
    assert decode_step(data, label) == (STEP_KIND_STEP, 2, 7, True, {"belt_innovation": 0.5})
    with pytest.raises(ValueError):
        decode_step([1.0, 2.0], "speed,variance")
    with pytest.raises(ValueError):
        decode_step([5.0, 0, 0, 0], "kind,episode,decision,terminal")


def test_assembler_rebuilds_transitions_whatever_the_interleaving_across_topics():
    a = TransitionAssembler()
    # the sim sent: start(s0); step(r=0, s1); step(r=0.97, s2); reset(s3); step(-0.03, s4)
    # they arrive grouped by topic, out of the sim's order
    for s in (b"s0", b"s1", b"s2"):
        a.add_state(s)
    assert a.pop() is None  # no marker yet: nothing is known
    a.add_marker(*marker(STEP_KIND_RESET))
    first = a.pop()
    assert first.is_reset and first.state == b"s0"
    a.add_marker(*marker(STEP_KIND_STEP, 0, 1))
    a.add_marker(*marker(STEP_KIND_STEP, 0, 2))
    assert a.pop() is None  # the reward of step 1 has not arrived
    a.add_reward(0.0)
    a.add_reward(0.97)
    t1, t2 = a.pop(), a.pop()
    assert (t1.state, t1.reward, t2.state, t2.reward) == (b"s1", 0.0, b"s2", 0.97)
    a.add_reward(-0.03)  # arrives before the reset that precedes it in the sim
    a.add_marker(*marker(STEP_KIND_RESET, 1, 0))
    a.add_marker(*marker(STEP_KIND_STEP, 1, 1))
    a.add_state(b"s3")
    a.add_state(b"s4")
    t3, t4 = a.pop(), a.pop()
    assert t3.is_reset and t3.state == b"s3" and t3.episode == 1
    assert (t4.state, t4.reward) == (b"s4", -0.03)
    assert a.pop() is None and a.pending() == (0, 0, 0)


def test_assembler_joining_a_running_sim_starts_from_the_latched_state():
    a = TransitionAssembler()
    a.add_marker(*marker(STEP_KIND_STEP, 0, 41))  # latched: the last step before we joined
    a.add_state(b"s41")
    t = a.pop()
    assert t.is_reset and t.state == b"s41"


def test_assembler_without_markers_pairs_reward_and_state():
    a = TransitionAssembler(use_markers=False)
    a.add_state(b"s0")
    assert a.pop().is_reset
    a.add_state(b"s1")
    assert a.pop() is None
    a.add_reward(1.0)
    t = a.pop()
    assert (t.state, t.reward) == (b"s1", 1.0)


def test_clock_never_goes_backwards_across_resets():
    c = MonotonicClock()
    assert c.at(0) == 0 and c.at(500) == 500
    c.on_reset(task_ns_before=500, task_ns_after=0)
    assert c.at(0) == 500 and c.at(100) == 600
    c.on_reset(task_ns_before=100)
    assert c.at(0) == 600
    assert c.at(-5) == 600  # a rounding below the last instant is published at it


def test_without_ros_the_bridge_imports_and_the_nodes_say_what_to_install(tmp_path):
    """Hide rospy and its message packages: importing works, using a node gives one line."""
    blocker = tmp_path / "sitecustomize.py"
    blocker.write_text(
        "import sys\n"
        "for name in ('rospy', 'rosgraph', 'rosgraph_msgs', 'std_msgs', 'sensor_msgs',"
        " 'std_srvs', 'rosbag'):\n"
        "    sys.modules[name] = None\n"
    )
    env = {"PYTHONPATH": str(tmp_path), "PATH": "/usr/bin:/bin"}
    code = (
        "import ros1_bridge, recording, ros1_bridge.protocol, recording.topics, "
        "habitbench_cli.commands.ros, habitbench.loop.runner; print('ok')"
    )
    r = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60
    )
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr
    for node in (["sim"], ["decide", "--controller", "mf"]):
        r = subprocess.run(
            [sys.executable, "-m", "habitbench_cli", "ros", *node],
            capture_output=True,
            text=True,
            env=env,
            timeout=60,
        )
        assert r.returncode == 2, r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1, r.stderr
        assert lines[0].startswith("habitbench: error: the ROS bridge needs ROS 1")
        assert "apt-get install" in lines[0] and "python3-rospy" in lines[0]
        assert "ros-core" in lines[0]


@pytest.mark.parametrize(
    "args, words",
    [
        (["sim", "--set", "mf.alpha=0.1"], "only task.* settings"),
        (["sim", "--set", "task.belt_speed=-1"], "belt_speed"),
        (["sim", "--record", "/nonexistent/dir/x.bag"], "no directory"),
        (["sim", "--case", "nope"], "no case 'nope'"),
        (["decide", "--controller", "nope"], "nope"),
        (["decide", "--set", "task.belt_speed=9"], "setting of the sim node"),
        (["decide", "--set", "alpha=2"], "alpha"),
    ],
)
def test_bad_node_options_are_one_line_errors_before_any_ros(args, words, tmp_path):
    env = {"PATH": "/usr/bin:/bin", "ROS_MASTER_URI": "http://127.0.0.1:9"}  # no master
    r = subprocess.run(
        [sys.executable, "-m", "habitbench_cli", "ros", *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
        cwd=tmp_path,
    )
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("habitbench: error:"), r.stderr
    assert words in lines[0]


def test_existing_record_file_is_never_overwritten(tmp_path):
    bag = tmp_path / "old.bag"
    bag.write_bytes(b"precious")
    r = subprocess.run(
        [sys.executable, "-m", "habitbench_cli", "ros", "sim", "--record", str(bag)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and "exists" in r.stderr
    assert bag.read_bytes() == b"precious"
