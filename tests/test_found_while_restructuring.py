"""Bugs found while the house was rebuilt: each test failed on the code before it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from habitbench.loop.episode import Episode
from habitbench.loop.runner import Run, RunSpec, run
from habitbench_cli import main
from habitbench_errors import ConfigError
from recording import topics as T
from tasks.conveyor import ConveyorConfig, ReferenceConveyor


def test_a_reset_after_a_speed_shift_restarts_at_the_configured_speed() -> None:
    task = ReferenceConveyor(ConveyorConfig(belt_speed=8.0))
    for _ in range(3):
        task.step(0)
    task.set_parameter("belt_speed", 13.2)
    task.step(0)
    task.reset()
    assert task.config.belt_speed == 8.0 and task.belt.speed == 8.0
    fresh = ReferenceConveyor(ConveyorConfig(belt_speed=8.0))
    assert [task.step(2).reward for _ in range(40)] == [fresh.step(2).reward for _ in range(40)]


@pytest.mark.parametrize("text", ["ture", "2", "flase", ""])
def test_a_task_boolean_that_is_not_true_or_false_is_refused(
    text: str, tmp_path: Path, capsys
) -> None:
    code = main(
        [
            "run",
            "--task",
            "lever-press",
            "--case",
            "moderate",
            "--controller",
            "mf",
            "--set",
            f"task.empty_magazine_ends_trial={text}",
            "--out",
            str(tmp_path / "r"),
            "--no-progress",
        ]
    )
    assert code == 2
    assert "empty_magazine_ends_trial" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("text, value", [("yes", True), ("on", True), ("0", False), ("no", False)])
def test_task_booleans_read_as_expert_parameters_do(text: str, value: bool) -> None:
    ep = Episode("lever-press", "reference", "moderate", {"empty_magazine_ends_trial": text}, 0)
    assert ep.config.empty_magazine_ends_trial is value


def test_the_lever_press_study_reads_the_trial_rule_the_run_used(tmp_path: Path) -> None:
    """`yes` means true for the run; the analysis used to read it as false and so split the
    run into other trials than the task played."""
    reports = {}
    for text in ("true", "yes"):
        out = tmp_path / text
        assert (
            main(
                [
                    "lever-press",
                    "--seeds",
                    "1",
                    "--set",
                    "task.mdp=episodic",
                    "--set",
                    f"task.empty_magazine_ends_trial={text}",
                    "--out",
                    str(out),
                ]
            )
            == 0
        )
        reports[text] = json.loads((out / "lever_press.json").read_text())["report"]
    assert reports["yes"] == reports["true"]


def test_a_task_that_raises_mid_run_is_still_closed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    closed: list[bool] = []
    calls = {"n": 0}
    original = ReferenceConveyor.step

    def failing_step(self, action, decision_time_s=0.0):
        calls["n"] += 1
        if calls["n"] == 10:
            raise RuntimeError("the world broke")
        return original(self, action, decision_time_s)

    monkeypatch.setattr(ReferenceConveyor, "step", failing_step)
    monkeypatch.setattr(ReferenceConveyor, "close", lambda self: closed.append(True))
    runner = Run(RunSpec(controller="mf", decisions=50))
    (tmp_path / "r").mkdir()
    with pytest.raises(RuntimeError, match="the world broke"):
        runner.execute(tmp_path / "r")
    assert closed == [True]


def test_the_runner_records_the_state_each_decision_was_made_in(tmp_path: Path) -> None:
    """/habitbench/state at a decision's stamp is the state it was made in (as the live sim
    node records it), not the state after it."""
    from rosbags.rosbag1 import Reader

    run(RunSpec(controller="random", decisions=60, seed=5), tmp_path / "r")
    with Reader(tmp_path / "r/run.bag") as reader:
        wanted = (T.STATE, T.ACTION, T.LATENCY)
        conns = [c for c in reader.connections if c.topic in wanted]
        msgs: dict[str, list] = {t: [] for t in wanted}
        from recording import deserialize

        for c, _, raw in reader.messages(connections=conns):
            msgs[c.topic].append(deserialize(raw, c.msgtype))
    states = [np.asarray(m.data).tobytes() for m in msgs[T.STATE]]
    actions = [m.data for m in msgs[T.ACTION]]
    latencies = [m.data for m in msgs[T.LATENCY]]
    replay = Episode("conveyor", "reference", "regular", {}, 5)
    replay.begin()
    expected = []
    for name, latency in zip(actions, latencies, strict=True):
        expected.append(np.asarray(replay.perception.state_array(), np.uint8).tobytes())
        replay.step(replay.actions.index(name), latency)
    assert len(states) == 60 and states[0] == bytes(16)  # nothing perceived yet
    assert states == expected


def test_a_case_change_outside_the_run_is_refused_before_anything_runs(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="shift_decision|outside"):
        Run(RunSpec(case="speed-shift", decisions=300))
