"""Pictures: ``env.render()`` on every backend, and ``habitbench render`` of a recorded run."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys

import gymnasium as gym
import imageio.v2 as iio2
import imageio.v3 as iio
import numpy as np
import pytest

import habitbench  # noqa: F401  (registers the env ids)
from habitbench.loop.gym_env import ENV_ID, TaskEnv, env_id
from habitbench_cli import main as cli

DN, LC, PA = 0, 1, 2


def _diff(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a.astype(np.int16) - b.astype(np.int16)).mean())


def test_bullet_render_is_an_rgb_frame_that_changes_when_the_arm_sweeps():
    env = gym.make(ENV_ID, backend="bullet", render_mode="rgb_array", render_size=(160, 112))
    try:
        env.reset(seed=0)
        before = env.render()
        assert before.shape == (112, 160, 3) and before.dtype == np.uint8
        env.step(DN)
        after_wait = env.render()
        env.step(PA)  # the paddle sweeps across the belt to the other side
        after_push = env.render()
    finally:
        env.close()
    # the belt moving its cubes for one short action changes a few pixels; the arm's sweep
    # changes many more
    assert _diff(after_wait, after_push) > 2.0
    assert _diff(after_wait, after_push) > 5 * _diff(before, after_wait)


def test_rendering_does_not_change_the_run():
    actions = [DN, DN, LC, DN, PA, DN, LC, PA, DN, DN, PA, LC] * 4

    def run(render: bool) -> list:
        env = TaskEnv(
            backend="bullet", render_mode="rgb_array" if render else None, render_size=(64, 48)
        )
        out = []
        try:
            obs, _ = env.reset(seed=5)
            for a in actions:
                obs, reward, *_, info = env.step(a)
                if render:
                    env.render()
                out.append(
                    (
                        obs.tobytes(),
                        reward,
                        info["sim_time_s"],
                        info["blocks_pushed"],
                        info["blocks_missed"],
                    )
                )
        finally:
            env.close()
        return out

    assert run(True) == run(False)


def test_reference_render_draws_belt_blocks_and_the_action():
    env = gym.make(ENV_ID, render_mode="rgb_array", render_size=(200, 80))
    try:
        env.reset(seed=0)
        frames = [env.render()]
        for a in (DN, DN, PA, LC):
            env.step(a)
            frames.append(env.render())
    finally:
        env.close()
    assert all(f.shape == (80, 200, 3) and f.dtype == np.uint8 for f in frames)
    red = [int(((f[..., 0] > 150) & (f[..., 1] < 60)).sum()) for f in frames]
    assert max(red) > 0  # blocks drawn
    assert _diff(frames[2], frames[3]) > 0  # the push shows


def test_every_registered_task_renders_an_rgb_array():
    for task in ("conveyor", "lever-press"):
        env = gym.make(env_id(task), render_mode="rgb_array", render_size=(64, 32))
        try:
            env.reset(seed=0)
            env.step(0)
            frame = env.render()
        finally:
            env.close()
        assert frame.shape == (32, 64, 3) and frame.dtype == np.uint8


def test_human_mode_without_a_display_is_refused_clearly(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(RuntimeError, match="needs a display"):
        TaskEnv(render_mode="human")
    with pytest.raises(ValueError, match="unknown render_mode"):
        TaskEnv(render_mode="ascii")


def test_human_mode_without_a_window_backend_is_refused_clearly(monkeypatch):
    import matplotlib

    monkeypatch.setenv("DISPLAY", ":12345")
    monkeypatch.setattr(matplotlib, "get_backend", lambda: "agg")
    with pytest.raises(RuntimeError, match="interactive matplotlib backend"):
        TaskEnv(render_mode="human")


def test_render_of_a_300_decision_bullet_run_has_one_frame_per_decision(tmp_path, capsys):
    run = tmp_path / "run"
    assert (
        cli(["run", "--backend", "bullet", "--decisions", "300", "--seed", "1", "--out", str(run)])
        == 0
    )
    gif, mp4 = tmp_path / "all.gif", tmp_path / "shift.mp4"
    assert cli(["render", str(run), "--out", str(gif), "--size", "96x64"]) == 0
    assert (
        cli(
            [
                "render",
                str(run / "run.bag"),
                "--out",
                str(mp4),
                "--from",
                "125",
                "--to",
                "175",
                "--size",
                "96x64",
            ]
        )
        == 0
    )
    frames = iio.imread(gif, index=None)
    assert gif.stat().st_size > 0 and frames.shape[0] == 300
    assert frames.shape[1:3] == (64, 96)
    with iio2.get_reader(mp4) as reader:
        assert reader.count_frames() == 50
    # bad input: one line, nothing overwritten
    capsys.readouterr()
    assert cli(["render", str(run), "--out", str(gif)]) == 2
    assert "exists" in capsys.readouterr().err
    assert (
        cli(["render", str(run), "--out", str(tmp_path / "x.gif"), "--from", "290", "--to", "301"])
        == 2
    )
    assert "not within" in capsys.readouterr().err
    assert cli(["render", str(run), "--out", str(tmp_path / "x.avi")]) == 2


def test_replay_refuses_a_run_it_does_not_reproduce(tmp_path):
    from habitbench.reports.video import Replay, ReplayDiverged

    run = tmp_path / "run"
    assert cli(["run", "--decisions", "60", "--seed", "2", "--out", str(run)]) == 0
    replay = Replay(run)
    replay.spec["seed"] = 3  # another world than the one the bag recorded: a wrong video
    replay.spec["sets"] = {"task.belt_speed": "11"}
    with pytest.raises(ReplayDiverged, match="decision"):
        list(replay.frames(0, 60))


def _xvfb() -> tuple[subprocess.Popen, str]:
    """A virtual X server; its display once it says it is ready (``-displayfd``)."""
    xvfb = shutil.which("Xvfb")
    if xvfb is None:
        pytest.skip("Xvfb is not installed (Debian xvfb)")
    read, write = os.pipe()
    proc = subprocess.Popen(
        [xvfb, "-displayfd", str(write), "-screen", "0", "800x600x24", "-nolisten", "tcp"],
        pass_fds=(write,),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    os.close(write)
    with os.fdopen(read) as f:
        number = f.readline().strip()  # written when the server accepts connections
    assert number.isdigit(), "Xvfb did not report its display"
    return proc, f":{number}"


def test_human_mode_on_the_pybullet_backend_opens_pybullet_s_window(tmp_path):
    """Under a (virtual) display, ``human`` runs the world in PyBullet's GUI client: the
    same physics as headless, the same rewards."""
    proc, display = _xvfb()
    code = (
        "import gymnasium as gym, pybullet, json, habitbench\n"
        "out = {}\n"
        "for mode in ('human', None):\n"
        "    env = gym.make('habitbench/ConveyorPush-v0', backend='bullet', max_decisions=12,"
        " render_mode=mode)\n"
        "    env.reset(seed=1)\n"
        "    cid = env.unwrapped.task.client.id\n"
        "    method = pybullet.getConnectionInfo(physicsClientId=cid)['connectionMethod']\n"
        "    rewards = [env.step(a)[1] for a in [0, 0, 2] * 4]\n"
        "    out[str(mode)] = {'gui': method == pybullet.GUI, 'rewards': rewards}\n"
        "    env.close()\n"
        "print(json.dumps(out))\n"
    )
    try:
        r = subprocess.run(
            [sys.executable, "-c", code],
            capture_output=True,
            text=True,
            timeout=300,
            env={**os.environ, "DISPLAY": display},
            cwd=tmp_path,
        )
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(30)
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["human"]["gui"] is True and out["None"]["gui"] is False
    assert out["human"]["rewards"] == out["None"]["rewards"]


def _bag_messages(bag) -> list[tuple[str, int, bytes]]:
    from rosbags.rosbag1 import Reader

    with Reader(bag) as reader:
        return [
            (conn.topic, t_ns, bytes(raw))
            for conn, t_ns, raw in reader.messages()
            if conn.topic != "/habitbench/run_info"  # names the --out directory
        ]


def test_a_rendered_run_records_the_same_bag_as_an_unrendered_one(tmp_path, monkeypatch):
    """Rendering the overview after every decision (what ``render_mode='rgb_array'`` and
    ``habitbench render`` do) leaves every bag message byte for byte as it was: with zero
    jitter and zero decision latency a render and the next action share their instant, where
    a stale pose cache left the riding cubes where the render had found them."""
    from bullet_sim.conveyor_world import BulletConveyor
    from bullet_sim.overview import OverviewCamera

    args = ["run", "--backend", "bullet", "--controller", "random", "--decisions", "120"]
    args += ["--seed", "3", "--timing", "phase-locked", "--time-model", "none", "--no-progress"]
    assert cli([*args, "--out", str(tmp_path / "plain")]) == 0
    step = BulletConveyor.step

    def rendered_step(self, action, decision_time_s=0.0):
        result = step(self, action, decision_time_s)
        OverviewCamera(self, 64, 48).render()
        return result

    monkeypatch.setattr(BulletConveyor, "step", rendered_step)
    assert cli([*args, "--out", str(tmp_path / "rendered")]) == 0
    plain = _bag_messages(tmp_path / "plain" / "run.bag")
    rendered = _bag_messages(tmp_path / "rendered" / "run.bag")
    assert len(plain) > 120 and rendered == plain
