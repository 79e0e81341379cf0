"""The headless runner end to end: bags, summaries, determinism, learning, bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag1 import Reader

from habitbench.loop.metrics import summarize
from habitbench.loop.runner import RunSpec, run
from habitbench_cli import main
from recording import read_run
from recording import topics as T
from tasks.conveyor import BELT_SPEED_TOPIC, BLOCKS_TOPIC
from tasks.registry import get_task

OPTIMAL_SLOPE = 0.97 / 5


def raw_messages(bag: Path) -> list[tuple[str, int, bytes]]:
    with Reader(bag) as reader:
        return [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()]


def test_bag_has_the_documented_topics_one_message_per_decision(tmp_path: Path) -> None:
    summary = run(RunSpec(controller="random", decisions=300, seed=3), tmp_path / "r")
    rec = read_run(tmp_path / "r" / "run.bag")
    assert rec.decisions == 300
    with Reader(tmp_path / "r" / "run.bag") as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        types = {c.topic: c.msgtype for c in reader.connections}
    for topic in T.PER_DECISION:
        assert counts[topic] == 300, topic
        assert types[topic] == T.TYPES[topic]
    # the task's own per-decision topics, with the types its plugin declares
    for topic in (BLOCKS_TOPIC, BELT_SPEED_TOPIC):
        assert counts[topic] == 300, topic
        assert types[topic] == get_task("conveyor").topics[topic]
    # run_info at the start and at the end (its status and the decisions made)
    assert counts[T.CLOCK] == 301 and counts[T.RUN_INFO] == 2
    assert rec.complete and rec.status == "ok" and rec.declared == 300
    assert rec.indices.tolist() == list(range(300)) and rec.gaps == []
    assert set(rec.actions) <= {"DN", "LC", "PA"}
    assert set(rec.experts) == {"mf", "mb"}
    assert rec.info["spec"]["controller"] == "random"
    assert np.all(np.diff(rec.clock_ns) > 0)  # sim time only moves forward
    # the summary recomputed from the bag alone equals the runner's
    again = summarize(
        rec.rewards,
        rec.experts,
        rec.latencies,
        rec.clock_ns[-1] * 1e-9,
        tuple(rec.columns["blocks"][-1]),
        None,
        float(rec.expert_cost[:, rec.cost_roles.index("mb")].clip(0).sum()),
    )
    for key in (
        "cumulative_reward",
        "slope_last15",
        "blocks_pushed",
        "blocks_missed",
        "expert_share",
        "sim_time_s",
        "deciding_time_s",
        "planning_time_s",
    ):
        assert again[key] == pytest.approx(summary[key], rel=1e-12), key


@pytest.mark.parametrize("controller", ["mf", "mb", "random"])
def test_same_seed_same_bits_other_seed_other_run(tmp_path: Path, controller: str) -> None:
    spec = RunSpec(
        controller=controller,
        decisions=400,
        seed=11,
        case="speed-shift",
        sets={"task.shift_decision": "200"},
    )
    run(spec, tmp_path / "a")
    run(spec, tmp_path / "b")
    assert (tmp_path / "a/summary.json").read_bytes() == (tmp_path / "b/summary.json").read_bytes()
    assert raw_messages(tmp_path / "a/run.bag") == raw_messages(tmp_path / "b/run.bag")
    run(
        RunSpec(
            controller=controller,
            decisions=400,
            seed=12,
            case="speed-shift",
            sets={"task.shift_decision": "200"},
        ),
        tmp_path / "c",
    )
    assert raw_messages(tmp_path / "a/run.bag") != raw_messages(tmp_path / "c/run.bag")


def test_speed_shift_summary_fields(tmp_path: Path) -> None:
    s = run(
        RunSpec(
            controller="mf",
            decisions=1000,
            seed=0,
            case="speed-shift",
            sets={"task.shift_decision": "500"},
        ),
        tmp_path / "r",
    )
    assert s["shift_decision"] == 500
    assert s["loss_at_shift"] == pytest.approx(s["slope_before_shift"] - s["slope_after_shift"])
    rec = read_run(tmp_path / "r/run.bag")
    speed = rec.columns["belt_speed"]
    assert set(speed[:500]) == {8.0} and set(speed[500:]) == {13.2}


def test_mf_learns_the_task_over_10_seeds(tmp_path: Path) -> None:
    slopes = [
        run(RunSpec(controller="mf", seed=s), tmp_path / f"s{s}")["slope_last15"] for s in range(10)
    ]
    assert np.mean(slopes) >= 0.8 * OPTIMAL_SLOPE, slopes


def _cli(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code = main(args)
    return code, capsys.readouterr().err


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--decisions", "-5"], "--decisions"),
        (["--decisions", "2.5"], "--decisions"),
        (["--controller", "no-such"], "unknown meta-controller 'no-such'"),
        (["--set", "alpha=2"], "mf.alpha=2.0 is out of range"),
        (["--set", "mb.alpha=0.5"], "unknown component 'mb'"),
        (["--set", "nonsense"], "KEY=VALUE"),
        (["--set", "task.belt_speed=-1"], "belt_speed"),
        (["--time-model", "fast"], "--time-model"),
    ],
)
def test_bad_options_give_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], needle: str
) -> None:
    out = tmp_path / "out"
    try:
        code, err = _cli(["run", "--out", str(out), *args], capsys)
    except SystemExit as exc:  # argparse errors exit directly
        code, err = exc.code, capsys.readouterr().err
    assert code == 2
    assert needle in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not out.exists() or not any(out.iterdir())


def test_used_or_unwritable_out_is_refused_and_left_untouched(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    used = tmp_path / "used"
    used.mkdir()
    (used / "run.bag").write_bytes(b"precious")
    code, err = _cli(["run", "--out", str(used), "--decisions", "10"], capsys)
    assert code == 2 and "already holds files" in err
    assert (used / "run.bag").read_bytes() == b"precious"
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    code, err = _cli(["run", "--out", str(blocker / "sub"), "--decisions", "10"], capsys)
    assert code == 2 and "cannot create --out" in err
    assert len(err.strip().splitlines()) == 1


def test_console_script_help_describes_every_option() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "habitbench_cli", "run", "--help"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    for option in (
        "--controller",
        "--backend",
        "--case",
        "--decisions",
        "--seed",
        "--out",
        "--set",
        "--time-model",
        "task.shift_decision",
        "task.shift_speed",
    ):
        assert option in out


def test_cli_run_writes_bag_and_summary(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(
        [
            "run",
            "--controller",
            "random",
            "--case",
            "speed-shift",
            "--decisions",
            "300",
            "--set",
            "task.shift_decision=150",
            "--out",
            str(tmp_path / "r"),
            "--no-progress",
        ]
    )
    assert code == 0
    shown = json.loads(capsys.readouterr().out)
    summary = json.loads((tmp_path / "r/summary.json").read_text())
    assert shown["cumulative_reward"] == summary["cumulative_reward"]
    assert summary["status"] == "ok" and summary["decisions"] == 300
    for key in (
        "cumulative_reward",
        "slope_last15",
        "decisions",
        "sim_time_s",
        "blocks_pushed",
        "blocks_missed",
        "expert_share",
        "slope_before_shift",
        "loss_at_shift",
    ):
        assert key in summary


def test_a_checked_spec_is_resolved_once_parent_and_worker(monkeypatch) -> None:
    """A sweep checks each point in the parent (RunSpec.check); the spec, pickled to its
    worker, carries that resolution to the run: the controller is resolved once, not again
    by Run. A change of the spec's settings is a new resolution (the cache is keyed on them)."""
    import pickle

    from habitbench.loop import runner as runner_module

    calls: list[str] = []
    real = runner_module.resolve

    def counting(controller, assignments):
        calls.append(controller)
        return real(controller, assignments)

    monkeypatch.setattr(runner_module, "resolve", counting)
    spec = RunSpec(controller="mf", decisions=10, sets={"mf.alpha": "0.3"})
    spec.check()
    in_worker = pickle.loads(pickle.dumps(spec))
    run_ = runner_module.Run(in_worker)
    try:
        assert calls == ["mf"]
        assert run_.controller.roles["mf"].params.alpha == 0.3
    finally:
        run_.episode.close()
    spec.sets["mf.alpha"] = "0.4"  # RunSpec is frozen, its map is not
    assert spec.resolved()[0].roles["mf"].params.alpha == 0.4 and calls == ["mf", "mf"]


def test_a_run_from_the_command_line_loads_no_statistics_or_plotting(tmp_path: Path) -> None:
    """``habitbench run`` (and every command's ``--help``) imports neither SciPy nor
    matplotlib: importing them cost twice the default run itself. Only the commands that
    compute verdicts or draw load them, when they do."""
    out_dir = str(tmp_path / "r")
    code = (
        "import sys\n"
        "from habitbench_cli import main\n"
        f"rc = main(['run', '--no-progress', '--decisions', '20', '--out', {out_dir!r}])\n"
        "print(rc, sorted(m for m in ('scipy', 'matplotlib') if m in sys.modules))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=tmp_path
    ).stdout.split("\n")
    assert out[-2] == "0 []", out
