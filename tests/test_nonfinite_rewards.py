"""A NaN or infinite reward is refused where it enters, with an error naming its source, and
nothing is learned from it (issue 12)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from decision import DecisionLayer, NonFiniteReward
from habitbench.loop.episode import Agent, Episode


def _kalman_layer() -> DecisionLayer:
    return DecisionLayer.build("keramati", 3, seed=0)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, "one"])
def test_decision_layer_refuses_a_non_finite_reward_and_learns_nothing(bad):
    layer = _kalman_layer()
    state = (0, 0)
    decision = layer.decide(state)
    before = {r: e.propose(0, 1).values.copy() for r, e in layer.experts.items()}
    with pytest.raises(NonFiniteReward, match="from the reward topic"):
        layer.learn(state, decision.action, bad, (0, 1), False, decision, "the reward topic")
    after = {r: e.propose(0, 1).values for r, e in layer.experts.items()}
    for role in before:
        np.testing.assert_array_equal(before[role], after[role])
    # and the next decision is still made from finite values (one NaN poisons KTD otherwise)
    layer.learn(state, decision.action, 1.0, (0, 1), False, decision)
    assert all(np.all(np.isfinite(e.propose(0, 2).values)) for e in layer.experts.values())


def test_agent_names_its_source():
    agent = Agent(_kalman_layer())
    d = agent.decide((0,))
    with pytest.raises(NonFiniteReward, match=r"reward nan from /robot is not a finite"):
        agent.learn((0,), d, math.nan, (1,), False, None, source="/robot")


def test_episode_refuses_a_task_that_returns_a_non_finite_reward():
    ep = Episode("conveyor", "reference", "regular", {}, seed=0)
    ep.begin()
    ep.step(0, 0.0)
    real_step = ep.task.step

    def nan_step(action: int, latency_s: float = 0.0):
        return dataclasses.replace(real_step(action, latency_s), reward=math.inf)

    ep.task.step = nan_step  # type: ignore[method-assign]
    with pytest.raises(
        NonFiniteReward, match=r"task 'conveyor' \(reference backend\) at decision 1"
    ):
        ep.step(0, 0.0)
