"""The ROS decide node refuses a non-finite reward on the reward topic, naming its sender,
learns nothing from it and stops (issue 12), on a real rosmaster."""

from __future__ import annotations

import pytest
from rosutil import requires_ros

from recording import topics as T

pytestmark = [pytest.mark.ros, requires_ros]


@pytest.mark.parametrize("value", [".nan", "-.inf"])
def test_decide_node_refuses_a_non_finite_reward_naming_the_publisher(ros_master, value):
    m = ros_master
    sim = m.habitbench("ros", "sim", "--decisions", "200000", name="sim")
    sim.wait_log("lockstep mode")
    decide = m.habitbench("ros", "decide", "--controller", "keramati", name="decide")
    decide.wait_log("deciding")
    bad = m.spawn(
        [
            "rostopic",
            "pub",
            "-1",
            "__name:=bad_reward",
            T.REWARD,
            "std_msgs/Float64",
            f"data: {value}",
        ],
        name="bad",
    )
    decide.wait_log("refused non-finite reward", timeout_s=60)
    assert decide.wait(60) != 0
    assert f"on {T.REWARD} from /bad_reward: nothing learned from it" in decide.stderr
    assert "non-finite action values" not in decide.stderr  # no expert was blamed
    bad.wait(30)
    sim.interrupt()
    sim.wait(30)
