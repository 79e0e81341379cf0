"""The conveyor's change cases over ROS (issue 12): the sim node runs the same Episode, so a
lockstep run of a change case equals the headless run and changes at the declared decision,
on a real rosmaster."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
from rosutil import PYTHON, requires_ros

from recording import read_run

pytestmark = [pytest.mark.ros, requires_ros]

N, SHIFT, SEED = 90, 40, 1


@pytest.mark.parametrize("case", ["devaluation", "camera-shift"])
def test_change_case_over_ros_equals_headless_and_changes_at_its_decision(
    ros_master, tmp_path, case
):
    m = ros_master
    common = ["--case", case, "--set", f"task.shift_decision={SHIFT}"]
    sim = m.habitbench(
        "ros",
        "sim",
        "--decisions",
        str(N),
        "--seed",
        str(SEED),
        *common,
        "--record",
        str(tmp_path / "sim.bag"),
        name="sim",
    )
    sim.wait_log("lockstep mode")
    decide = m.habitbench("ros", "decide", "--controller", "mf", "--seed", str(SEED), name="decide")
    assert sim.wait(120) == 0, sim.stderr
    assert decide.wait(30) == 0, decide.stderr
    live = json.loads(sim.stdout.strip().splitlines()[-1])
    out = tmp_path / "headless"
    r = subprocess.run(
        [PYTHON, "-m", "habitbench_cli", "run", "--controller", "mf", "--decisions", str(N)]
        + ["--seed", str(SEED), *common, "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    ref = json.loads((out / "summary.json").read_text())
    assert live["shift_decision"] == ref["shift_decision"] == SHIFT
    assert live["cumulative_reward"] == ref["cumulative_reward"]
    got, want = read_run(tmp_path / "sim.bag"), read_run(out / "run.bag")
    assert got.actions == want.actions
    np.testing.assert_array_equal(got.rewards, want.rewards)
    assert got.states == want.states  # what the robot perceived, decision by decision
    if case == "devaluation":
        rewards = np.round(got.rewards, 9)
        assert set(rewards[:SHIFT]) <= {0.0, -0.03, 0.97}
        assert set(rewards[SHIFT:]) <= {0.0, -0.03, -1.03}
        assert 0.97 in rewards[:SHIFT] and -1.03 in rewards[SHIFT:]
