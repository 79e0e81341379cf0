"""A task from outside the project: the two-armed bandit of ``tests/plugins/habitbench_bandit``,
pip-installed into a throwaway ``--target`` directory (never into the venv, the project's files
untouched), registered by entry point ``habitbench.tasks: bandit``, and run by every driver:
``habitbench run``, ``gymnasium.make("habitbench/bandit-v0")`` and the ROS sim/decide pair.

Every driver runs in a subprocess whose ``PYTHONPATH`` is that directory, then this checkout."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from rosutil import RosMaster, requires_ros

from recording import topics as T

REPO = Path(__file__).resolve().parent.parent
PACKAGE = REPO / "tests" / "plugins" / "habitbench_bandit"


def _clean_env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}


def _path(site: Path | None) -> str:
    return os.pathsep.join([*([str(site)] if site else []), str(REPO)])


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    pkg = tmp_path_factory.mktemp("pkg") / "habitbench_bandit"
    shutil.copytree(PACKAGE, pkg)  # the build's leftovers (build/, *.egg-info) stay there
    target = tmp_path_factory.mktemp("site")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "-q",
            "--disable-pip-version-check",
            "--target",
            str(target),
            "--no-deps",
            "--no-build-isolation",
            str(pkg),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env=_clean_env(),
    )
    assert proc.returncode == 0, proc.stderr
    eps = list(target.glob("habitbench_bandit-*.dist-info/entry_points.txt"))
    assert eps and "bandit = habitbench_bandit:BanditTask" in eps[0].read_text()
    yield target


def _python(*args: str, cwd: Path, site: Path | None) -> subprocess.CompletedProcess[str]:
    env = {**_clean_env(), "PYTHONPATH": _path(site)}
    return subprocess.run(
        [sys.executable, *args], capture_output=True, text=True, cwd=cwd, timeout=300, env=env
    )


def _run(site: Path, out: Path, decisions: int, seed: int, controller: str = "mf") -> dict:
    proc = _python(
        "-m",
        "habitbench_cli",
        "run",
        "--task",
        "bandit",
        "--case",
        "reversal",
        "--controller",
        controller,
        "--decisions",
        str(decisions),
        "--seed",
        str(seed),
        "--no-progress",
        "--out",
        str(out),
        cwd=out.parent,
        site=site,
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads((out / "summary.json").read_text())


def test_the_bandit_is_unknown_without_its_package(tmp_path: Path) -> None:
    proc = _python(
        "-m",
        "habitbench_cli",
        "run",
        "--task",
        "bandit",
        "--decisions",
        "10",
        "--out",
        str(tmp_path / "run"),
        cwd=tmp_path,
        site=None,
    )
    assert proc.returncode == 2 and "unknown task 'bandit'" in proc.stderr, proc.stderr


def test_habitbench_run_reversal_summary_has_the_shift(site: Path, tmp_path: Path) -> None:
    summary = _run(site, tmp_path / "run", 200, 0)
    assert summary["decisions"] == 200 and summary["status"] == "ok"
    assert summary["spec"]["task"] == "bandit" and summary["spec"]["case"] == "reversal"
    assert summary["shift_decision"] == 100  # the case's first change is "the shift"
    for key in ("slope_before_shift", "slope_after_shift", "loss_at_shift"):
        assert isinstance(summary[key], float), key
    # mf learned the good arm (left) before the reversal, so it paid ~0.8 a pull, then ~0.2
    assert summary["slope_before_shift"] > 0.5 > summary["slope_after_shift"]
    assert summary["loss_at_shift"] > 0.2
    stats = summary["task_stats"]
    assert stats["pulls_left"] + stats["pulls_right"] == 200
    assert "blocks_pushed" not in summary  # nothing of the conveyor's


GYM_CHECK = """
import sys
import gymnasium as gym
from gymnasium.utils.env_checker import check_env
import habitbench

env = gym.make("habitbench/bandit-v0", case="reversal", max_decisions=150)
check_env(env.unwrapped)
assert env.action_space == gym.spaces.Discrete(2), env.action_space
obs, _ = env.reset(seed=int(sys.argv[1]))
rewards, good = [], []
for i in range(150):
    obs, reward, terminated, truncated, info = env.step(0)
    rewards.append(reward)
    good.append(info["good_arm"])
    assert not terminated and truncated == (i == 149)
print(repr(env.observation_space), obs.dtype, sum(rewards[:100]), sum(rewards[100:]),
      good.index(1))
"""


def test_gymnasium_make_bandit_passes_the_checker(site: Path, tmp_path: Path) -> None:
    proc = _python("-W", "error", "-c", GYM_CHECK, "4", cwd=tmp_path, site=site)
    assert proc.returncode == 0, proc.stderr
    space, dtype, before, after, reversal = proc.stdout.split()
    assert (space, dtype, reversal) == ("MultiDiscrete([1])", "uint8", "100")
    assert float(before) / 100 > 0.6 and float(after) / 50 < 0.4  # left pays 0.8, then 0.2


LATE = """
import importlib, sys
import gymnasium as gym
import habitbench

assert "habitbench/bandit-v0" not in gym.registry
sys.path.insert(0, sys.argv[1])  # the package "is installed" after habitbench was imported
importlib.invalidate_caches()
print(habitbench.register_envs())
gym.make("habitbench/bandit-v0").reset(seed=0)
"""


def test_a_task_installed_after_import_habitbench_is_added_by_register_envs(
    site: Path, tmp_path: Path
) -> None:
    proc = _python("-c", LATE, str(site), cwd=tmp_path, site=None)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "['habitbench/bandit-v0']"


@pytest.mark.ros
@requires_ros
def test_ros_lockstep_sim_and_decide_equal_the_headless_run(
    site: Path, ros_master: RosMaster, tmp_path: Path
) -> None:
    m, n, seed = ros_master, 200, 5
    m.env["PYTHONPATH"] = _path(site)
    sim = m.habitbench(
        "ros",
        "sim",
        "--task",
        "bandit",
        "--case",
        "reversal",
        "--mode",
        "lockstep",
        "--decisions",
        str(n),
        "--seed",
        str(seed),
        name="sim",
    )
    sim.wait_log("lockstep mode")
    # the sim parses the bandit's action names, not the conveyor's (refused: no step taken)
    pubs = [
        m.spawn(["rostopic", "pub", "-1", T.ACTION_CMD, *args], name=f"bad{i}")
        for i, args in enumerate([("std_msgs/String", "PA"), ("std_msgs/Int32", "0")])
    ]
    sim.wait_log("refused action 'PA'")
    sim.wait_log("expected std_msgs/String with left or right")  # the Int32's refusal
    assert "expected one of left, right" in sim.stderr
    assert all(p.wait(30) == 0 for p in pubs)
    decide = m.habitbench("ros", "decide", "--controller", "mf", "--seed", str(seed), name="decide")
    assert sim.wait(120) == 0, sim.stderr
    assert decide.wait(30) == 0, decide.stderr
    live = json.loads(sim.stdout.strip().splitlines()[-1])
    ref = _run(site, tmp_path / "headless", n, seed)
    assert live["decisions"] == n and live["status"] == "ok"
    assert live["cumulative_reward"] == ref["cumulative_reward"]  # lockstep: deterministic
    assert live["shift_decision"] == 100
    assert live["loss_at_shift"] == ref["loss_at_shift"]
    assert live["task_stats"] == ref["task_stats"]
    assert live["expert_share"] == {"mf": 1.0}
    decided = json.loads(decide.stdout.strip().splitlines()[-1])
    assert decided["status"] == "ok" and decided["decisions"] >= n


def test_the_recording_layer_names_no_task_topic(tmp_path: Path) -> None:
    """The architecture's topics (recording/) and the tasks' (their plugins) are apart: no
    module of recording/ imports a task, no task topic is in the topic table, and the live
    recorder, which does not know the sim's task, takes every installed task's topics
    (the two-step task's trials too, which the old table left out)."""
    import ast

    from ros1_bridge.live_record import LiveRecorder
    from tasks.registry import task_topics

    root = Path(__file__).resolve().parents[1] / "recording"
    for path in root.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                assert node.module not in {
                    "tasks.conveyor",
                    "tasks.two_step",
                    "tasks.lever_press",
                }, path
    every = task_topics(None)
    assert not set(T.TYPES) & set(every)
    assert every["/habitbench/blocks"] == "std_msgs/msg/UInt32MultiArray"
    assert every["/habitbench/two_step/trial"] == "std_msgs/msg/UInt32MultiArray"
    assert task_topics("lever-press") == {}
    recorder = LiveRecorder(object(), str(tmp_path / "live.bag"))
    assert set(recorder.types) == set(T.TYPES) | set(every)
