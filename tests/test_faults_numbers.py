"""Numbers parsed strictly and bounded by what a run's arithmetic holds; settings of the
wrong shape and malformed plugin names refused in one line (issue 26, "silently wrong
numbers" and "tracebacks")."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from decision.base import MAX_MAGNITUDE, coerce_value, parse_number
from decision.errors import ParameterError
from habitbench.outputs import json_ready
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


@pytest.mark.parametrize("text", ["0_1", "1_0e-1", "1__0", "٣", "0x10", "1e", ".", "1 0"])
def test_python_float_spellings_that_are_not_plain_decimals_are_refused(text: str) -> None:
    with pytest.raises(ParameterError, match="plain decimal"):
        parse_number("x", text)


def test_plain_decimals_parse_as_before() -> None:
    for text, value in [("0.1", 0.1), ("1e-3", 1e-3), ("-2", -2.0), (".5", 0.5), ("1.", 1.0)]:
        assert parse_number("x", text) == value
    assert parse_number("n", "12", int) == 12
    with pytest.raises(ParameterError):
        parse_number("n", "1_2", int)


@pytest.mark.parametrize(
    "args",
    [
        ["run", "--set", "mf.alpha=0_1"],  # the reproducer: ran with α = 1.0
        ["run", "--set", "mf.alpha=1_0e-1"],
        ["run", "--set", "task.belt_speed=8_0"],
        ["run", "--set", "task.action_durations_ns=1_00000000,100000000,100000000"],
        ["run", "--decisions", "1_0"],
        ["run", "--time-scale", "1_0"],
        ["sweep", "--grid", "mf.alpha=0.1,0_2"],
    ],
)
def test_underscored_numbers_are_refused_everywhere(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, args: list[str]
) -> None:
    out = tmp_path / "out"
    rc, err = cli(capsys, *args, "--decisions", "20", "--out", str(out))
    assert rc == 2 and "_" in one_line(err)
    assert not out.exists()


@pytest.mark.parametrize(
    "args",
    [
        ["run", "--set", "task.push_reward=1e308"],  # the reproducer: CR Infinity, slope NaN
        ["run", "--set", "task.action_cost=1e307"],
        ["run", "--controller", "mb", "--set", "task.push_reward=1e308"],
        ["run", "--set", "mf.initial_value=-1e300"],
        ["run", "--set", "task.devalued_reward=-1e7"],
        ["sweep", "--grid", "task.push_reward=1,1e308"],  # the ranked infinite point
        # the lever press: KTD turned NaN or raised LinAlgError after 2-6 decisions
        ["run", "--task", "lever-press", "--case", "extensive", "--controller", "keramati",
         "--set", "mf.eta=1e300"],
        ["run", "--task", "lever-press", "--case", "extensive", "--controller", "keramati",
         "--set", "mf.eta=1e6"],
        ["run", "--task", "lever-press", "--case", "extensive", "--controller", "keramati",
         "--set", "task.reward=1e300"],
        ["run", "--task", "lever-press", "--case", "extensive", "--controller", "keramati",
         "--set", "mf.initial_value=-1e300"],
        ["run", "--task", "lever-press", "--case", "extensive", "--controller", "keramati",
         "--set", "mf.initial_cov=1e300"],
    ],
)  # fmt: skip
def test_values_a_run_cannot_hold_are_refused_up_front(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, args: list[str]
) -> None:
    out = tmp_path / "out"
    rc, err = cli(capsys, *args, "--decisions", "20", "--out", str(out))
    line = one_line(err)
    assert rc == 2 and ("magnitude" in line or "at most" in line or "out of range" in line)
    assert not out.exists()  # nothing ran


def test_the_magnitude_bound_is_the_coercion_s_for_numbers_too() -> None:
    with pytest.raises(ParameterError, match="magnitude"):
        coerce_value("task.push_reward", 1e308, float)
    assert coerce_value("x", MAX_MAGNITUDE, float) == MAX_MAGNITUDE


def test_the_largest_accepted_values_give_finite_results(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    for k, sets in enumerate(
        (
            ["task.push_reward=1e6", "task.action_cost=1e6"],
            ["mf.initial_value=-1e6", "mf.bias=1e6"],
        )
    ):
        out = tmp_path / f"r{k}"
        args = ["run", "--decisions", "200", "--out", str(out)]
        for s in sets:
            args += ["--set", s]
        assert main(args) == 0
        summary = json.loads((out / "summary.json").read_text())
        assert math.isfinite(summary["cumulative_reward"])
        assert math.isfinite(summary["slope_last15"])
    capsys.readouterr()


def test_json_output_never_holds_nan_or_infinity() -> None:
    data = {"a": math.nan, "b": [1.0, math.inf, {"c": -math.inf}], "d": 2}
    text = json.dumps(json_ready(data))
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text) == {"a": None, "b": [1.0, None, {"c": None}], "d": 2}


@pytest.mark.parametrize("value", ["1", "1,2,3", "1:2:3"])
@pytest.mark.parametrize(
    "command",
    [
        ["run", "--set"],
        ["sweep", "--grid"],
        ["run", "--task", "conveyor", "--set"],
    ],
)
def test_a_zone_of_the_wrong_arity_is_one_line(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, command: list[str], value: str
) -> None:
    out = tmp_path / "out"
    setting = f"task.camera_zone={value}" if command[-1] == "--set" else f"task.arm_zone={value}"
    if command[0] == "sweep":  # a grid's points are separated by ',': one bad point
        setting = f"task.camera_zone=1.5:2.5,{value.replace(',', ':')}"
    rc, err = cli(capsys, *command, setting, "--decisions", "20", "--out", str(out))
    assert rc == 2 and "needs 2 comma-separated values" in one_line(err)
    assert not out.exists()


def test_ros_sim_refuses_a_zone_of_the_wrong_arity_in_one_line(tmp_path: Path) -> None:
    # before any master is looked for: no ROS master runs here
    proc = subprocess.run(
        [sys.executable, "-m", "habitbench_cli", "ros", "sim", "--set", "task.camera_zone=1"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert proc.returncode == 2 and "needs 2 comma-separated values" in one_line(proc.stderr)


@pytest.mark.parametrize(
    "controller", [":", "..mod:Class", "mod:", ":Class", "a b:C", "os:path:join", "x.:Y"]
)
def test_a_malformed_plugin_name_is_one_line(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, controller: str
) -> None:
    out = tmp_path / "out"
    rc, err = cli(capsys, "run", "--controller", controller, "--decisions", "5", "--out", str(out))
    assert rc == 2 and "module:attribute" in one_line(err)
    assert not out.exists()


@pytest.mark.parametrize("body", ["raise SystemExit(0)", "raise ValueError('bad')", "1/0"])
def test_a_plugin_module_that_fails_on_import_is_one_line(
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    body: str,
) -> None:
    name = f"broken_plugin_{abs(hash(body))}"
    (tmp_path / f"{name}.py").write_text(body + "\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    out = tmp_path / "out"
    rc, err = cli(
        capsys, "run", "--controller", f"{name}:Meta", "--decisions", "5", "--out", str(out)
    )
    assert rc == 2 and "importing it raised" in one_line(err)


def test_map_refuses_a_cell_no_run_could_do_before_any_run(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    for option, value in (
        ("--durations-ms", "1e12"),  # the reproducer: every run failed, cells "n", p NaN
        ("--durations-ms", "100,1e12"),
        ("--latency-scales", "1e7"),
        ("--durations-ms", "1_00"),
    ):
        out = tmp_path / "map"
        rc, err = cli(
            capsys, "map", option, value, "--seeds", "2", "--decisions", "20", "--out", str(out)
        )
        assert rc == 2, (option, value, err)
        one_line(err)
        assert not out.exists()


def test_a_map_cell_without_data_has_no_verdict() -> None:
    from habitbench.analysis.findings import evaluate_findings
    from habitbench.reports.map_report import markdown
    from habitbench.studies.findings_map import Cell, CellResult, FindingsMap, verdict_of

    spec = FindingsMap(durations_ms=(100.0,), jitters=(1.0,), latency_scales=(1.0,), seeds=2)
    empty = CellResult(Cell(100.0, 1.0, 1.0), evaluate_findings({}), math.nan, 12, 12)
    assert all(verdict_of(f) is None for f in empty.findings)
    text = markdown(spec, [empty], None)
    table_rows = [line for line in text.splitlines() if line.startswith("| 1 | 1 |")]
    assert table_rows and all("no data" in row and " n " not in row for row in table_rows[:-1])
    assert "reproduced 0, not reproduced 0, contradicted 0, underpowered 0; 1 without data." in text
