"""The ROS bridge against a real rosmaster (a private one per test, on a free port).

Every wait is on a condition with a deadline (a log line, a file, a master registration).
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from rosutil import DEBIAN_PYTHON, PYTHON, RosMaster, requires_ros, wait_for

from habitbench.loop.metrics import summarize
from recording import RunRecord, read_run
from recording import topics as T
from tasks.conveyor import (
    BELT_ESTIMATE_TOPIC,
    BELT_SPEED_TOPIC,
    BLOCKS_TOPIC,
    CAMERA_INFO_TOPIC,
    IMAGE_TOPIC,
    JOINT_STATES_TOPIC,
)

pytestmark = [pytest.mark.ros, requires_ros]

SUMMARY_KEYS = (
    "decisions",
    "cumulative_reward",
    "slope_last15",
    "sim_time_s",
    "deciding_time_s",
    "planning_time_s",
    "expert_share",
    "blocks_pushed",
    "blocks_missed",
)


def summary_of(rec: RunRecord) -> dict:
    """habitbench.loop.metrics.summarize on what a bag holds, whoever recorded it."""
    planning = 0.0
    if "mb" in rec.cost_roles:
        col = rec.expert_cost[:, rec.cost_roles.index("mb")]
        planning = float(col[col > 0].sum())
    s = summarize(
        rec.rewards,
        rec.experts,
        rec.latencies,
        float(rec.clock_ns.max()) * 1e-9,
        tuple(rec.columns["blocks"][-1]),
        None,
        planning,
    )
    return {k: s[k] for k in SUMMARY_KEYS}


def headless(tmp: Path, controller: str, decisions: int, seed: int) -> tuple[dict, Path]:
    out = tmp / f"headless_{controller}"
    r = subprocess.run(
        [
            PYTHON,
            "-m",
            "habitbench_cli",
            "run",
            "--controller",
            controller,
            "--decisions",
            str(decisions),
            "--seed",
            str(seed),
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    return json.loads((out / "summary.json").read_text()), out / "run.bag"


def start_lockstep_pair(
    m: RosMaster,
    tmp: Path,
    controller: str,
    decisions: int,
    seed: int,
    *sim_args: str,
    decide_args: tuple[str, ...] = (),
):
    sim = m.habitbench(
        "ros",
        "sim",
        "--decisions",
        str(decisions),
        "--seed",
        str(seed),
        "--start-paused",
        *sim_args,
        name="sim",
    )
    sim.wait_log("lockstep mode")
    decide = m.habitbench(
        "ros",
        "decide",
        "--controller",
        controller,
        "--seed",
        str(seed),
        *decide_args,
        name="decide",
    )
    decide.wait_log("deciding")
    return sim, decide


def resume(m: RosMaster) -> None:
    r = m.run(["rosservice", "call", T.PAUSE_SERVICE, "data: false"], timeout_s=30)
    assert r.returncode == 0 and "resumed" in r.stdout, r.stdout + r.stderr


def test_lockstep_episode_over_topics_equals_headless_run_and_every_bag_agrees(
    ros_master, tmp_path
):
    """Sim + decide nodes complete an episode; the cumulative reward equals `habitbench run`
    (same seed and controller), and the runner's bag, the sim's bag, the decide node's bag
    and a `rosbag record -a` of the run all give the same summary."""
    # n < 100: `rosbag record` subscribes with a fixed queue of 100 messages a topic (rosbag's
    # recorder.cpp), so a lockstep burst longer than that is dropped in part whenever the
    # recorder falls behind (under load: 124 of 250 decisions once); below it nothing can be
    m, n, seed, controller = ros_master, 90, 3, "random"
    sim, decide = start_lockstep_pair(
        m,
        tmp_path,
        controller,
        n,
        seed,
        "--record",
        str(tmp_path / "sim.bag"),
        decide_args=("--record", str(tmp_path / "decide.bag")),
    )
    live = tmp_path / "live.bag"
    rec = m.spawn(["rosbag", "record", "-a", "-O", str(live)], name="rosbag_record")
    # rosbag record subscribes to topics as it discovers them: wait until it has them all
    topics = [
        T.DECISION,
        T.STATE,
        T.STEP,
        T.REWARD,
        T.ACTION,
        BLOCKS_TOPIC,
        BELT_SPEED_TOPIC,
        T.CLOCK,
        T.EXPERT,
        T.LATENCY,
        T.EXPERT_COST,
        T.PERCEPTION,
        T.RUN_INFO,
    ]
    wait_for(
        lambda: all(
            any(s.startswith("/record") for s in m.connected_subscribers(t)) for t in topics
        ),
        20.0,
        "rosbag record to connect to every topic",
    )
    resume(m)
    assert sim.wait(120) == 0, sim.stderr
    assert decide.wait(30) == 0, decide.stderr
    live_summary = json.loads(sim.stdout.strip().splitlines()[-1])
    rec.interrupt()
    assert rec.wait(30) == 0, rec.stderr
    wait_for(live.exists, 10.0, "rosbag record to close live.bag")

    ref, runner_bag = headless(tmp_path, controller, n, seed)
    assert live_summary["decisions"] == n
    assert live_summary["cumulative_reward"] == ref["cumulative_reward"]
    assert live_summary["blocks_pushed"] == ref["blocks_pushed"]
    assert set(live_summary["expert_share"]) == {"mf", "mb"}  # both experts decided
    expected = summary_of(read_run(runner_bag))
    assert expected["cumulative_reward"] == ref["cumulative_reward"]
    for bag in (tmp_path / "sim.bag", tmp_path / "decide.bag", live):
        got = read_run(bag)
        # every recording holds the whole run, joined by index (a lost message is named)
        assert got.complete and got.declared == n, (bag.name, got.problems, got.report())
        assert summary_of(got) == expected, bag.name
        assert got.actions == read_run(runner_bag).actions
    runner = read_run(runner_bag)
    sim_rec = read_run(tmp_path / "sim.bag")
    assert np.array_equal(sim_rec.clock_ns, runner.clock_ns)  # same sim instants, too
    live_rec = read_run(live)
    assert np.all(np.diff(live_rec.clock_ns) >= 0)
    assert "/rosout" in live_rec.extra_topics  # really a rosbag record -a bag
    # `habitbench analyze` reads both kinds alike, controller and case included
    analysis = pytest.importorskip("habitbench.analysis")
    want = analysis.read_record(runner_bag)
    for bag in (tmp_path / "sim.bag", live):
        got = analysis.read_record(bag)
        assert {k: got.summary[k] for k in SUMMARY_KEYS} == {
            k: want.summary[k] for k in SUMMARY_KEYS
        }
        assert (got.spec["controller"], got.spec["case"]) == (controller, "regular")


def test_rostopic_pub_pa_pushes_and_rostopic_echo_shows_reward(ros_master, tmp_path):
    """A person drives the sim from a shell; bad input is refused with a log line."""
    m = ros_master
    # at BS=110 spaces/s block 0 is in the arm's zone (5.5-6.5) at the push's midpoint
    sim = m.habitbench("ros", "sim", "--set", "task.belt_speed=110", name="sim")
    sim.wait_log("lockstep mode")
    echo_reward = m.spawn(["rostopic", "echo", "-n", "1", T.REWARD], name="echo_reward")
    echo_blocks = m.spawn(["rostopic", "echo", "-n", "1", BLOCKS_TOPIC], name="echo_blocks")
    wait_for(
        lambda: (
            len([s for s in m.subscribers(T.REWARD) if "rostopic" in s]) == 1
            and len([s for s in m.subscribers(BLOCKS_TOPIC) if "rostopic" in s]) == 1
        ),
        20.0,
        "rostopic echo to subscribe",
    )
    bad = {
        "refused action 'rm -rf /'": ["std_msgs/String", "rm -rf /"],
        "refused action 'pa'": ["std_msgs/String", "pa"],
        "refused a 'std_msgs/Int32' message": ["std_msgs/Int32", "2"],
    }
    pubs = [
        m.spawn(["rostopic", "pub", "-1", T.ACTION_CMD, *args], name=f"bad{i}")
        for i, args in enumerate(bad.values())
    ]  # in parallel: each takes ~3 s
    for log in bad:
        sim.wait_log(log)
    assert all(p.wait(30) == 0 for p in pubs)
    r = m.run(["rostopic", "pub", "-1", T.ACTION_CMD, "std_msgs/String", "PA"], timeout_s=30)
    assert r.returncode == 0, r.stderr
    assert echo_reward.wait(20) == 0
    assert echo_blocks.wait(20) == 0
    assert "data: 0.97" in echo_reward.stdout  # the push earned 1 - 0.03
    assert "data: [1, 0]" in echo_blocks.stdout  # one block pushed, none missed
    assert sim.p.poll() is None  # nothing above crashed it
    sim.interrupt()
    assert sim.wait(20) == 0
    summary = json.loads(sim.stdout.strip().splitlines()[-1])
    assert summary["decisions"] == 1 and summary["blocks_pushed"] == 1


def test_nodes_bind_to_loopback_only(ros_master, tmp_path):
    """With no ROS_IP/ROS_HOSTNAME, the nodes listen on 127.0.0.1 only."""
    from ros1_bridge.ros_env import listening_addresses

    m = ros_master
    m.env.pop("ROS_IP")
    sim = m.habitbench("ros", "sim", name="sim")
    sim.wait_log("bound to 127.0.0.1")
    wait_for(lambda: m.publishers(T.STATE), 20.0, "the sim to register")
    addrs = listening_addresses(sim.p.pid)
    assert addrs and all(a.startswith("127.") for a in addrs), addrs


@pytest.mark.parametrize("tool", ["rosbag info", "debian rosbag api"])
def test_official_rosbag_reads_runner_bags(tmp_path, tool):
    """`rosbag info` and Debian's `rosbag` Python API read `habitbench run` bags."""
    _, bag = headless(tmp_path, "mf", 40, 0)
    if tool == "rosbag info":
        r = subprocess.run(["rosbag", "info", str(bag)], capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        assert "std_msgs/Float64" in r.stdout and T.REWARD in r.stdout
        assert "40 msgs" in r.stdout
        return
    code = (
        "import rosbag, sys, json\n"
        "b = rosbag.Bag(sys.argv[1])\n"
        "info = b.get_type_and_topic_info().topics\n"
        "rewards = [m.data for _, m, _ in b.read_messages(topics=[sys.argv[2]])]\n"
        "print(json.dumps({'file': rosbag.__file__, 'n': len(rewards), 'sum': sum(rewards),"
        " 'type': info[sys.argv[2]].msg_type}))\n"
    )
    r = subprocess.run(
        [DEBIAN_PYTHON, "-c", code, str(bag), T.REWARD], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["file"].startswith("/usr/lib/python3/dist-packages/rosbag")
    assert out["n"] == 40 and out["type"] == "std_msgs/Float64"
    assert out["sum"] == pytest.approx(float(read_run(bag).rewards.sum()))


@pytest.mark.bullet
def test_bullet_backend_publishes_joint_states_camera_and_tracker(ros_master, tmp_path):
    """The PyBullet world over ROS: joint states, camera image + info when LC looks, belt
    tracker, all seen on the wire; lockstep still equals the headless run."""
    pytest.importorskip("pybullet")
    m, n = ros_master, 40
    sim = m.habitbench("ros", "sim", "--backend", "bullet", "--decisions", str(n), name="sim")
    sim.wait_log("lockstep mode")
    decide = m.habitbench(
        "ros", "decide", "--controller", "mf", "--record", str(tmp_path / "wire.bag"), name="decide"
    )
    assert sim.wait(120) == 0, sim.stderr
    assert decide.wait(30) == 0, decide.stderr
    out = tmp_path / "headless"
    r = subprocess.run(
        [
            PYTHON,
            "-m",
            "habitbench_cli",
            "run",
            "--backend",
            "bullet",
            "--decisions",
            str(n),
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    ref = read_run(out / "run.bag")
    wire = read_run(tmp_path / "wire.bag")
    assert wire.actions == ref.actions
    assert float(wire.rewards.sum()) == float(ref.rewards.sum())
    looks = ref.actions.count("LC")
    assert looks > 0
    # joint states at the driver's 125 Hz (one message per sample), the same on the wire
    assert wire.extra_topics[JOINT_STATES_TOPIC] == ref.extra_topics[JOINT_STATES_TOPIC] > 10 * n
    for topic, count in (
        (BELT_ESTIMATE_TOPIC, n),
        (IMAGE_TOPIC, looks),
        (CAMERA_INFO_TOPIC, looks),
    ):
        assert ref.extra_topics[topic] == count
        assert wire.extra_topics[topic] == count, topic


@pytest.mark.parametrize(
    ("mdp", "controller", "case"),
    [("episodic", "random", "extensive"), ("replication", "keramati", "moderate")],
)
def test_trial_based_task_over_ros_equals_headless(ros_master, tmp_path, mdp, controller, case):
    """Lever pressing in trials: in the episodic reading the sim marks terminal steps, the
    decide node learns them as terminal and starts afresh; in the replication's continuing
    MDP keramati takes the task's defaults (the tree, the replication's τ) from the sim's
    run_info, and the tree reads the food's value (−1 from trial 39, then 0) from the step
    signals; both exactly as the headless runner does."""
    m, n = ros_master, 400
    sim = m.habitbench(
        "ros",
        "sim",
        "--task",
        "lever-press",
        "--case",
        case,
        "--set",
        f"task.mdp={mdp}",
        "--decisions",
        str(n),
        name="sim",
    )
    sim.wait_log("lockstep mode")
    decide = m.habitbench("ros", "decide", "--controller", controller, name="decide")
    assert sim.wait(120) == 0, sim.stderr
    assert decide.wait(30) == 0, decide.stderr
    live = json.loads(sim.stdout.strip().splitlines()[-1])
    out = tmp_path / "headless"
    r = subprocess.run(
        [
            PYTHON,
            "-m",
            "habitbench_cli",
            "run",
            "--task",
            "lever-press",
            "--case",
            case,
            "--set",
            f"task.mdp={mdp}",
            "--controller",
            controller,
            "--decisions",
            str(n),
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    ref = json.loads((out / "summary.json").read_text())
    assert live["cumulative_reward"] == ref["cumulative_reward"] > 0
    assert live["expert_share"] == ref["expert_share"]


@pytest.mark.bullet
def test_rostopic_pub_pa_makes_the_pybullet_arm_push(ros_master, tmp_path):
    """A shell drives the PyBullet sim: 7 DN bring block 0 to C_a, then PA pushes it."""
    m = ros_master
    sim = m.habitbench("ros", "sim", "--backend", "bullet", name="sim")
    sim.wait_log("lockstep mode")
    echo_reward = m.spawn(["rostopic", "echo", "-n", "8", T.REWARD], name="echo_reward")
    wait_for(
        lambda: any("rostopic" in s for s in m.subscribers(T.REWARD)),
        20.0,
        "rostopic echo to subscribe",
    )
    # 7 × 98.48 ms of DN: block 0 is at 5.94 spaces (inside C_a) at the next PA's midpoint
    for action in ["DN"] * 7 + ["PA"]:
        r = m.run(["rostopic", "pub", "-1", T.ACTION_CMD, "std_msgs/String", action], timeout_s=30)
        assert r.returncode == 0, r.stderr
    assert echo_reward.wait(30) == 0
    assert echo_reward.stdout.count("data: 0.0") == 7
    assert "data: 0.97" in echo_reward.stdout  # the arm pushed the cube off the belt
    sim.interrupt()
    assert sim.wait(30) == 0
    summary = json.loads(sim.stdout.strip().splitlines()[-1])
    assert summary["decisions"] == 8 and summary["blocks_pushed"] == 1
