"""The examples of docs/extending.md, as written, run through the command line."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "extending.md"


def doc_files() -> dict[str, str]:
    """The files the page shows, by the name in their ``plugin-file`` marker."""
    blocks = re.findall(r"<!-- plugin-file: (\S+) -->\n```\w*\n(.*?)```", DOC.read_text(), re.S)
    return dict(blocks)


def test_the_expert_example_fills_a_role_by_module_and_class(tmp_path: Path) -> None:
    (tmp_path / "greedy.py").write_text(doc_files()["greedy.py"])
    env = {"PYTHONPATH": f"{tmp_path}:{ROOT}", "PATH": "/usr/bin:/bin"}
    out = tmp_path / "r"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "habitbench_cli",
            "run",
            "--controller",
            "mf",
            "--set",
            "roles.mf=greedy:Greedy",
            "--set",
            "mf.epsilon=0.05",
            "--decisions",
            "400",
            "--out",
            str(out),
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["decisions"] == 400 and summary["expert_share"] == {"mf": 1.0}
    # its parameters are validated like the built-ins'
    bad = subprocess.run(
        [
            sys.executable,
            "-m",
            "habitbench_cli",
            "run",
            "--controller",
            "mf",
            "--set",
            "roles.mf=greedy:Greedy",
            "--set",
            "mf.epsilon=2",
            "--out",
            str(tmp_path / "bad"),
        ],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=300,
    )
    assert bad.returncode == 2 and "epsilon" in bad.stderr
