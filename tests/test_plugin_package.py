"""The plugin guide of docs/arbitration.md, as written: an external package that registers a
meta-controller by entry point, pip-installed, chosen by name on the CLI.

It is installed into a throwaway ``--target`` directory, never into the project's venv; the
CLI runs with that directory on ``PYTHONPATH``, where importlib.metadata finds its entry
points as it finds an installed package's."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from recording import read_run

REPO = Path(__file__).resolve().parent.parent
GUIDE = REPO / "docs" / "arbitration.md"
DIST = "habitbench-unsure"


def guide_files() -> dict[str, str]:
    """The files the guide shows, by the name in their ``plugin-file`` marker."""
    text = GUIDE.read_text()
    blocks = re.findall(r"<!-- plugin-file: (\S+) -->\n```\w*\n(.*?)```", text, re.S)
    return {name: body for name, body in blocks}


def _clean_env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}


def _pip(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "pip", *args],
        capture_output=True,
        text=True,
        timeout=300,
        env=_clean_env(),
    )


def _venv_distributions() -> set[str]:
    """Names of the distributions the venv's ``pip list`` shows (no PYTHONPATH)."""
    proc = _pip("list", "--format=json", "--disable-pip-version-check")
    assert proc.returncode == 0, proc.stderr
    return {d["name"].lower().replace("_", "-") for d in json.loads(proc.stdout)}


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    assert DIST not in _venv_distributions(), f"{DIST} is installed in the venv already"
    pkg = tmp_path_factory.mktemp("habitbench-unsure")
    for name, body in guide_files().items():
        (pkg / name).write_text(body)
    target = tmp_path_factory.mktemp("site")
    proc = _pip(
        "install",
        "-q",
        "--disable-pip-version-check",
        "--target",
        str(target),
        "--no-deps",
        "--no-build-isolation",
        str(pkg),
    )
    assert proc.returncode == 0, proc.stderr
    assert list(target.glob("habitbench_unsure-*.dist-info/entry_points.txt"))
    yield target
    assert DIST not in _venv_distributions()  # the venv never had it


def _cli(*args: str, cwd: Path, site: Path | None = None) -> subprocess.CompletedProcess[str]:
    # Run from a directory without the plugin's source: the plugin is found only as installed
    # (in the --target directory ``site``). The checkout follows it on the path, so the CLI
    # is this tree's even when the venv's editable install points at another worktree.
    env = _clean_env()
    env["PYTHONPATH"] = os.pathsep.join([*([str(site)] if site else []), str(REPO)])
    return subprocess.run(
        [sys.executable, "-m", "habitbench_cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=600,
        env=env,
    )


def test_the_guide_plugin_is_under_30_lines() -> None:
    files = guide_files()
    assert set(files) == {"habitbench_unsure.py", "pyproject.toml"}
    assert len(files["habitbench_unsure.py"].strip().splitlines()) < 30
    assert 'mb-if-unsure = "habitbench_unsure:MBIfUnsure"' in files["pyproject.toml"]


def test_installed_plugin_runs_by_name_and_appears_in_compare(
    installed: Path, tmp_path: Path
) -> None:
    proc = _cli(
        "run",
        "--controller",
        "mb-if-unsure",
        "--set",
        "meta.confidence=0.95",
        "--decisions",
        "300",
        "--seed",
        "2",
        "--no-progress",
        "--out",
        str(tmp_path / "run"),
        cwd=tmp_path,
        site=installed,
    )
    assert proc.returncode == 0, proc.stderr
    rec = read_run(tmp_path / "run" / "run.bag")
    assert rec.decisions == 300 and set(rec.experts) == {"mf", "mb"}  # both really acted
    assert rec.info["spec"]["controller"] == "mb-if-unsure"

    out = tmp_path / "cmp"
    proc = _cli(
        "compare",
        "--controllers",
        "mf,mb-if-unsure",
        "--case",
        "regular",
        "--seeds",
        "2",
        "--decisions",
        "300",
        "--no-progress",
        "--out",
        str(out),
        cwd=tmp_path,
        site=installed,
    )
    assert proc.returncode == 0, proc.stderr
    table = json.loads((out / "compare.json").read_text())["table"]["regular"]
    assert table["mb-if-unsure"]["runs"] == 2
    assert 0.0 < table["mb-if-unsure"]["mb_share"] < 1.0
    assert table["mf"]["planning_s"] == 0.0 < table["mb-if-unsure"]["planning_s"]
    assert "| mb-if-unsure | 2 |" in (out / "compare.md").read_text()
    assert (out / "compare.png").stat().st_size > 0


def test_unknown_controller_in_compare_is_one_line(tmp_path: Path) -> None:
    proc = _cli(
        "compare",
        "--controllers",
        "mf,no-such-criterion",
        "--seeds",
        "1",
        "--out",
        str(tmp_path / "cmp"),
        cwd=tmp_path,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0
    assert "unknown meta-controller 'no-such-criterion'" in proc.stderr
    assert not (tmp_path / "cmp").exists()  # refused before any run
