"""The Gymnasium env: registered on import, passes Gymnasium's own checker, runs the task."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import habitbench  # registers the envs
from habitbench.loop.gym_env import ENV_ID


def test_registered_and_checker_passes():
    env = gym.make(ENV_ID)
    check_env(env.unwrapped)
    assert env.action_space == gym.spaces.Discrete(3)
    assert env.observation_space == gym.spaces.MultiBinary(16)


def test_phase_locked_cycle_earns_097_per_push_and_truncates():
    env = gym.make(ENV_ID, max_decisions=50, timing="phase-locked")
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


def test_every_registered_task_has_an_env_id():
    from habitbench.loop.gym_env import TASK_GROUP as GYM_TASK_GROUP
    from habitbench.loop.gym_env import env_id
    from tasks.registry import TASK_GROUP, task_names

    assert GYM_TASK_GROUP == TASK_GROUP
    for name in task_names():
        assert env_id(name) in gym.registry, name
    assert gym.registry[ENV_ID].kwargs == {"task": "conveyor"}
    assert habitbench.register_envs() == []  # idempotent: nothing new to add


def test_conveyor_id_is_the_same_env_as_conveyor_push():
    a, b = gym.make(ENV_ID, max_decisions=30), gym.make("habitbench/conveyor-v0", max_decisions=30)
    assert a.observation_space == b.observation_space and a.action_space == b.action_space
    oa, _ = a.reset(seed=0)
    ob, _ = b.reset(seed=0)
    for i in range(30):
        ra = a.step(i % 3)
        rb = b.step(i % 3)
        assert np.array_equal(ra[0], rb[0]) and ra[1:4] == rb[1:4]
    assert ra[3]  # truncated at 30


def test_speed_shift_case_applies_its_change():
    env = gym.make(ENV_ID, case="speed-shift", shift_decision=3, max_decisions=10)
    env.reset(seed=0)
    speeds = [env.step(0)[4]["belt_speed"] for _ in range(5)]
    assert speeds == [8.0, 8.0, 8.0, 13.2, 13.2]


def test_task_settings_as_text_or_values_and_bad_ones_refused():
    env = gym.make(ENV_ID, belt_speed="10")
    env.reset(seed=0)
    assert env.step(0)[4]["belt_speed"] == 10.0
    from habitbench_errors import ConfigError

    with pytest.raises(ConfigError, match="unknown task parameter 'no_such'"):
        gym.make(ENV_ID, no_such=1)
    with pytest.raises(ConfigError, match="no case 'nope'"):
        gym.make(ENV_ID, case="nope")
    with pytest.raises(ConfigError, match="no backend 'nope'"):
        gym.make(ENV_ID, backend="nope")
    with pytest.raises(ValueError, match="max_decisions"):
        gym.make(ENV_ID, max_decisions=0)


def test_lever_press_checker_passes_and_a_session_runs_trial_by_trial():
    # the episodic reading (terminal trials); the replication's MDP continues (no terminal)
    env = gym.make("habitbench/lever-press-v0", mdp="episodic")
    check_env(env.unwrapped)
    assert env.action_space == gym.spaces.Discrete(2)  # pl, em
    assert env.observation_space == gym.spaces.MultiBinary(1)
    obs, _ = env.reset(seed=1)
    assert obs.dtype == np.int8 and obs.tolist() == [0]
    obs, reward, terminated, truncated, info = env.step(0)  # pl: S0 -> S1
    assert obs.tolist() == [1] and reward == 0.0 and not terminated
    obs, reward, terminated, truncated, info = env.step(1)  # em in S1: food, end of trial
    assert reward == 1.0 and terminated and not truncated and info["trial"] == 1
    # the next trial keeps the session (trial count, devaluation) running; reset() does not
    env.reset(options={"next_trial": True})
    assert env.unwrapped.task.trial == 1
    env.reset()
    assert env.unwrapped.task.trial == 0
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"bogus": 1})


def test_lever_press_session_ends_terminated_after_its_last_trial_devalued():
    env = gym.make("habitbench/lever-press-v0", case="moderate", mdp="episodic")
    env.reset(seed=0)
    food = []
    while True:
        env.step(0)
        _, reward, terminated, truncated, info = env.step(1)
        assert terminated and not truncated
        food.append(reward)
        if env.unwrapped.episode.finished:
            break
        env.reset(options={"next_trial": True})
    # the replication's schedule: 39 trials of food, 2 devalued (-1), 59 in extinction (0)
    assert len(food) == 100 and food == [1.0] * 39 + [-1.0] * 2 + [0.0] * 59


@pytest.mark.parametrize(
    ("shape", "high", "space"),
    [
        ((16,), 1, gym.spaces.MultiBinary(16)),
        ((2, 8), 1, gym.spaces.MultiBinary((2, 8))),
        ((3,), 4, gym.spaces.MultiDiscrete([5, 5, 5], dtype=np.uint8)),
        ((1,), 0, gym.spaces.MultiDiscrete([1], dtype=np.uint8)),
    ],
)
def test_observation_spec_to_space(shape, high, space):
    from habitbench.loop.gym_env import observation_space
    from tasks.base import ObservationSpec

    got = observation_space(ObservationSpec(shape, high))
    assert got == space and got.dtype == space.dtype


@pytest.mark.parametrize("spec", [((), 1), ((0,), 1), ((2,), 256), ((2,), -1)])
def test_impossible_observation_specs_refused(spec):
    from habitbench.loop.gym_env import observation_space
    from tasks.base import ObservationSpec

    with pytest.raises(ValueError):
        observation_space(ObservationSpec(*spec))
