"""The ceiling and the floor of a comparison (decision/meta/oracle.py, tasks/controls.py),
and the common random numbers that make runs of two controllers on one seed paired."""

from __future__ import annotations

import numpy as np

from habitbench.loop.runner import RunSpec, run
from recording import read_run


def rewards(tmp_path, name: str, controller: str, **sets: str) -> tuple[np.ndarray, list]:
    out = tmp_path / name
    spec = RunSpec(
        controller=controller,
        case="devaluation",
        decisions=300,
        seed=5,
        sets={"task.shift_decision": "200", **sets},
    )
    run(spec, out)
    rec = read_run(out / "run.bag")
    return rec.rewards, list(rec.experts)


def test_the_oracle_draws_what_the_single_expert_draws_until_the_change(tmp_path):
    mf, _ = rewards(tmp_path, "mf", "mf")
    mb, _ = rewards(tmp_path, "mb", "mb")
    oracle, experts = rewards(
        tmp_path,
        "oracle",
        "oracle",
        **{"meta.change_decision": "200", "meta.before": "mf", "meta.after": "mb"},
    )
    # MF's stream depends on the seed and the role, not on the controller: paired runs
    assert np.array_equal(oracle[:200], mf[:200])
    assert experts[:200] == ["mf"] * 200 and experts[200:] == ["mb"] * 100
    assert not np.array_equal(oracle[200:], mf[200:])  # MB acts after the change
    # MB inside the oracle learned from MF's transitions: not MB alone's run
    assert not np.array_equal(oracle[200:], mb[200:])


def test_oracle_switch_gives_mb_k_decisions_from_the_change_on(tmp_path):
    _, experts = rewards(
        tmp_path, "sw", "oracle-switch", **{"meta.change_decision": "200", "meta.k": "50"}
    )
    assert experts == ["mf"] * 200 + ["mb"] * 50 + ["mf"] * 50


def test_the_random_criterion_shares_the_single_experts_streams(tmp_path):
    """MB+MF's MB draws MB alone's stream (unchanged by the role-keyed streams) and its MF
    MF alone's; a controller with MF only up to the change equals MF alone there."""
    from decision.layer import stream

    assert stream(7, "mf").spawn_key == (2,) and stream(7, "mb").spawn_key == (1,)
    assert stream(7, "meta").spawn_key == (0,)
    assert stream(7, "gate").spawn_key != stream(7, "mf").spawn_key  # any other role: its own


def test_the_negative_controls_ignore_their_input(tmp_path):
    _, experts = rewards(tmp_path, "push", "always-push")
    assert set(experts) == {"meta"}  # the meta-controller's own decisions, no expert's
    assert set(read_run(tmp_path / "push" / "run.bag").actions) == {"PA"}  # every decision
    rewards(tmp_path, "uni", "uniform")
    acts = np.array(read_run(tmp_path / "uni" / "run.bag").actions)
    for name in ("DN", "LC", "PA"):  # 300 draws: each share within 0.1 of 1/3 (> 3.5 sd)
        assert abs((acts == name).mean() - 1 / 3) < 0.1


def test_a_constant_action_the_task_lacks_is_refused(tmp_path):
    from habitbench_cli import main

    args = ["--controller", "constant", "--set", "meta.action=7", "--decisions", "5"]
    rc = main(["run", *args, "--out", str(tmp_path / "c")])
    assert rc == 2 and not (tmp_path / "c").exists()
