"""The lever-press task against its spec, and keramati's published pattern on it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from habitbench.cli import main
from habitbench.errors import ConfigError
from habitbench.runner import RunSpec, run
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


def test_transitions_rewards_and_trials_follow_the_spec() -> None:
    task = LeverPress(LeverPressConfig(trials=3, devaluation_trial=2))
    r = task.step(EM)  # S0 + em: empty magazine, the trial ends unrewarded
    assert (r.perceptions, r.reward, r.terminal, task.trial) == ((0,), 0.0, True, 1)
    r = task.step(PL, decision_time_s=0.25)  # S0 + pl -> S1
    assert (r.perceptions, r.reward, r.terminal) == ((1,), 0.0, False)
    assert r.action_start_ns - r.start_ns == 250_000_000 and r.end_ns - r.action_start_ns == 10**9
    r = task.step(PL)  # S1 + pl -> S1
    assert (r.perceptions, r.reward, r.terminal) == ((1,), 0.0, False)
    r = task.step(EM)  # S1 + em: food, end of trial 1
    assert (r.perceptions, r.reward, r.terminal, task.trial) == ((0,), 1.0, True, 2)
    assert not task.finished
    task.step(PL)
    r = task.step(EM)  # trial 2 >= devaluation_trial: the food is worth nothing
    assert (r.reward, r.terminal, task.finished) == (0.0, True, True)
    assert task.sim_time_ns == 6 * 10**9 + 250_000_000
    with pytest.raises(RuntimeError):
        task.step(PL)


def test_replication_variant_keeps_an_empty_magazine_in_the_trial() -> None:
    task = LeverPress(LeverPressConfig(empty_magazine_ends_trial=False))
    r = task.step(EM)
    assert (r.perceptions, r.terminal, task.trial) == ((0,), False, 0)


def test_cases_and_bad_parameters() -> None:
    entry = get_task("lever-press")
    assert tuple(entry.cases) == ("moderate", "extensive")
    assert CASES["moderate"] == {"trials": 100, "devaluation_trial": 40}
    assert CASES["extensive"] == {"trials": 300, "devaluation_trial": 240}
    with pytest.raises(ConfigError, match="devaluation_trial"):
        LeverPress(LeverPressConfig(trials=10, devaluation_trial=11))


def test_trial_table_from_actions() -> None:
    actions = ["pl", "em", "em", "pl", "pl", "em"]
    experts = ["mb", "mf", "mf", "mf", "mb", "mf"]
    t = trial_table(actions, experts)
    assert t.trials == 3
    assert t.first_action.tolist() == [PL, EM, PL]
    assert t.first_expert == ["mb", "mf", "mf"] and t.s1_expert == ["mf", "", "mb"]
    t = trial_table(["em", "pl", "em"], ["mb", "mb", "mf"], empty_magazine_ends_trial=False)
    assert t.trials == 1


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
    assert trial_table(rec.actions, rec.experts).trials == 100
    assert set(rec.actions) <= {"pl", "em"}


def _report(tmp_path: Path, case: str, sets: dict[str, str], seeds: int) -> dict:
    tables = []
    for seed in range(seeds):
        out = tmp_path / f"{case}-{seed}"
        run(
            RunSpec(controller="keramati", task="lever-press", case=case, seed=seed, sets=sets), out
        )
        rec = read_run(out / "run.bag")
        tables.append(trial_table(rec.actions, rec.experts))
    return devaluation_report(tables, CASES[case]["devaluation_trial"])


#: the original's deliberation time (τ = 0.08 s per 1-s step) and a slower-settling habit
REPRODUCTION = {"meta.tau_source": "fixed", "mf.obs_noise": "10"}
SEEDS = 12


@pytest.mark.slow
def test_keramati_reproduces_the_published_devaluation_pattern(tmp_path: Path) -> None:
    moderate = _report(tmp_path, "moderate", REPRODUCTION, SEEDS)
    extensive = _report(tmp_path, "extensive", REPRODUCTION, SEEDS)
    # before devaluation the animal presses with p ≈ 0.6-0.7 (published)
    assert 0.55 <= moderate["p_pl_before"] <= 0.8
    assert 0.55 <= extensive["p_pl_before"] <= 0.8
    # moderate training: still goal-directed at devaluation, the press is abandoned (→ 0.5)
    assert moderate["mb_at_devaluation"] > 0.8
    assert moderate["p_pl_after"] < moderate["p_pl_before"] - 0.08
    # extensive training: control became habitual in between, and the press persists
    assert extensive["shift_trial"] is not None
    assert CASES["moderate"]["devaluation_trial"] < extensive["shift_trial"] < 240
    assert extensive["mb_at_devaluation"] < 0.2
    assert extensive["p_pl_after"] > extensive["p_pl_before"] - 0.05


@pytest.mark.slow
def test_cheap_deliberation_never_gives_way_to_habit(tmp_path: Path) -> None:
    """With τ = MB's own modelled latency (tens of µs per 1-s action), VPI always pays."""
    r = _report(tmp_path, "extensive", {"mf.obs_noise": "10"}, 4)
    assert r["shift_trial"] is None and r["mb_at_devaluation"] == 1.0
