"""The conveyor's change cases (issue 12): each changes the world exactly at its declared
decision, on the reference and the PyBullet backend; MB's reward model reflects devaluation
after one experience."""

from __future__ import annotations

import numpy as np
import pytest

from decision.controller import Controller
from habitbench.loop.episode import Agent, Episode
from tasks.conveyor import LC, PA, ConveyorTask, ReferenceConveyor
from tasks.registry import build_config

SHIFT = 20
N = 60
#: blocks every 0.5 s, a PA every ~0.1 s: about one push in five hits
PUSHES = [PA] * N


def _episode(backend: str, case: str) -> Episode:
    ep = Episode("conveyor", backend, case, {"shift_decision": SHIFT}, seed=3, decisions=N)
    ep.begin()
    return ep


def _rewards(ep: Episode, actions: list[int]) -> tuple[list[float], list[tuple]]:
    rewards, configs = [], []
    for a in actions:
        step = ep.step(a, 0.0)
        rewards.append(step.result.reward)
        configs.append((ep.task.config.push_reward, tuple(ep.task.config.camera_zone)))
    return rewards, configs


@pytest.mark.parametrize("backend", ["reference", pytest.param("bullet", marks=pytest.mark.bullet)])
def test_devaluation_reverses_a_push_exactly_at_its_decision(backend):
    ep = _episode(backend, "devaluation")
    try:
        rewards, configs = _rewards(ep, PUSHES)
    finally:
        ep.close()
    assert [c[0] for c in configs] == [1.0] * SHIFT + [-1.0] * (N - SHIFT)
    before, after = np.round(rewards[:SHIFT], 9), np.round(rewards[SHIFT:], 9)
    assert set(before) == {-0.03, 0.97}  # pushed cubes were worth +1 ...
    assert set(after) == {-0.03, -1.03}  # ... and from decision SHIFT on, −1
    assert ep.shift == SHIFT


@pytest.mark.parametrize("backend", ["reference", pytest.param("bullet", marks=pytest.mark.bullet)])
def test_push_cost_rises_exactly_at_its_decision(backend):
    ep = _episode(backend, "push-cost")
    try:
        rewards, _ = [], None
        surcharges = []
        for a in PUSHES:
            rewards.append(ep.step(a, 0.0).result.reward)
            surcharges.append(ep.task.config.push_surcharge)
    finally:
        ep.close()
    assert surcharges == [0.0] * SHIFT + [0.47] * (N - SHIFT)
    assert set(np.round(rewards[:SHIFT], 9)) == {-0.03, 0.97}
    assert set(np.round(rewards[SHIFT:], 9)) == {-0.5, 0.5}  # a push costs 0.5 now


def test_devaluation_is_the_same_world_otherwise():
    """Same seed, same actions: the devaluation case pushes the same cubes at the same
    instants as the regular case, only their value differs."""
    reg, dev = _episode("reference", "regular"), _episode("reference", "devaluation")
    r_reg, _ = _rewards(reg, PUSHES)
    r_dev, _ = _rewards(dev, PUSHES)
    hits = [r > 0 for r in r_reg]
    assert r_dev[:SHIFT] == r_reg[:SHIFT]
    assert [r < -0.5 for r in r_dev[SHIFT:]] == hits[SHIFT:]
    assert reg.task.stats() == dev.task.stats()


@pytest.mark.parametrize("backend", ["reference", pytest.param("bullet", marks=pytest.mark.bullet)])
def test_camera_shift_moves_the_camera_zone_exactly_at_its_decision(backend):
    looks = [LC] * N
    ep = _episode(backend, "camera-shift")
    ref = ReferenceConveyor(ep.config, seed=3)  # the spec: where blocks are, zone by zone
    seen, expected, unshifted = [], [], []
    try:
        for i, a in enumerate(looks):
            step = ep.step(a, 0.0)
            zone = ep.task.config.camera_zone
            assert zone == ((1.5, 2.5) if i < SHIFT else (2.5, 3.5)), i
            ref_step = ref.step(a, 0.0)
            assert ref_step.sense_time_ns == step.result.sense_time_ns
            seen.append(step.result.perceptions[0])
            expected.append(int(ref.block_in_zone(zone, step.result.sense_time_ns)))
            unshifted.append(int(ref.block_in_zone((1.5, 2.5), step.result.sense_time_ns)))
        if backend == "bullet":
            world = ep.task
            # the moved camera looks at the new zone's centre, and its frame (painted
            # background) is the frame of a camera that rasterizes everything
            assert world.camera.centre_x == pytest.approx(world.belt_x(3.0))
            painted, _ = world.camera.capture()
            world.camera.show_all()
            full, _ = world.camera.capture()
            assert np.array_equal(painted, full)
    finally:
        ep.close()
    assert seen == expected
    assert seen[:SHIFT] == unshifted[:SHIFT]
    assert seen[SHIFT:] != unshifted[SHIFT:]  # the looks see something else after the shift


def test_change_cases_refuse_a_change_outside_the_run():
    from habitbench.errors import ConfigError

    with pytest.raises(ConfigError, match="push_reward at decision 1250"):
        Episode("conveyor", "reference", "devaluation", {}, seed=0, decisions=100)


def test_reward_bound_after_devaluation_is_zero_and_after_speed_shift_the_fast_one():
    plugin = ConveyorTask()
    cfg = build_config(plugin, "regular", {})
    dev = plugin.config_after(plugin.cases["devaluation"], cfg)
    dear = plugin.config_after(plugin.cases["push-cost"], cfg)
    # one 0.5-cost push per block: 2 blocks/s x 0.5 over 2 + (1 − 0.2)/0.1 decisions/s
    assert plugin.reward_rate_bound(dear, True) == pytest.approx(2 * 0.5 / (2 + 8))
    fast = plugin.config_after(plugin.cases["speed-shift"], cfg)
    assert dev.push_reward == -1.0 and plugin.reward_rate_bound(dev, True) == 0.0
    assert plugin.reward_rate_bound(fast, True) == pytest.approx(0.320, abs=1e-3)
    assert plugin.reward_rate_bound(cfg, False) == pytest.approx(0.194, abs=1e-3)


def test_mb_reward_model_reflects_devaluation_after_one_experience():
    """MB's R(s, a) is the last reward obtained (SPEC, the Flexible Expert): the first
    devalued push in a state turns its R(s, PA) from +0.97 to −1.03 at once, and the next
    plan values PA there by Eq. (6) from that R."""
    ep = _episode("reference", "devaluation")
    agent = Agent.build(Controller.resolve("mb", {}), 3, 0, "modelled", 1.0, None)
    mb = agent.layer.experts["mb"]
    state = ep.perception.reset(0)
    first_bad = None
    r_before: dict[int, float] = {}
    for i in range(N):
        s = agent.layer.state_id(state)
        decision = agent.decide(state)
        decision.action = PA  # push every time: the world decides when it hits
        step = ep.step(PA, decision.latency_s)
        agent.learn(state, decision, step.result.reward, step.next_state, False)
        r = round(step.result.reward, 9)
        if r == 0.97:
            r_before[s] = mb.reward(s, PA)
        if r == -1.03 and first_bad is None and s in r_before:
            first_bad = (i, s)
            break
        state = step.next_state
    assert first_bad is not None, "no devalued push in a state that had paid before"
    i, s = first_bad
    assert i >= SHIFT
    assert r_before[s] == pytest.approx(0.97)  # what the model held before ...
    assert mb.reward(s, PA) == pytest.approx(-1.03)  # ... and after one devalued push
    mb.plan(s)
    q = mb.action_values(s)
    t = mb.transition(s, PA)
    v = {s2: float(mb.action_values(s2).max()) for s2 in t}
    gamma = mb.params.gamma
    future = sum(p * v[s2] for s2, p in t.items())
    # Eq. (6) as printed: Q(s, PA) = max(R, γ·Σ T·max Q), at MB's convergence tolerance
    assert q[PA] == pytest.approx(max(-1.03, gamma * future), abs=2 * mb.params.tolerance)
    assert q[PA] < 0.97  # the value of pushing there fell at once
