"""The two-step task (Daw et al. 2011; ARBITRATION.md §7) against its specification, and its
runs: every controller on it, a bag ``habitbench analyze`` reads, the trials read back."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from decision.registry import available
from habitbench_cli import main
from recording import read_run
from tasks.two_step import (
    S0,
    S1,
    S2,
    TRIAL_TOPIC,
    TwoStep,
    TwoStepConfig,
    drift_path,
    reflect,
    trials_of_records,
)


def _binomial_bound(p: float, n: int, z: float = 4.5) -> float:
    """|frequency − p| beyond z standard errors of a binomial proportion: ~7e-6 two-sided."""
    return z * math.sqrt(p * (1 - p) / n)


def _play(task: TwoStep, first: int, second: int = 0) -> list:
    """Every trial: ``first`` at stage 1, ``second`` at stage 2; the stage steps' results."""
    out = []
    while not task.finished:
        r1 = task.step(first)
        r2 = task.step(second)
        out.append((r1, r2))
    return out


@pytest.mark.parametrize("first", [0, 1])
def test_each_first_stage_action_reaches_its_common_state_with_p_07(first: int) -> None:
    n = 20_000
    task = TwoStep(TwoStepConfig(trials=n), seed=11)
    trials = _play(task, first)
    reached = np.array([r1.perceptions[0] for r1, _ in trials])
    common = S1 + first
    freq = float(np.mean(reached == common))
    assert abs(freq - 0.7) < _binomial_bound(0.7, n), freq
    assert set(reached) == {S1, S2}
    # the flag the bag records agrees with the state reached
    flags = np.array([r1.info["common"] for r1, _ in trials])
    assert (flags == (reached == common)).all()


def test_stage_structure_rewards_terminal_steps_and_time() -> None:
    task = TwoStep(TwoStepConfig(trials=3, action_s=1.0), seed=0)
    r1 = task.step(0, decision_time_s=0.25)
    assert (r1.reward, r1.terminal, r1.info["stage"]) == (0.0, False, 1)
    assert r1.perceptions[0] in (S1, S2)
    assert r1.action_start_ns - r1.start_ns == 250_000_000  # the decision's time is charged
    assert r1.end_ns - r1.action_start_ns == 1_000_000_000  # then the action's
    r2 = task.step(1)
    assert r2.terminal and r2.perceptions == (S0,) and r2.reward in (0.0, 1.0)
    assert r2.info["stage"] == 2 and task.trial == 1
    assert task.sim_time_ns == 2_250_000_000  # 0.25 + 1 + 0 + 1 s
    _play(task, 0)
    assert task.finished
    with pytest.raises(RuntimeError):
        task.step(0)


def test_rewards_follow_the_drifting_probabilities() -> None:
    """Over many trials, the rewards of a fixed second-stage action match the mean of its
    probability on the trials it was taken (a binomial bound, per state)."""
    n = 20_000
    task = TwoStep(TwoStepConfig(trials=n), seed=5)
    trials = _play(task, 0, second=1)
    for state in (S1, S2):
        rows = [
            (r2.reward, r2.info["reward_probs"]) for r1, r2 in trials if r1.perceptions[0] == state
        ]
        rewards = np.array([r for r, _ in rows])
        p = np.array([probs[2 * (state - S1) + 1] for _, probs in rows])
        # a sum of Bernoulli(p_t): variance Σ p_t(1 − p_t)
        sd = math.sqrt(float((p * (1 - p)).sum()))
        assert abs(rewards.sum() - p.sum()) < 4.5 * sd


def test_drift_has_sd_0025_and_stays_reflected_inside_the_bounds() -> None:
    cfg = TwoStepConfig(trials=50_000)
    path = drift_path(cfg, np.random.default_rng(3))
    assert path.min() >= 0.25 and path.max() <= 0.75
    assert (path.min(axis=0) < 0.3).all() and (path.max(axis=0) > 0.7).all()  # it roams
    # the steps' sd from where a reflection needs a step of 4 sd (0.1) to act; conditioning
    # on the start only, so the steps themselves are not selected
    steps = np.diff(path, axis=0)
    inside = (path[:-1] > 0.35) & (path[:-1] < 0.65)
    sd = float(steps[inside].std())
    n = int(inside.sum())
    assert abs(sd - 0.025) < 5 * 0.025 / math.sqrt(2 * n), (sd, n)  # se of an sd: σ/√(2n)
    # unbounded, the walk is a plain Gaussian walk of sd 0.025
    wide = drift_path(
        TwoStepConfig(trials=20_000, p_min=-100.0, p_max=100.0), np.random.default_rng(4)
    )
    assert abs(float(np.diff(wide, axis=0).std()) - 0.025) < 0.001


def test_reflection_by_hand() -> None:
    # 0.76 → 2·0.75 − 0.76 = 0.74; 0.24 → 2·0.25 − 0.24 = 0.26; 0.5 stays
    assert reflect(np.array([0.76, 0.24, 0.5]), 0.25, 0.75) == pytest.approx([0.74, 0.26, 0.5])
    # 1.3 → 1.5 − 1.3 = 0.2, below: 0.5 − 0.2 = 0.3 (two reflections)
    assert reflect(np.array([1.3]), 0.25, 0.75) == pytest.approx([0.3])


def test_a_seed_fixes_the_world_whatever_the_choices() -> None:
    a, b, c = (TwoStep(TwoStepConfig(trials=300), seed=s) for s in (9, 9, 10))
    assert np.array_equal(a.probs, b.probs) and not np.array_equal(a.probs, c.probs)
    ra, rb = _play(a, 0, 0), _play(b, 1, 1)
    # the same transitions' commonness and the same reward draws, for other choices
    assert [x.info["common"] for x, _ in ra] == [x.info["common"] for x, _ in rb]
    a.reset(9)
    assert [r2.reward for _, r2 in _play(a, 0, 0)] == [r2.reward for _, r2 in ra]


def _records(bag: Path) -> list[dict]:
    return [json.loads(t) for t in read_run(bag).texts]


def test_run_records_a_bag_analyze_reads_with_the_trials(tmp_path: Path, capsys) -> None:
    out = tmp_path / "mb"
    assert (
        main(["run", "--task", "two-step", "--controller", "mb", "--seed", "2", "--out", str(out)])
        == 0
    )
    summary = json.loads((out / "summary.json").read_text())
    assert summary["decisions"] == 402 and summary["trials_completed"] == 201
    trials = trials_of_records(_records(out / "run.bag"))
    assert trials.trials == 201 and set(trials.first_expert) == {"mb"}
    assert trials.rewarded.sum() == summary["rewards"]
    recs = _records(out / "run.bag")
    assert [r["task"][TRIAL_TOPIC][1] for r in recs[:4]] == [1, 2, 1, 2]
    capsys.readouterr()
    assert main(["analyze", str(out)]) == 0
    assert "MB regular" in capsys.readouterr().out
    # the same seed, the same bag's records (deterministic)
    again = tmp_path / "again"
    assert (
        main(
            ["run", "--task", "two-step", "--controller", "mb", "--seed", "2", "--out", str(again)]
        )
        == 0
    )
    assert read_run(again / "run.bag").texts == read_run(out / "run.bag").texts


#: registered by another task for itself: the conveyor's always-PushArm control
TASK_CONTROLS = {"always-push"}


@pytest.mark.parametrize(
    "controller", sorted(set(available("habitbench.meta_controllers")) - TASK_CONTROLS)
)
def test_every_criterion_runs_on_it(controller: str, tmp_path: Path) -> None:
    out = tmp_path / controller
    args = ["run", "--task", "two-step", "--controller", controller, "--out", str(out)]
    assert main([*args, "--set", "task.trials=30", "--seed", "1"]) == 0
    assert trials_of_records(_records(out / "run.bag")).trials == 30
