"""ROS stays closed and recovers (issue 13), on a real rosmaster: an empty ROS_HOSTNAME binds
loopback; a decide node killed with ``kill -9`` leaves a sim that a new node joins at once;
the joiner's deciding share is of the time it saw; a SIGKILLed recorder's bag is named, not
read into numbers."""

from __future__ import annotations

import numpy as np
import pytest
from rosutil import requires_ros, wait_for

from habitbench.analysis.runs import read_record
from recording import BagError, IncompleteBag, read_run
from recording import topics as T

pytestmark = [pytest.mark.ros, requires_ros]


def test_an_empty_ros_hostname_is_unset_and_the_log_says_what_is_bound(ros_master):
    """``ROS_HOSTNAME=`` (set, empty) and no ROS_IP: rospy used to bind every interface and
    advertise the machine's name while the sim logged 127.0.0.1."""
    from ros1_bridge.ros_env import listening_addresses

    m = ros_master
    m.env.pop("ROS_IP", None)
    m.env["ROS_HOSTNAME"] = ""
    sim = m.habitbench("ros", "sim", name="sim")
    sim.wait_log("lockstep mode")
    wait_for(lambda: m.publishers(T.STATE), 20.0, "the sim to register")
    addrs = listening_addresses(sim.p.pid)
    assert addrs and all(a.startswith("127.") for a in addrs), addrs
    line = next(ln for ln in sim.stderr.splitlines() if "bound to" in ln)
    assert all(a in line for a in addrs), (line, addrs)  # the sockets, not the intent
    import xmlrpc.client

    code, _, uri = xmlrpc.client.ServerProxy(m.uri).lookupNode("/test", "/habitbench_sim")
    assert code == 1 and uri.startswith("http://127.0.0.1:"), uri  # advertised: loopback


def test_a_decide_node_killed_with_kill_9_leaves_a_sim_a_new_node_joins(ros_master, tmp_path):
    """The dead node (it recorded, so it subscribed to every topic) stays registered at the
    master; the new node used to wait for it to connect and fail after --connect-timeout."""
    m = ros_master
    sim = m.habitbench("ros", "sim", "--record", str(tmp_path / "sim.bag"), name="sim")
    sim.wait_log("lockstep mode")
    first = m.habitbench(
        "ros", "decide", "--controller", "mf", "--record", str(tmp_path / "a.bag"), name="a"
    )
    first.wait_log("deciding")
    echo = m.spawn(["rostopic", "echo", "-n", "3", T.REWARD], name="echo")
    assert echo.wait(30) == 0  # it has acted
    first.kill()  # SIGKILL: no goodbye, no unregistering, its bag never closed
    assert any("habitbench_decide" in n for n in m.subscribers(T.EXPERT))  # still registered
    second = m.habitbench(
        "ros",
        "decide",
        "--controller",
        "mf",
        "--seed",
        "1",
        "--decisions",
        "30",
        "--connect-timeout",
        "15",
        "--record",
        str(tmp_path / "b.bag"),
        name="b",
    )
    assert second.wait(60) == 0, second.stderr
    assert "does not answer (dead)" in second.stderr
    sim.interrupt()
    assert sim.wait(30) == 0, sim.stderr
    # the sim's bag: two controllers in turn, named, never a traceback or a silent row
    rec = read_run(tmp_path / "sim.bag")
    assert any("2 nodes drove the sim in turn" in p for p in rec.problems), rec.problems
    with pytest.raises(IncompleteBag, match="mixed controllers"):
        read_record(tmp_path / "sim.bag")
    # the killed recorder's bag: never closed, named as unreadable
    with pytest.raises(BagError, match="unreadable|no such bag|not a habitbench run"):
        read_run(tmp_path / "a.bag")
    # the joiner's bag begins mid-run: named; included on request, its deciding share is a
    # share of the sim time it saw, not of the whole run's
    joined = read_run(tmp_path / "b.bag")
    first_index = int(joined.indices[0])
    assert first_index >= 3 and joined.gaps[0] == (0, first_index - 1)
    with pytest.raises(IncompleteBag):
        read_record(tmp_path / "b.bag")
    r = read_record(tmp_path / "b.bag", include_incomplete=True)
    # it stopped before the sim did: no end record, its last /clock ends what it saw
    end_ns = joined.end_clock_ns if joined.end_clock_ns is not None else joined.clock_ns.max()
    seen_s = (int(end_ns) - joined.start_ns) * 1e-9
    assert joined.start_ns > 0
    assert r.summary["deciding_share"] == pytest.approx(joined.latencies.sum() / seen_s)
    sim_rec = read_run(tmp_path / "sim.bag")
    rows = np.isin(sim_rec.indices, joined.indices)
    np.testing.assert_array_equal(sim_rec.latencies[rows], joined.latencies)
