"""What RViz needs from the live sim: ``robot_description``, joint states that
``robot_state_publisher`` turns into TF, and markers for the belt, zones and cubes.

Against a real rosmaster and Debian's ``robot_state_publisher``; every wait is on an event
(a log line, a subscription, a process exiting).
"""

from __future__ import annotations

import json
import shutil

import pytest
import yaml
from rosutil import requires_ros, wait_for

from habitbench.loop.episode import Episode
from habitbench.loop.render import scene_of
from recording import read_run
from recording import topics as T
from tasks.conveyor import JOINT_STATES_TOPIC

RSP = (
    shutil.which("robot_state_publisher") or "/usr/lib/robot_state_publisher/robot_state_publisher"
)
MOVING_LINKS = {
    "shoulder_link",
    "upper_arm_link",
    "forearm_link",
    "wrist_1_link",
    "wrist_2_link",
    "wrist_3_link",
}
FIXED_LINKS = {"tool0", "pusher"}

pytestmark = [
    pytest.mark.ros,
    requires_ros,
    pytest.mark.skipif(not shutil.which(RSP), reason="Debian ros-robot-state-publisher missing"),
]


def _docs(text: str) -> list[dict]:
    """The messages ``rostopic echo`` printed (YAML documents separated by ``---``)."""
    return [d for d in yaml.safe_load_all(text) if d]


def _complete_docs(text: str) -> list[dict]:
    """The messages printed in full so far: ``rostopic echo`` ends each with ``---``, so
    what follows the last separator may be a message still being written."""
    head, sep, _ = text.rpartition("\n---")
    return _docs(head + sep) if sep else []


def test_bullet_sim_gives_rviz_the_arm_tf_and_one_marker_per_cube(ros_master, tmp_path):
    m, n, seed = ros_master, 40, 3
    bag = tmp_path / "sim.bag"
    sim = m.habitbench(
        "ros",
        "sim",
        "--backend",
        "bullet",
        "--seed",
        str(seed),
        "--start-paused",
        "--record",
        str(bag),
        name="sim",
    )
    sim.wait_log("set /robot_description", timeout_s=60)
    sim.wait_log("lockstep mode", timeout_s=60)
    rsp = m.spawn([RSP], name="robot_state_publisher")
    wait_for(
        lambda: "/robot_state_publisher" in m.subscribers(JOINT_STATES_TOPIC),
        20.0,
        "robot_state_publisher to subscribe to /joint_states",
    )
    echo_tf = m.spawn(["rostopic", "echo", "-n", "1", "/tf"], name="echo_tf")
    echo_static = m.spawn(["rostopic", "echo", "-n", "1", "/tf_static"], name="echo_static")
    echo_markers = m.spawn(["rostopic", "echo", T.MARKERS], name="echo_markers")
    echo_records = m.spawn(["rostopic", "echo", "-n", str(n), T.DECISION], name="echo_records")
    wait_for(
        lambda: (
            any("rostopic" in s for s in m.connected_subscribers("/tf"))
            and any("rostopic" in s for s in m.connected_subscribers(T.MARKERS))
            and any("rostopic" in s for s in m.connected_subscribers(T.DECISION))
        ),
        20.0,
        "rostopic echo to connect to /tf, the markers and the decision records",
    )
    decide = m.habitbench(
        "ros",
        "decide",
        "--controller",
        "random",
        "--seed",
        str(seed),
        "--decisions",
        str(n),
        name="decide",
    )
    decide.wait_log("deciding", timeout_s=60)
    r = m.run(["rosservice", "call", T.PAUSE_SERVICE, "data: false"], timeout_s=30)
    assert r.returncode == 0, r.stdout + r.stderr
    assert echo_tf.wait(60) == 0, echo_tf.stderr
    assert echo_static.wait(60) == 0, echo_static.stderr
    assert decide.wait(120) == 0, decide.stderr
    assert echo_records.wait(60) == 0, echo_records.stderr

    # TF: the UR5's link frames, from the URDF the sim set and its joint states
    tf = _docs(echo_tf.stdout)[0]
    moving = {t["child_frame_id"] for t in tf["transforms"]}
    assert moving >= MOVING_LINKS, moving
    static = {t["child_frame_id"] for t in _docs(echo_static.stdout)[0]["transforms"]}
    assert static >= FIXED_LINKS, static
    assert rsp.p.poll() is None  # it accepted the URDF

    # markers: the world after decision n, which the sim shows while it waits for the next
    # action; rebuilt from the decision records it published (then checked against its bag)
    records = [json.loads(doc["data"]) for doc in _docs(echo_records.stdout)]
    assert [r["i"] for r in records] == list(range(n))
    world = Episode("conveyor", "bullet", "regular", {}, seed, n, images=False)
    try:
        world.begin()
        for r in records:
            world.step(world.actions.index(r["action"]), float(r["latency"]))
        expected = sorted(c[0] for c in scene_of(world.task).cubes)
    finally:
        world.close()
    assert len(expected) > 0

    def cube_xs(markers: list[dict]) -> list[float]:
        return sorted(mk["pose"]["position"]["x"] for mk in markers if mk["ns"] == "cubes")

    def last_markers() -> list[dict]:
        docs = _complete_docs(echo_markers.stdout)
        return docs[-1]["markers"] if docs else []

    # the sim, idle, publishes the world the rate limit held back; wait until rostopic echo
    # has printed it: the event is the final world arriving, not a count of messages
    try:
        wait_for(
            lambda: cube_xs(last_markers()) == pytest.approx(expected, abs=1e-6),
            30.0,
            "rostopic echo to print the markers of the world after the last decision",
        )
    except AssertionError as exc:
        raise AssertionError(
            f"{exc}: last printed cubes at x={cube_xs(last_markers())}, expected {expected}"
        ) from None
    echo_markers.interrupt()
    echo_markers.wait(20)
    sim.interrupt()
    assert sim.wait(60) == 0, sim.stderr
    rec = read_run(bag)
    assert rec.decisions == n
    assert rec.actions == [r["action"] for r in records]
    last = last_markers()
    assert {mk["ns"] for mk in last} >= {"belt", "zones", "cubes"}
    assert len(cube_xs(last)) == len(expected)  # one marker per cube on the belt
    assert all(mk["header"]["frame_id"] == "base_link" for mk in last)
