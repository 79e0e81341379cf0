"""The floor benchmark's loop is the task: written apart from ``tasks/`` and ``decision/``,
it must give the project's MF run exactly, reward for reward (a second reading of the
conveyor's rules, the paper timing's jitter, the memories and Q-learning)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import floor  # noqa: E402


@pytest.mark.parametrize("seed", [0, 5])
def test_the_floor_loop_gives_the_projects_run_exactly(tmp_path, seed):
    mine = floor.floor_mf(seed, 2500)
    summary, rec = floor.project_run(seed, 2500, "decisions", tmp_path / "run")
    assert floor.matches(mine, rec)
    assert (mine.pushed, mine.missed) == (summary["blocks_pushed"], summary["blocks_missed"])
    assert 400 < sum(mine.rewards) < 460  # a learned habit, not a degenerate run


def test_the_comparison_sees_one_changed_reward(tmp_path):
    mine = floor.floor_mf(0, 300)
    _, rec = floor.project_run(0, 300, "decisions", tmp_path / "run")
    mine.rewards[150] += 1e-12
    assert not floor.matches(mine, rec)


def test_mb_rest_of_loop_times_every_plan_inside_the_decision(tmp_path):
    """The split of an MB decision into its plans and the rest: the wrapper sees the plans
    (a run without them would give None), and they are a part of the whole, not all of it."""
    split = floor.mb_rest_of_loop(0, 200, tmp_path / "run")
    assert split is not None
    whole_us, plans_us = split
    assert 0 < plans_us < whole_us
