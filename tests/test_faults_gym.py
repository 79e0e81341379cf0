"""``gymnasium.make(..., render_mode="human")`` without a display: the project's documented
refusal, not Gymnasium's HumanRendering wrapper and its "pygame is not installed" (issue 26)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

CODE = """
import gymnasium as gym
import habitbench.loop.gym_env
try:
    gym.make({env!r}, render_mode="human")
except RuntimeError as exc:
    print("refused:", exc)
else:
    print("made")
"""


@pytest.mark.parametrize("env", ["habitbench/ConveyorPush-v0", "habitbench/lever-press-v0"])
def test_human_rendering_without_a_display_is_refused_by_the_project(env: str) -> None:
    clean = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    proc = subprocess.run(
        [sys.executable, "-W", "ignore", "-c", CODE.format(env=env)],
        capture_output=True,
        text=True,
        env=clean,
        timeout=120,
    )
    assert "refused: render_mode='human' needs a display" in proc.stdout, proc
    assert "pygame" not in proc.stdout + proc.stderr
