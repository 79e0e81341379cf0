"""``habitbench render``: a video (GIF or MP4) of a recorded run, replayed from its bag."""

from __future__ import annotations

import argparse
import sys
import time

from habitbench_cli.commands.common import nonneg_int, positive_float, positive_int


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be WIDTHxHEIGHT, got {text!r}") from None
    if w < 16 or h < 16:
        raise argparse.ArgumentTypeError(f"must be at least 16x16, got {text!r}")
    return w, h


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "render",
        help="a video of a recorded run (GIF or MP4)",
        description="Replay a recorded run from its bag (the run's spec and seed, its "
        "recorded actions and decision latencies: deterministic, every reward checked "
        "against the bag) and write one frame per decision, with the decision index, the "
        "chosen expert, the action and the cumulative reward over it. PyBullet runs show "
        "the arm, belt and cubes from a 3/4 view; reference runs a drawn belt.",
    )
    p.add_argument("run", metavar="RUN_DIR_OR_BAG", help="a run directory or its run.bag")
    p.add_argument(
        "--out",
        required=True,
        metavar="FILE.{gif,mp4}",
        help="the new video file; .gif (Pillow) or .mp4 (ffmpeg)",
    )
    p.add_argument(
        "--from",
        dest="start",
        type=nonneg_int,
        default=0,
        metavar="DECISION",
        help="first decision of the window, 0-based (default: %(default)s)",
    )
    p.add_argument(
        "--to",
        dest="stop",
        type=positive_int,
        default=None,
        metavar="DECISION",
        help="end of the window, exclusive (default: the run's end)",
    )
    p.add_argument(
        "--size",
        type=_size,
        default=(480, 320),
        metavar="WxH",
        help="frame size in pixels (default: 480x320)",
    )
    p.add_argument(
        "--fps",
        type=positive_float,
        default=10.0,
        help="frames (decisions) per second of video (default: %(default)s)",
    )
    p.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar (default: when stderr is a terminal)",
    )
    p.set_defaults(handler=main, out_kind="file")


def main(args: argparse.Namespace) -> int:
    from habitbench.reports.video import render_run

    progress = sys.stderr.isatty() if args.progress is None else args.progress
    t0 = time.perf_counter()
    n = render_run(args.run, args.out, args.start, args.stop, args.size, args.fps, progress)
    print(f"wrote {args.out}: {n} frames in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return 0
