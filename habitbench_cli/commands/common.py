"""Options shared by several subcommands, defined once so their help reads the same."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from typing import Any

from decision.base import parse_number
from decision.errors import ParameterError
from decision.timing import TIME_MODELS
from habitbench.limits import MAX_DECISIONS, MAX_JOBS, MAX_TIME_SCALE, MAX_TIMEOUT_S


def _number(text: str, typ: type) -> Any:
    """``text`` parsed strictly (:func:`decision.base.parse_number`: no ``0_1``, no ``inf``),
    or None."""
    try:
        return parse_number("value", text.strip(), typ)
    except ParameterError:
        return None


def _int_at_least(text: str, low: int, what: str, high: int | None = None) -> int:
    value = _number(text, int)
    if value is None:
        value = low - 1
    if value < low or (high is not None and value > high):
        bound = f" (at most {high})" if high is not None else ""
        raise argparse.ArgumentTypeError(f"must be {what}{bound}, got {text!r}")
    return value


def positive_int(text: str) -> int:
    return _int_at_least(text, 1, "a positive integer")


def nonneg_int(text: str) -> int:
    return _int_at_least(text, 0, "an integer >= 0")


def decisions_count(text: str) -> int:
    """A run's decisions: 1 .. MAX_DECISIONS (memory and time; habitbench.limits)."""
    return _int_at_least(text, 1, "a positive integer", MAX_DECISIONS)


def decisions_or_zero(text: str) -> int:
    """The ROS nodes' --decisions: 0 (until stopped) .. MAX_DECISIONS."""
    return _int_at_least(text, 0, "an integer >= 0", MAX_DECISIONS)


def bounded_int(high: int) -> Callable[[str], int]:
    """An argparse type: a positive integer up to ``high``."""

    def parse(text: str) -> int:
        return _int_at_least(text, 1, "a positive integer", high)

    return parse


def bounded_float(high: float) -> Callable[[str], float]:
    """An argparse type: a finite number in (0, ``high``] (inf and nan refused)."""

    def parse(text: str) -> float:
        value = _number(text, float)
        if value is None or not (math.isfinite(value) and 0 < value <= high):
            raise argparse.ArgumentTypeError(
                f"must be a finite number > 0 and at most {high:g}, got {text!r}"
            )
        return value

    return parse


def positive_float(text: str) -> float:
    value = _number(text, float)
    if value is None or not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def sets_of(args: argparse.Namespace) -> dict[str, str]:
    """The ``--set`` assignments, with ``--timing NAME`` as ``task.timing=NAME`` (an explicit
    ``--set task.timing`` wins)."""
    from habitbench.loop.config import parse_assignments

    sets = parse_assignments(args.sets)
    if getattr(args, "timing", None):
        sets = {"task.timing": args.timing, **sets}
    return sets


#: what ``--set`` overrides, unless a command says otherwise
SET_HELP = (
    "override a parameter: ROLE.PARAM (mf.alpha, mb.budget_s), meta.PARAM, roles.ROLE=EXPERT, "
    "task.FIELD (task.belt_speed), or a bare PARAM for every expert that has it; repeatable"
)


def add_set_option(
    p: argparse.ArgumentParser, help: str = SET_HELP, metavar: str = "KEY=VALUE"
) -> None:
    """``--set KEY=VALUE`` (repeatable, into ``args.sets``): declared once, read by
    :func:`sets_of`."""
    p.add_argument("--set", dest="sets", action="append", default=[], metavar=metavar, help=help)


def add_timing_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--timing",
        default=None,
        metavar="NAME",
        help="a timing preset of the task (conveyor: paper, phase-locked; "
        "docs/paper.md 'Reading of time'); short for --set task.timing=NAME, "
        "which explicit task settings override (default: the task's default)",
    )


def _task_names() -> list[str]:
    from tasks.registry import task_names

    return task_names()


def add_world_options(p: argparse.ArgumentParser, *, backend_default: str = "reference") -> None:
    p.add_argument(
        "--task",
        default="conveyor",
        help="a registered task (entry points habitbench.tasks): "
        f"{', '.join(_task_names())} (default: %(default)s)",
    )
    p.add_argument(
        "--backend",
        default=backend_default,
        help="reference: the task's own exact model; bullet: the PyBullet world "
        "(conveyor); any backend a package registers (default: %(default)s)",
    )
    p.add_argument(
        "--case",
        default="regular",
        help="a case of the task: conveyor regular, speed-shift (the belt speed "
        "changes to task.shift_speed at decision task.shift_decision), devaluation (a "
        "pushed cube is worth -1 from then on), camera-shift (the camera zone moves one "
        "space downstream) or push-cost (a push costs 0.5); lever-press moderate or "
        "extensive (default: %(default)s)",
    )
    p.add_argument(
        "--decisions",
        type=decisions_count,
        default=2500,
        help=f"number of decisions per run, at most {MAX_DECISIONS:,} (a bag takes ~1.1 kB "
        "a decision) (default: %(default)s)",
    )
    add_set_option(p)
    p.add_argument(
        "--time-model",
        default="modelled",
        choices=TIME_MODELS,
        help="how decisions cost sim time: modelled (deterministic, counted "
        "work x --time-scale), measured (real process time x --time-scale), none "
        "(default: %(default)s)",
    )
    p.add_argument(
        "--time-scale",
        type=bounded_float(MAX_TIME_SCALE),
        default=1.0,
        help="sim seconds per modelled (or measured process) second: a slower "
        f"computer is a larger scale; at most {MAX_TIME_SCALE:g} (default: %(default)s)",
    )
    add_timing_option(p)
    p.add_argument(
        "--decision-timeout",
        type=bounded_float(MAX_TIMEOUT_S),
        default=30.0,
        metavar="SECONDS",
        help="wall-clock limit of one decision; a plugin that exceeds it stops "
        f"the run; at most {MAX_TIMEOUT_S:g} (default: %(default)s)",
    )


def add_recording_options(
    p: argparse.ArgumentParser, *, record_default: str = "full", levels: bool = True
) -> None:
    """``--bag-compression`` and (``levels``) ``--record``: how runs' bags are written."""
    from recording import COMPRESSIONS, DEFAULT_COMPRESSION, RECORD_LEVELS

    p.add_argument(
        "--bag-compression",
        choices=COMPRESSIONS,
        default=DEFAULT_COMPRESSION,
        help="chunk compression of the bags: lz4 (rosbag reads it with python3-roslz4), "
        "bz2 (smaller, slower to write), none (default: %(default)s)",
    )
    if levels:
        p.add_argument(
            "--record",
            choices=RECORD_LEVELS,
            default=record_default,
            help="full: every topic the live bridge publishes; decisions: what the analysis "
            "reads, the decision records (every per-decision value, one JSON message each), "
            "/clock and the run info, without the value topics that repeat the records, "
            "the per-physics-step /joint_states and the camera's messages "
            "(default: %(default)s)",
        )


def recording_of(args: argparse.Namespace) -> dict[str, Any]:
    """The recording options as RunSpec / Protocol fields."""
    out: dict[str, Any] = {"bag_compression": args.bag_compression}
    if hasattr(args, "record"):
        out["record"] = args.record
    return out


def add_executor_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--jobs",
        type=bounded_int(MAX_JOBS),
        default=1,
        help=f"runs in parallel, at most {MAX_JOBS} (default: %(default)s)",
    )
    p.add_argument(
        "--executor",
        choices=("local", "ray"),
        default="local",
        help="local: a pool of processes on this machine; ray: tasks on a Ray "
        "cluster, same results for the same seeds (default: %(default)s)",
    )
    p.add_argument(
        "--address",
        default=None,
        metavar="ADDR",
        help="Ray cluster address (with --executor ray; default: start a local "
        "Ray instance). The output directory must be shared with the nodes.",
    )
    p.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar over runs (default: when stderr is a terminal)",
    )
