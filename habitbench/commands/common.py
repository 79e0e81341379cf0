"""Options shared by several subcommands, defined once so their help reads the same."""

from __future__ import annotations

import argparse

from decision.timing import TIME_MODELS


def _int_at_least(text: str, low: int, what: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = low - 1
    if value < low:
        raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
    return value


def positive_int(text: str) -> int:
    return _int_at_least(text, 1, "a positive integer")


def nonneg_int(text: str) -> int:
    return _int_at_least(text, 0, "an integer >= 0")


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}")
    return value


def add_world_options(p: argparse.ArgumentParser, *, backend_default: str = "reference") -> None:
    p.add_argument("--task", default="conveyor",
                   help="task to run: conveyor (the paper's) or lever-press (default: %(default)s)")
    p.add_argument("--backend", default=backend_default, choices=("reference", "bullet"),
                   help="reference: the exact numpy belt; bullet: the PyBullet world "
                   "(default: %(default)s)")
    p.add_argument("--case", default="regular",
                   help="regular (constant belt speed) or speed-shift (BS changes at "
                   "--shift-decision); lever-press: moderate or extensive (default: %(default)s)")
    p.add_argument("--decisions", type=positive_int, default=2500,
                   help="number of decisions per run (default: %(default)s)")
    p.add_argument("--shift-decision", type=positive_int, default=1250,
                   help="speed-shift case: decision at which the belt speed changes "
                   "(default: %(default)s)")
    p.add_argument("--shift-speed", type=positive_float, default=13.2,
                   help="speed-shift case: belt speed after the shift, spaces/s "
                   "(default: %(default)s)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="override a parameter: ROLE.PARAM (mf.alpha, mb.budget_s), "
                   "meta.PARAM, roles.ROLE=EXPERT, task.FIELD (task.belt_speed), or a bare "
                   "PARAM for every expert that has it; repeatable")
    p.add_argument("--time-model", default="modelled", choices=TIME_MODELS,
                   help="how decisions cost sim time: modelled (deterministic, counted "
                   "work), measured (real process time x --time-scale), none "
                   "(default: %(default)s)")
    p.add_argument("--time-scale", type=positive_float, default=1.0,
                   help="measured time model: sim seconds per process second "
                   "(default: %(default)s)")
    p.add_argument("--decision-timeout", type=positive_float, default=30.0, metavar="SECONDS",
                   help="wall-clock limit of one decision; a plugin that exceeds it stops "
                   "the run (default: %(default)s)")
