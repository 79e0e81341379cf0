"""The two-step signature (stay probabilities, Daw et al. 2011's regression) on scripted
choosers with a known effect, on the real task's transitions and rewards."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from habitbench.studies.two_step import signature, stay_design, stay_probabilities
from habitbench_cli import main
from tasks.two_step import TwoStep, TwoStepConfig, TwoStepTrials


def test_design_and_stay_probabilities_by_hand() -> None:
    t = TwoStepTrials(
        first_choice=np.array([0, 0, 1, 1, 1]),
        common=np.array([True, False, True, True, False]),
        rewarded=np.array([True, True, False, True, False]),
        first_expert=["mb"] * 5,
    )
    stay, x = stay_design(t)
    assert stay.tolist() == [1, 0, 1, 1]  # 0→0, 0→1, 1→1, 1→1
    # previous trials 0..3: reward ±1, transition ±1 (common +1), their product
    assert x.tolist() == [[1, 1, 1, 1], [1, 1, -1, -1], [1, -1, 1, -1], [1, 1, 1, 1]]
    assert stay_probabilities(t) == {
        "rewarded common": 1.0,  # after trials 0 and 3: stayed both times
        "rewarded rare": 0.0,  # after trial 1: switched
        "unrewarded common": 1.0,  # after trial 2: stayed
        "unrewarded rare": pytest.approx(float("nan"), nan_ok=True),  # never occurred
    }


def _scripted(rule: str, seed: int, trials: int = 201, noise: float = 0.4) -> TwoStepTrials:
    """A chooser that follows ``rule`` with probability 1 − noise, else picks at random, on
    the task itself (its transitions and drifting rewards); stage 2 picks at random."""
    task = TwoStep(TwoStepConfig(trials=trials), seed=seed)
    rng = np.random.default_rng(1000 + seed)
    choice, common, rewarded = [], [], []
    a = int(rng.integers(2))
    for t in range(trials):
        if t:
            if rule == "mb":  # stay after rewarded common or unrewarded rare
                stay = rewarded[-1] == common[-1]
            else:  # "mf": stay after a reward
                stay = rewarded[-1]
            a = choice[-1] if stay else 1 - choice[-1]
            if rng.random() < noise:
                a = int(rng.integers(2))
        r1 = task.step(a)
        r2 = task.step(int(rng.integers(2)))
        choice.append(a)
        common.append(bool(r1.info["common"]))
        rewarded.append(r2.reward > 0)
    return TwoStepTrials(np.array(choice), np.array(common), np.array(rewarded), ["x"] * trials)


def test_an_mb_like_chooser_gives_the_interaction_only() -> None:
    s = signature([_scripted("mb", k) for k in range(20)])
    inter, reward = s.coefficients["reward:transition"], s.coefficients["reward"]
    assert inter["mean"] > 0.5 and inter["p"] < 1e-8
    assert reward["p"] > 0.01 and abs(reward["mean"]) < 0.2
    # stay 1 − noise/2 = 0.8 where the rule stays, noise/2 = 0.2 where it switches
    assert s.stay["rewarded common"]["mean"] == pytest.approx(0.8, abs=0.05)
    assert s.stay["rewarded rare"]["mean"] == pytest.approx(0.2, abs=0.05)
    assert s.stay["unrewarded rare"]["mean"] == pytest.approx(0.8, abs=0.05)


def test_an_mf_like_chooser_gives_the_reward_main_effect_only() -> None:
    s = signature([_scripted("mf", k) for k in range(20)])
    inter, reward = s.coefficients["reward:transition"], s.coefficients["reward"]
    assert reward["mean"] > 0.5 and reward["p"] < 1e-8
    assert inter["p"] > 0.01 and abs(inter["mean"]) < 0.2
    assert s.stay["rewarded rare"]["mean"] == pytest.approx(0.8, abs=0.05)
    assert s.stay["unrewarded common"]["mean"] == pytest.approx(0.2, abs=0.05)


def test_the_study_reads_its_bags_and_writes_a_deterministic_figure(tmp_path: Path) -> None:
    args = ["two-step", "--controllers", "mb,random", "--agents", "3", "--set", "task.trials=40"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    assert main([*args, "--out", str(tmp_path / "b")]) == 0
    for suffix in (".png", ".json"):
        a = (tmp_path / "a" / "two_step_regular").with_suffix(suffix).read_bytes()
        b = (tmp_path / "b" / "two_step_regular").with_suffix(suffix).read_bytes()
        assert a.replace(b"/a", b"/b") == b  # (the JSON names its --out)
    assert "| MB |" in (tmp_path / "a" / "two_step_regular.md").read_text()


def test_the_command_refuses_bad_input_in_one_line_before_any_run(tmp_path: Path, capsys) -> None:
    bad_inputs = (
        ["--agents", "0"],
        ["--agents", str(10**9)],
        ["--controllers", "mb,mb"],
        ["--controllers", "nosuch"],
        ["--set", "mf.alpha=0_1"],
    )
    for bad in bad_inputs:
        assert _rc(["two-step", *bad, "--out", str(tmp_path / "x")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "Traceback" not in err, (bad, err)
        assert not (tmp_path / "x").exists()
    (tmp_path / "file").write_text("")
    assert _rc(["two-step", "--out", str(tmp_path / "file")]) == 2


def _rc(argv: list[str]) -> int:
    """The exit status, whether argparse refuses (SystemExit) or the command returns it."""
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
