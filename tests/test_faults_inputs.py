"""Inputs that cannot hurt: every number bounded and finite, every grid value and ``--out``
checked before any work starts; one line, exit 2, nothing left behind (issue 13)."""

from __future__ import annotations

import functools
import math
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from habitbench.errors import ConfigError
from habitbench.limits import MAX_DECISIONS, MAX_RATE, MAX_TIMEOUT_S
from habitbench.loop.runner import RunSpec
from habitbench_cli import main

REPO = Path(__file__).resolve().parents[1]


def cli(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str]:
    try:
        rc = main(list(args))
    except SystemExit as exc:  # argparse's own refusals
        rc = int(exc.code or 0)
    return rc, capsys.readouterr().err


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--decisions", "1000000000000"], "at most 10000000"),
        (["--decision-timeout", "inf"], "finite number"),
        (["--decision-timeout", "1e300"], "at most 86400"),
        (["--time-scale", "nan"], "finite number"),
        (["--set", "task.belt_length=nan"], "belt_length"),
        (["--set", "task.belt_length=inf"], "belt_length"),
        (["--set", "task.action_cost=nan"], "action_cost"),
        (["--set", "mf.alpha=nan"], "mf.alpha must be a finite number"),
    ],
)
def test_a_bad_number_is_refused_before_the_run(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, args: list[str], says: str
) -> None:
    out = tmp_path / "out"
    rc, err = cli(capsys, "run", "--decisions", "20", *args, "--out", str(out))
    assert rc == 2 and says in one_line(err)
    assert not out.exists()  # nothing left behind


@pytest.mark.parametrize("speed", ["1e300", "1e9"])
def test_a_huge_belt_speed_is_refused_not_a_hang(tmp_path: Path, speed: str) -> None:
    """On the old main this ran for minutes (a loop over every block that passed): in a
    subprocess, so that a regression fails at the timeout instead of hanging the suite."""
    r = subprocess.run(
        [sys.executable, "-m", "habitbench_cli", "run", "--decisions", "20"]
        + ["--set", f"task.belt_speed={speed}", "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=REPO,
    )
    line = one_line(r.stderr)
    # 1e300 is past every real value's magnitude bound (issue 26), 1e9 past the belt's
    assert r.returncode == 2 and ("blocks per second" in line or "magnitude" in line)
    assert not (tmp_path / "o").exists()


def test_the_bounds_are_in_the_help(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert f"at most {MAX_DECISIONS:,}" in text and f"at most {MAX_TIMEOUT_S:g}" in text
    with pytest.raises(SystemExit):
        main(["ros", "sim", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert f"at most {MAX_RATE:g}" in text


@pytest.mark.parametrize("rate", ["inf", "1e300", "nan"])
def test_ros_sim_refuses_an_unbounded_rate_before_ros_starts(
    capsys: pytest.CaptureFixture[str], rate: str
) -> None:
    rc, err = cli(capsys, "ros", "sim", "--mode", "realtime", "--rate", rate)
    assert rc == 2 and "--rate" in one_line(err)


def test_the_api_checks_the_same_bounds() -> None:
    from ros1_bridge.sim_options import SimOptions

    for spec in (
        RunSpec(decisions=10**12),
        RunSpec(decision_timeout_s=math.inf),
        RunSpec(time_scale=math.nan),
    ):
        with pytest.raises(ConfigError):
            spec.validate()
    with pytest.raises(ConfigError, match="--rate"):
        SimOptions(mode="realtime", rate=math.inf).validate()
    with pytest.raises(ConfigError, match="belt_speed"):
        RunSpec(sets={"task.belt_speed": "1e9"}).check()


def test_a_bad_grid_value_is_refused_before_any_point_runs(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    out = tmp_path / "sweep"
    rc, err = cli(
        capsys, "sweep", "--grid", "mf.alpha=0.1,abc", "--decisions", "20", "--out", str(out)
    )
    assert rc == 2 and "mf.alpha must be a float, got 'abc'" in one_line(err)
    assert not out.exists()  # the valid point did not run first
    rc, err = cli(capsys, "paper", "--quick", "--set", "task.action_cost=nan", "--out", str(out))
    assert rc == 2 and "action_cost" in one_line(err) and not out.exists()


@pytest.mark.parametrize(
    "command",
    [
        ["lever-press"],
        ["two-step"],
        ["compare", "--controllers", "mf"],
        ["sweep", "--grid", "mf.alpha=0.1"],
        ["map"],
        ["paper"],
    ],
)
def test_a_huge_seed_count_is_refused_before_any_run(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, command: list[str]
) -> None:
    """Every command that runs seeds bounds them (the lever-press study's own argparse took
    any integer)."""
    out = tmp_path / "out"
    option = "--agents" if command[0] == "two-step" else "--seeds"
    rc, err = cli(capsys, *command, option, "1000000000", "--out", str(out))
    assert rc == 2 and "at most 100000" in one_line(err)
    assert not out.exists()


OUT_COMMANDS = {
    "run": ["run", "--decisions", "5"],
    "paper": ["paper", "--quick"],
    "sweep": ["sweep", "--grid", "mf.alpha=0.1", "--decisions", "5", "--seeds", "1"],
    "compare": ["compare", "--controllers", "mf", "--seeds", "1", "--decisions", "5"],
    "map": ["map", "--seeds", "2", "--decisions", "20"],
    "lever-press": ["lever-press", "--seeds", "1"],
    "two-step": ["two-step", "--agents", "1"],
    "analyze": ["analyze", "NOBAG"],
    "render": ["render", "NOBAG"],
}


@pytest.mark.parametrize("command", sorted(OUT_COMMANDS))
def test_out_that_is_a_file_or_under_a_file_is_refused_in_one_line(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, command: str
) -> None:
    afile = tmp_path / "afile"
    afile.write_text("x")
    args = [a.replace("NOBAG", str(tmp_path)) for a in OUT_COMMANDS[command]]
    targets = [afile / "x"] if command == "render" else [afile, afile / "x"]
    if command == "render":
        targets.append(tmp_path)  # a directory where a file is wanted
    for target in targets:
        rc, err = cli(capsys, *args, "--out", str(target))
        line = one_line(err)
        assert rc == 2 and line.startswith("habitbench: error: ") and str(target) in line
    assert afile.read_text() == "x" and sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


def _as_nobody() -> list[str] | None:
    """A command prefix that runs as an unprivileged user (root bypasses file modes)."""
    if os.geteuid() != 0:
        return []
    setpriv = shutil.which("setpriv")
    if setpriv is None:
        return None
    return [setpriv, "--reuid=65534", "--regid=65534", "--clear-groups"]


@functools.cache
def _nobody_can_import(prefix: tuple[str, ...]) -> bool:
    """Can the unprivileged user run this checkout at all (its path readable by others)?"""
    env = {**os.environ, "HOME": "/tmp", "PYTHONPATH": str(REPO)}
    r = subprocess.run(
        [*prefix, sys.executable, "-c", "import habitbench_cli"],
        env=env,
        capture_output=True,
        cwd="/tmp",
        timeout=120,
    )
    return r.returncode == 0


@pytest.mark.parametrize("command", sorted(OUT_COMMANDS))
def test_out_in_a_directory_the_user_cannot_write_is_refused_in_one_line(
    tmp_path: Path, command: str
) -> None:
    prefix = _as_nobody()
    if prefix is None:
        pytest.skip("running as root without setpriv: no unprivileged user to test with")
    if prefix and not _nobody_can_import(tuple(prefix)):
        pytest.skip(
            f"the unprivileged user cannot import habitbench from {REPO} (a parent directory "
            "is not readable by others, e.g. a mktemp -d clone): nothing of --out is tested"
        )
    # pytest's tmp_path lies under a 0700 directory of root's: the unprivileged user could
    # not even reach it. A directory of its own under /tmp, readable by all, writable by root
    # only, is what the test is about.
    locked = Path(tempfile.mkdtemp(prefix="habitbench-locked-", dir="/tmp"))
    try:
        locked.chmod(0o755)
        # a new directory (or file) in it, and (for directory outputs) the directory itself
        targets = [locked / ("x.gif" if command == "render" else "x")]
        if command != "render":
            targets.append(locked)
        args = [a.replace("NOBAG", str(locked)) for a in OUT_COMMANDS[command]]
        env = {**os.environ, "HOME": "/tmp", "PYTHONPATH": str(REPO)}
        for target in targets:
            r = subprocess.run(
                [*prefix, sys.executable, "-m", "habitbench_cli", *args, "--out", str(target)],
                capture_output=True,
                text=True,
                timeout=120,
                cwd=locked,
                env=env,
            )
            assert r.returncode == 2, r.stderr
            assert f"permission denied ({locked})" in one_line(r.stderr).lower()
            assert list(locked.iterdir()) == []
    finally:
        shutil.rmtree(locked)
