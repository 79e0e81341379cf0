"""The Gymnasium env: registered on import, passes Gymnasium's own checker, runs the task."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import habitbench  # noqa: F401  (registers the env)
from habitbench.gym_env import ENV_ID


def test_registered_and_checker_passes():
    env = gym.make(ENV_ID)
    check_env(env.unwrapped)
    assert env.action_space == gym.spaces.Discrete(3)
    assert env.observation_space == gym.spaces.MultiBinary(16)


def test_phase_locked_cycle_earns_097_per_push_and_truncates():
    env = gym.make(ENV_ID, max_decisions=50)
    obs, info = env.reset(seed=0)
    total, truncated, pushes = 0.0, False, 0
    for i in range(50):
        obs, reward, terminated, truncated, info = env.step([0, 0, 2, 0, 0][i % 5])
        total += reward
        pushes += int(reward > 0)
    assert truncated and not terminated
    # 10 pushes; the first (t = 0.25 s) meets block 0 at 2.0, upstream of C_a; 9 hit
    assert pushes == 9 and total == pytest.approx(9 * 0.97 - 0.03)
    assert info["sim_time_s"] == pytest.approx(50 / 5 * 0.5)
    # the touch memory holds the last push's datum (element 0 of M_bt is bit 8)
    assert obs.dtype == np.int8 and set(np.unique(obs)) <= {0, 1}


@pytest.mark.bullet
def test_bullet_backend_passes_checker():
    env = gym.make(ENV_ID, backend="bullet", max_decisions=20)
    check_env(env.unwrapped)
    env.close()
