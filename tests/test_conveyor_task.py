"""The reference conveyor task against its specification (SPEC §5, issue 2 item 3)."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from habitbench.errors import ConfigError
from tasks.conveyor import (
    DN,
    LC,
    PA,
    TIMING_PRESETS,
    ConveyorConfig,
    ConveyorTask,
    ReferenceConveyor,
    TimingJitter,
)

#: the optimal-policy claims below are those of the phase-locked reading (exact cycles)
PHASE_LOCKED = TIMING_PRESETS["phase-locked"]

OPTIMAL_RATE = 0.97 / 5  # one pushed block (1 − 0.03) every 5 decisions


def mean_reward(
    cycle: tuple[int, ...], belt_speed: float = 8.0, warmup: int = 40, window: int = 2000
) -> float:
    """Mean reward per decision of a cyclic policy, after a warm-up of whole cycles."""
    task = ReferenceConveyor(ConveyorConfig(belt_speed=belt_speed, **PHASE_LOCKED))
    k = len(cycle)
    warmup += -warmup % k
    window -= window % k
    total = 0.0
    for i in range(warmup + window):
        r = task.step(cycle[i % k]).reward
        if i >= warmup:
            total += r
    return total / window


def rotations(cycle: tuple[int, ...]) -> list[tuple[int, ...]]:
    return [cycle[i:] + cycle[:i] for i in range(len(cycle))]


def test_phase_locked_dn4_pa_pushes_every_block_at_bs8() -> None:
    best = max(rotations((DN, DN, DN, DN, PA)), key=mean_reward)
    task = ReferenceConveyor(ConveyorConfig(**PHASE_LOCKED))
    for i in range(10):  # the belt starts empty: block 0 reaches C_a at 0.6875 s
        task.step(best[i % 5])
    before = task.stats()
    pushes = rewards = 0
    for i in range(10, 2510):
        r = task.step(best[i % 5])
        rewards += r.reward
        pushes += best[i % 5] == PA
    after = task.stats()
    assert after["empty_pushes"] == before["empty_pushes"]
    assert after["blocks_missed"] == 0
    assert rewards == pytest.approx(0.97 * pushes)  # 0.97 per 5 decisions
    assert mean_reward(best) == pytest.approx(OPTIMAL_RATE, abs=1e-9)


def test_no_cyclic_policy_up_to_length_8_beats_dn4_pa() -> None:
    """Exhaustive over {DN, PA}^k, k <= 8; LC is handled by the next test's dominance."""
    rates = {c: mean_reward(c) for k in range(1, 9) for c in itertools.product((DN, PA), repeat=k)}
    best = max(rates, key=rates.get)
    assert rates[best] == pytest.approx(OPTIMAL_RATE, abs=1e-9)
    assert set(best) == {DN, PA} and best.count(PA) * 5 == len(best)
    # every cycle that is not a DN4-PA arrangement is strictly worse
    others = [
        r
        for c, r in rates.items()
        if sorted(c) != sorted((DN,) * 4 * (len(c) // 5) + (PA,) * (len(c) // 5))
    ]
    assert max(others) < OPTIMAL_RATE - 0.005


def test_look_cam_only_costs_so_it_never_helps_a_cyclic_policy() -> None:
    """LC has DN's duration and leaves the belt untouched: replacing it by DN gains 0.03."""
    for k in range(1, 6):
        for cycle in itertools.product((DN, LC, PA), repeat=k):
            if LC not in cycle:
                continue
            plain = tuple(DN if a == LC else a for a in cycle)
            a = ReferenceConveyor(ConveyorConfig(**PHASE_LOCKED))
            b = ReferenceConveyor(ConveyorConfig(**PHASE_LOCKED))
            for i in range(60):
                ra, rb = a.step(cycle[i % k]), b.step(plain[i % k])
                assert ra.end_ns == rb.end_ns
                extra = 0.03 if cycle[i % k] == LC else 0.0
                assert ra.reward == pytest.approx(rb.reward - extra, abs=1e-12)


def test_dn_dn_pa_is_the_best_cycle_of_length_3_at_bs_13_2() -> None:
    rates = {
        c: mean_reward(c, belt_speed=13.2, window=3000)
        for c in itertools.product((DN, LC, PA), repeat=3)
    }
    best = max(rates, key=rates.get)
    assert sorted(best) == [DN, DN, PA]
    assert rates[best] == pytest.approx(0.97 / 3, abs=2e-3)
    runner_up = max(r for c, r in rates.items() if sorted(c) != [DN, DN, PA])
    assert runner_up < rates[best] - 0.005


def test_action_rewards_and_perceptions() -> None:
    task = ReferenceConveyor(ConveyorConfig(**PHASE_LOCKED))
    r = task.step(DN)
    assert (r.reward, r.perceptions, r.perceived) == (0.0, (0, 0), None)
    r = task.step(LC)
    assert r.reward == pytest.approx(-0.03) and r.perceived == 0
    r = task.step(PA)  # nothing in C_a yet: the first block enters at t = 0
    assert r.reward == pytest.approx(-0.03) and r.perceptions == (0, 0)


def test_a_block_is_seen_in_c_c_then_pushed_in_c_a() -> None:
    cfg = ConveyorConfig()
    task = ReferenceConveyor(cfg)
    # block 0 centre reaches C_c = [1.5, 2.5) at 0.1875 s and C_a = [5.5, 6.5) at 0.6875 s
    seen_at = pushed_at = None
    for _ in range(20):
        r = task.step(LC if seen_at is None else PA)
        if r.perceptions[0] and seen_at is None:
            seen_at = r.sense_time_ns
        if r.perceptions[1]:
            pushed_at = r.sense_time_ns
            assert r.reward == pytest.approx(0.97)
            break
    assert seen_at is not None and pushed_at is not None and pushed_at > seen_at
    pos = task.belt.block_position(0, pushed_at)
    assert cfg.arm_zone[0] <= pos < cfg.arm_zone[1]


def test_unpushed_blocks_fall_in_the_bin_and_count_as_missed() -> None:
    task = ReferenceConveyor(ConveyorConfig(**PHASE_LOCKED))
    while task.sim_time_ns < 10_000_000_000:
        task.step(DN)
    # blocks 0..k whose centre passed position 8 within 10 s at 8 spaces/s, every 4 spaces
    expected = int((8.0 * task.sim_time_ns * 1e-9 - 8.0) // 4.0) + 1
    assert task.stats()["blocks_missed"] == expected


def test_decision_time_moves_the_belt_before_the_action() -> None:
    task = ReferenceConveyor(ConveyorConfig(**PHASE_LOCKED))
    r = task.step(DN, decision_time_s=0.25)
    assert r.action_start_ns - r.start_ns == 250_000_000
    assert task.belt.displacement(task.sim_time_ns) == pytest.approx(8.0 * r.end_ns * 1e-9)


def test_speed_change_keeps_the_belt_continuous() -> None:
    task = ReferenceConveyor(ConveyorConfig(**PHASE_LOCKED))
    for _ in range(7):
        task.step(DN)
    d0 = task.belt.displacement(task.sim_time_ns)
    task.set_parameter("belt_speed", 13.2)
    r = task.step(DN)
    assert task.belt.displacement(r.end_ns) == pytest.approx(
        d0 + 13.2 * (r.end_ns - r.start_ns) * 1e-9
    )


@pytest.mark.parametrize(
    "changes, word",
    [
        ({"belt_speed": 0.0}, "belt_speed"),
        ({"belt_speed": -8.0}, "belt_speed"),
        ({"inter_block_distance": 0.0}, "inter_block_distance"),
        ({"camera_zone": (6.0, 7.0)}, "upstream"),
        ({"arm_zone": (7.5, 9.0)}, "arm_zone"),
    ],
)
def test_impossible_worlds_are_refused_by_name(changes: dict, word: str) -> None:
    with pytest.raises(ConfigError, match=word):
        ConveyorConfig(**changes)


def test_invalid_action_is_refused() -> None:
    with pytest.raises(ValueError, match="invalid conveyor action"):
        ReferenceConveyor(ConveyorConfig(**PHASE_LOCKED)).step(3)


def test_the_paper_preset_is_the_default_every_action_lasting_state_max_duration() -> None:
    cfg = ConveyorConfig()
    assert cfg.action_durations_ns == (100_000_000,) * 3
    assert (cfg.latency_jitter_ns, cfg.action_jitter_ns) == (2_000_000, 1_000_000)
    plugin = ConveyorTask()
    assert ConveyorConfig(**plugin.expand_settings({"timing": "paper"})) == cfg
    locked = ConveyorConfig(**plugin.expand_settings({"timing": "phase-locked"}))
    assert locked.action_durations_ns == (98_484_848, 98_484_848, 106_060_608)
    assert (locked.latency_jitter_ns, locked.action_jitter_ns) == (0, 0)
    # explicit settings win over the preset
    mixed = plugin.expand_settings({"timing": "phase-locked", "action_jitter_ns": 5})
    assert mixed["action_jitter_ns"] == 5 and mixed["latency_jitter_ns"] == 0


def test_the_paper_jitter_draws_as_documented_and_is_fixed_by_the_seed() -> None:
    """Gamma, shape 2, means 2 ms before an action and 1 ms after it; nominal midpoint."""
    cfg = ConveyorConfig()
    task = ReferenceConveyor(cfg, seed=11)
    late_start, late_end = [], []
    for i in range(4000):
        r = task.step((DN, LC, PA)[i % 3])
        late_start.append(r.action_start_ns - r.start_ns)
        late_end.append(r.end_ns - r.action_start_ns - 100_000_000)
        if r.sense_time_ns is not None:
            assert r.sense_time_ns == r.action_start_ns + 50_000_000
    for draws, mean in ((late_start, 2e6), (late_end, 1e6)):
        x = np.asarray(draws, dtype=float)
        assert x.min() >= 0 and abs(x.mean() - mean) < 0.05 * mean
        assert abs(x.var() - 2 * (mean / 2) ** 2) < 0.15 * 2 * (mean / 2) ** 2  # k θ²
    a, b = ReferenceConveyor(cfg, seed=3), ReferenceConveyor(cfg, seed=3)
    assert [a.step(PA).end_ns for _ in range(100)] == [b.step(PA).end_ns for _ in range(100)]
    c = ReferenceConveyor(cfg, seed=4)
    assert [c.step(PA).end_ns for _ in range(100)] != [b.step(PA).end_ns for _ in range(100)]
    fresh = [ReferenceConveyor(cfg, seed=3).step(PA).end_ns]
    a.reset(3)  # a reset restarts the seed's timing stream
    assert [a.step(PA).end_ns] == fresh


def test_no_jitter_draws_nothing() -> None:
    jitter = TimingJitter(ConveyorConfig(**PHASE_LOCKED), seed=0)
    state = jitter.rng.bit_generator.state
    assert (jitter.before_action(), jitter.after_action()) == (0, 0)
    assert jitter.rng.bit_generator.state == state


@pytest.mark.parametrize("timing", ["paper", "phase-locked"])
def test_the_same_seed_gives_byte_identical_bags_under_each_preset(tmp_path, timing) -> None:
    from rosbags.rosbag1 import Reader

    from habitbench.loop.runner import RunSpec, run

    def messages(out):
        run(RunSpec(controller="random", decisions=300, seed=4, sets={"task.timing": timing}), out)
        with Reader(out / "run.bag") as reader:
            return [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()]

    first = messages(tmp_path / "a")
    assert messages(tmp_path / "b") == first
    other = run(
        RunSpec(controller="random", decisions=300, seed=5, sets={"task.timing": timing}),
        tmp_path / "c",
    )
    assert other["decisions"] == 300
    with Reader(tmp_path / "c/run.bag") as reader:
        assert [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()] != first


@pytest.mark.parametrize(("latency_ns", "action_ns"), [(2_000_000, 1_000_000), (0, 1_000_000)])
def test_the_jitter_s_block_draws_are_numpy_s_single_gamma_draws(latency_ns, action_ns) -> None:
    """The jitter takes its standard Gamma draws a block at a time; each delay must be the
    one numpy's scalar ``gamma(2, mean/2)`` gives at that point of the seed's stream
    (across a block's end too), and a zero mean draws nothing."""
    cfg = dataclasses.replace(
        ConveyorConfig(), latency_jitter_ns=latency_ns, action_jitter_ns=action_ns
    )
    jitter = TimingJitter(cfg, seed=7)
    rng = np.random.default_rng([7, TimingJitter.STREAM])
    n = TimingJitter.BLOCK + 50
    got = [(jitter.before_action(), jitter.after_action()) for _ in range(n)]

    def single(mean: int) -> int:
        return int(round(rng.gamma(2.0, mean / 2.0))) if mean > 0 else 0

    assert got == [(single(latency_ns), single(action_ns)) for _ in range(n)]
