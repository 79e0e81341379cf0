"""The lever-press task against its spec, and keramati's published pattern on it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from habitbench.errors import ConfigError
from habitbench_cli import main
from recording import read_run
from tasks.lever_press import (
    CASES,
    EM,
    PL,
    LeverPress,
    LeverPressConfig,
    devaluation_report,
    trial_table,
)
from tasks.registry import get_task


def test_replication_mdp_transitions_and_rewards() -> None:
    """gviejo/Gohal exp1.py: S0 + pl → S1, every other pair → S0; the trial ends after
    S1 + em; no state is terminal (the values bootstrap from S0)."""
    task = LeverPress(LeverPressConfig(trials=3, devaluation_trial=1, devalued_trials=1))
    steps = [
        (EM, (0,), 0.0, 0),  # S0 + em → S0, nothing
        (PL, (1,), 0.0, 0),  # S0 + pl → S1
        (PL, (0,), 0.0, 0),  # S1 + pl → S0 (a second press leaves S1)
        (PL, (1,), 0.0, 0),
        (EM, (0,), 1.0, 1),  # S1 + em → S0: food (1), trial 0 over
        (PL, (1,), 0.0, 1),
        (EM, (0,), -1.0, 2),  # trial 1 is devalued: −1
        (PL, (1,), 0.0, 2),
        (EM, (0,), 0.0, 3),  # trial 2: extinction, 0
    ]
    for action, perceived, reward, trial in steps:
        r = task.step(action, decision_time_s=0.25)
        assert (r.perceptions, r.reward, r.terminal, task.trial) == (
            perceived,
            reward,
            False,
            trial,
        ), action
        assert r.end_ns - r.action_start_ns == 10**9 and r.action_start_ns - r.start_ns == 25e7
    assert task.finished
    with pytest.raises(RuntimeError):
        task.step(PL)


@pytest.mark.parametrize(
    ("case", "trials", "d", "k"), [("moderate", 100, 39, 2), ("extensive", 350, 239, 1)]
)
def test_devaluation_schedule_as_published(case: str, trials: int, d: int, k: int) -> None:
    """Moderate: 39 trials of food (1), 2 devalued (−1), 59 in extinction (0); extensive: 239,
    1, 110 (exp1.py's loops)."""
    entry = get_task("lever-press")
    config = LeverPressConfig(**entry.cases[case].params)
    food = [config.food(t) for t in range(config.trials)]
    assert config.trials == trials
    assert food == [1.0] * d + [-1.0] * k + [0.0] * (trials - d - k)
    task = LeverPress(config)
    got = []
    while not task.finished:
        task.step(PL)
        got.append(task.step(EM).reward)
    assert got == food


def test_episodic_variant_kept_for_the_earlier_results() -> None:
    task = LeverPress(LeverPressConfig(mdp="episodic", devaluation_trial=2))
    r = task.step(EM)  # S0 + em: empty magazine, the trial ends unrewarded
    assert (r.perceptions, r.reward, r.terminal, task.trial) == ((0,), 0.0, True, 1)
    task.step(PL)
    r = task.step(PL)  # S1 + pl stays in S1 in this reading
    assert r.perceptions == (1,)
    r = task.step(EM)
    assert (r.reward, r.terminal, task.trial) == (1.0, True, 2)
    task = LeverPress(LeverPressConfig(mdp="episodic", empty_magazine_ends_trial=False))
    r = task.step(EM)
    assert (r.perceptions, r.terminal, task.trial) == ((0,), False, 0)


def test_cases_and_bad_parameters() -> None:
    entry = get_task("lever-press")
    assert tuple(entry.cases) == ("moderate", "extensive")
    assert CASES["moderate"] == {"trials": 100, "devaluation_trial": 39, "devalued_trials": 2}
    assert CASES["extensive"] == {"trials": 350, "devaluation_trial": 239, "devalued_trials": 1}
    with pytest.raises(ConfigError, match="devaluation_trial"):
        LeverPress(LeverPressConfig(trials=10, devaluation_trial=11))
    with pytest.raises(ConfigError, match="task.mdp"):
        LeverPress(LeverPressConfig(mdp="other"))


def test_trial_table_from_actions() -> None:
    actions = ["pl", "em", "em", "pl", "pl", "em"]
    experts = ["mb", "mf", "mf", "mf", "mb", "mf"]
    t = trial_table(actions, experts)
    assert t.trials == 3
    assert t.first_action.tolist() == [PL, EM, PL]
    assert t.first_expert == ["mb", "mf", "mf"] and t.s1_expert == ["mf", "", "mb"]
    t = trial_table(["em", "pl", "em"], ["mb", "mb", "mf"], empty_magazine_ends_trial=False)
    assert t.trials == 1
    # the replication: pl in S1 goes back to S0 within the trial, em in S0 stays
    t = trial_table(
        ["pl", "pl", "em", "pl", "em", "em", "pl", "em"],
        ["mb", "mf", "mf", "mb", "mb", "mf", "mf", "mb"],
        mdp="replication",
    )
    assert t.trials == 2 and t.first_action.tolist() == [PL, EM]
    assert t.s1_expert == ["mf", "mb"]


def test_abandoned_only_clearly_below_indifference() -> None:
    def tables(p_after: list[float]) -> list:
        out = []
        for p in p_after:  # 10 trials before, 2 devalued, then 10 with a press share of p
            presses = round(10 * p)
            firsts = ["pl"] * 10 + ["pl", "pl"] + ["pl"] * presses + ["em"] * (10 - presses)
            actions = [a for f in firsts for a in ((f, "em") if f == "pl" else (f, "pl", "em"))]
            out.append(trial_table(actions, ["mb"] * len(actions), mdp="replication"))
        return out

    from habitbench.studies.lever_press import abandonment

    low = devaluation_report(tables([0.1, 0.2, 0.1, 0.3, 0.2]), 10, 2)
    verdict = abandonment(low["p_pl_after_per_run"])
    assert low["p_pl_after"] == pytest.approx(0.18) and verdict["abandoned"]
    assert verdict["p_below_half"] < 0.01
    near = devaluation_report(tables([0.5, 0.4, 0.5, 0.6, 0.4]), 10, 2)
    assert near["p_pl_after"] == pytest.approx(0.48)
    assert not abandonment(near["p_pl_after_per_run"])["abandoned"]  # indifference
    assert near["p_pl_before"] == 1.0


def test_keramati_on_the_lever_press_uses_the_published_tree_and_tau_by_default(
    tmp_path: Path,
) -> None:
    from decision import DecisionLayer
    from habitbench.loop.config import resolve, with_task_defaults

    controller, _ = resolve("keramati", with_task_defaults("lever-press", "keramati", {}))
    layer = DecisionLayer.build(controller, 2, 0)
    assert type(layer.experts["mb"]).__name__ == "TreeSearchExpert"
    meta = layer.meta
    assert meta.params.tau_source == "replication" and meta.tau_s == 0.0  # mean of [0]
    # τ = 0.08 x the running mean of [0, w(S0,pl)=8, w(S1,em)=0, w(S0,em)=12]
    for state, action in [(0, PL), (1, EM), (0, EM)]:
        d = layer.decide(state)
        layer.learn(state, action, 0.0, 0, False, d)
    assert meta.tau_s == pytest.approx(0.08 * (0 + 8 + 0 + 12) / 4)
    # the user's --set wins over the task's default; other tasks get none of it
    assert with_task_defaults("lever-press", "keramati", {"roles.mb": "mb"})["roles.mb"] == "mb"
    assert with_task_defaults("conveyor", "keramati", {}) == {}


def test_cli_runs_keramati_on_lever_press_until_the_last_trial(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "lp"
    assert (
        main(
            [
                "run",
                "--task",
                "lever-press",
                "--controller",
                "keramati",
                "--case",
                "moderate",
                "--out",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    summary = json.loads((out / "summary.json").read_text())
    assert summary["task_stats"]["trials_completed"] == 100
    assert summary["decisions"] < 2500  # stopped by the task, not by --decisions
    rec = read_run(out / "run.bag")
    assert rec.decisions == summary["decisions"]
    assert trial_table(rec.actions, rec.experts, mdp="replication").trials == 100
    assert set(rec.actions) <= {"pl", "em"}


def test_the_task_states_the_foods_value_of_the_trial_under_way():
    """The replication sets its reward table to −1 before the first devalued trial; the task
    states that value (signal outcome_value) after the step that ends the trial before."""
    from tasks.lever_press import EM, PL, LeverPress, LeverPressConfig

    task = LeverPress(LeverPressConfig(trials=4, devaluation_trial=1, devalued_trials=1))
    assert task.step(PL).info["signals"] == {"outcome_value": 1.0}  # trial 0, food 1
    r = task.step(EM)  # trial 0 ends with food 1; trial 1 is devalued
    assert (r.reward, r.info["signals"]) == (1.0, {"outcome_value": -1.0})
    task.step(PL)
    r = task.step(EM)  # the devalued trial ends; trial 2 is in extinction
    assert (r.reward, r.info["signals"]) == (-1.0, {"outcome_value": 0.0})
