"""``habitbench analyze``: summarise and plot any set of bags (headless or recorded live)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "analyze",
        help="summarise and plot bags (run directories or .bag files)",
        description="Read every bag given (or found under the given directories), group the "
        "runs by controller, case and parameters (from the bag's run_info), and print a "
        "table of mean ± sd [95 % CI]. With --out, also write OUT/analysis.md and the "
        "figures (CR slope histogram, slope over time, mean CR per case). Unreadable bags, "
        "and bags that do not hold a whole run (incomplete, failed, with gaps, mixed "
        "controllers, old or filtered bags joined by position), are named in a warning and "
        "left out of the statistics. Quantities a bag cannot tell are shown as unknown.",
    )
    p.add_argument(
        "paths",
        nargs="+",
        metavar="PATH",
        help="run directories, .bag files, or directories searched recursively for .bag files",
    )
    p.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="directory for analysis.md and the figures (default: print only)",
    )
    p.add_argument(
        "--include-incomplete",
        action="store_true",
        help="include the bags that do not hold a whole run, each in its own row marked "
        "[incomplete] (their warning names why)",
    )
    p.set_defaults(handler=main)


def main(args: argparse.Namespace) -> int:
    from habitbench.analysis.runs import group_by, read_records, spec_label
    from habitbench.errors import ConfigError
    from habitbench.reports.plots import LABELS, fig4a, fig4b, fig5
    from habitbench.reports.report import metrics_table

    results, warnings = read_records(args.paths, args.include_incomplete)
    for w in warnings:
        print(f"habitbench: warning: {w}", file=sys.stderr)
    if not results:
        raise ConfigError(f"no readable bag in {' '.join(args.paths)}")

    def label(r) -> str:
        ctl, case, params = spec_label(r)
        mark = "[incomplete]" if r.problems else ""
        return " ".join(x for x in (LABELS.get(ctl, ctl), case, params, mark) if x)

    groups = group_by(results, label)
    lines = [f"# analysis of {len(results)} runs", ""] + metrics_table(groups)
    if warnings:
        lines += ["", "Warnings (bags left out or marked):", ""] + [f"- {w}" for w in warnings]
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        figures = []
        regular = {k: v for k, v in groups.items() if " regular" in k}
        if regular:
            figures.append(
                fig4a(regular, out / "slope_histogram.png", "CR slope over the last 15 % (Regular)")
            )
        shifts = sorted(
            {r.summary["shift_decision"] for r in results if "shift_decision" in r.summary}
        )
        figures.append(
            fig4b(
                groups,
                out / "slope_over_time.png",
                shifts[0] if len(shifts) == 1 else None,
                "Mean CR slope over time",
            )
        )
        for case in sorted({r.case for r in results}):
            sub = {k: v for k, v in groups.items() if f" {case}" in k}
            figures.append(
                fig5(
                    sub,
                    out / f"cr_{case}.png",
                    f"Mean CR: {case}",
                    shifts[0] if case == "speed-shift" and len(shifts) == 1 else None,
                )
            )
        (out / "analysis.md").write_text(
            text + "\n" + "\n".join(f"![{f.stem}]({f.name})" for f in figures) + "\n"
        )
        print(f"wrote {out / 'analysis.md'} and {len(figures)} figures", file=sys.stderr)
    return 0
