"""``habitbench``: the command line. Each subcommand lives in ``habitbench_cli/commands/``.

User errors (bad options, bad config, used output directories, broken inputs) print one
line, ``habitbench: error: ...``, and exit with status 2; nothing is overwritten.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import sys
from collections.abc import Sequence
from typing import NoReturn

import habitbench
from habitbench.errors import HabitbenchError, Interrupted, RunFailed
from recording.errors import WriteFailed

#: subcommand modules, in the order ``--help`` lists them
COMMANDS = (
    "run",
    "paper",
    "map",
    "sweep",
    "compare",
    "two-step",
    "lever-press",
    "analyze",
    "render",
    "ros",
)

EXIT_USAGE = 2
EXIT_FAILED = 1
#: what a full disk (or quota, or file size limit) raises: a fault, not a bad input
_NO_ROOM = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit 2, like argparse but shorter
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="habitbench",
        description="Habit learning benchmark: habitual (MF) and flexible (MB) experts, "
        "meta-controllers that arbitrate between them, on a conveyor-belt pushing task "
        "(reference or PyBullet backend), recorded to ROS 1 bags.",
    )
    parser.add_argument("--version", action="version", version=habitbench.__version__)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"habitbench_cli.commands.{name.replace('-', '_')}")
        except ModuleNotFoundError as exc:
            if exc.name == f"habitbench_cli.commands.{name}":
                continue  # command not built yet in this checkout
            raise
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "handler", None):
        parser.print_help()
        return EXIT_USAGE
    if argv is None:  # the command line's own process (not a caller's: main([...]))
        from habitbench.studies.parallel import freeze_heap

        freeze_heap()
    try:
        out = getattr(args, "out", None)
        if out is not None:  # every command's --out, checked in one place before any work
            from habitbench.outputs import check_output

            check_output(out, getattr(args, "out_kind", "dir"))
        return int(args.handler(args) or 0)
    except RunFailed as exc:
        print(f"habitbench: run failed: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except WriteFailed as exc:  # a full disk: a fault met during the work, not a bad input
        print(f"habitbench: error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except HabitbenchError as exc:  # the one root of every layer's errors
        print(f"habitbench: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except Interrupted as exc:  # every command's interruption, told here only
        kept = f" in {out}" if out is not None else ""
        hint = (
            f": finished runs are kept{kept}; rerun the same command to complete the missing ones"
            if exc.runs_kept
            else ""
        )
        print(f"habitbench: {exc}{hint}", file=sys.stderr)
        return 128 + exc.signum
    except (PermissionError, FileExistsError, NotADirectoryError, IsADirectoryError) as exc:
        # a file-system refusal met during the work (the checks above were passed, then the
        # place changed, or a path inside the output): one line, not a traceback
        print(f"habitbench: error: {exc.strerror or exc}: {exc.filename}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:
        if exc.errno not in _NO_ROOM:
            raise
        # a write no owner of an output foresaw (a report, a figure) met a full disk
        print(f"habitbench: error: {exc.strerror}: {exc.filename or 'an output'}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print("habitbench: interrupted", file=sys.stderr)
        return 130
