"""``map.md`` and one heat map per finding, from the cells of a findings map."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from habitbench.studies.findings_map import CellResult, FindingsMap, verdict_of

#: a verdict's letter in the tables and its colour in the heat maps
VERDICTS = {
    "reproduced": ("R", "#2e7d32"),
    "not reproduced": ("n", "#bdbdbd"),
    "contradicted": ("C", "#c62828"),
    "underpowered": ("u", "#fbc02d"),
}


def _rows(spec: FindingsMap) -> list[tuple[float, float]]:
    return [(j, s) for j in spec.jitters for s in spec.latency_scales]


def _fmt_p(p: float) -> str:
    if math.isnan(p):
        return "–"
    return f"{p:.0e}" if p < 1e-3 else f"{p:.3f}"


def markdown(
    spec: FindingsMap,
    results: Sequence[CellResult],
    command: str | None,
    wall_s: float | None = None,
) -> str:
    by = {(r.cell.duration_ms, r.cell.jitter, r.cell.latency_scale): r for r in results}
    lines = ["# The map of the findings", ""]
    if command:
        lines += [f"Command: `{command}`", ""]
    lines += [
        f"{len(results)} cells × {CONTROLS * spec.seeds} "
        f"runs ({spec.seeds} seeds, {spec.decisions} decisions, {spec.backend} backend). "
        "A cell is one reading of the timing the paper does not state: every action's "
        "duration (columns, ms), the ROS timing jitter as a multiple of the `paper` "
        "preset's, and the scale of every decision's charged time (rows). "
        "R reproduced, n not reproduced, C contradicted (a claim significant in the "
        "opposite direction), u underpowered (the tests that failed could not have come out "
        "reproduced at these seeds: power < 0.5 at the claim's margin), – no data (the "
        "cell's runs failed: no verdict); p is the finding's intersection-union p-value. "
        'Claims, measures, margins and verdict rules: docs/paper.md, "The claims, fixed '
        'before the runs".',
        "",
    ]
    if wall_s is not None:
        lines += [f"Wall time of this invocation: {wall_s:.0f} s.", ""]
    n_findings = len(results[0].findings) if results else 0
    for k in range(n_findings):
        f0 = results[0].findings[k]
        counts = {v: 0 for v in VERDICTS}
        no_data = 0
        for r in results:
            v = verdict_of(r.findings[k])
            if v is None:
                no_data += 1
            else:
                counts[v] += 1
        lines += [
            f"## Finding {f0.number}",
            "",
            f0.text,
            "",
            f"Of {len(results)} cells: "
            + ", ".join(f"{v} {counts[v]}" for v in VERDICTS)
            + (f"; {no_data} without data." if no_data else "."),
            "",
            "| jitter × | latency × | " + " | ".join(f"{d:g}" for d in spec.durations_ms) + " |",
            "|---|---|" + "---|" * len(spec.durations_ms),
        ]
        for j, s in _rows(spec):
            cells = []
            for d in spec.durations_ms:
                here = by.get((d, j, s))
                if here is None:
                    cells.append("")
                    continue
                f = here.findings[k]
                v = verdict_of(f)
                cells.append("– no data" if v is None else f"{VERDICTS[v][0]} {_fmt_p(f.p_value)}")
            lines.append(f"| {j:g} | {s:g} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += [
        "## States MB knows at the end (mean over its Regular runs)",
        "",
        'The paper: "several hundreds of states".',
        "",
        "| jitter × | latency × | " + " | ".join(f"{d:g}" for d in spec.durations_ms) + " |",
        "|---|---|" + "---|" * len(spec.durations_ms),
    ]
    for j, s in _rows(spec):
        vals = []
        for d in spec.durations_ms:
            here = by.get((d, j, s))
            vals.append(
                "" if here is None or math.isnan(here.mb_states) else f"{here.mb_states:.0f}"
            )
        lines.append(f"| {j:g} | {s:g} | " + " | ".join(vals) + " |")
    failed = sum(r.failed for r in results)
    lines += ["", f"Runs failed: {failed}."]
    return "\n".join(lines) + "\n"


CONTROLS = 6  # evaluation groups per cell: MF, MB, MB+MF in both cases


def heat_maps(spec: FindingsMap, results: Sequence[CellResult], out_dir: Path) -> list[Path]:
    """One PNG per finding: verdict colour, p-value written in each cell."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    out_dir.mkdir(parents=True, exist_ok=True)
    by = {(r.cell.duration_ms, r.cell.jitter, r.cell.latency_scale): r for r in results}
    rows = _rows(spec)
    names = list(VERDICTS)
    cmap = ListedColormap([VERDICTS[v][1] for v in names])
    paths = []
    n_findings = len(results[0].findings) if results else 0
    for k in range(n_findings):
        grid = np.full((len(rows), len(spec.durations_ms)), np.nan)
        fig, ax = plt.subplots(figsize=(3.2 + 0.75 * len(spec.durations_ms), 1.8 + 0.4 * len(rows)))
        for i, (j, s) in enumerate(rows):
            for c, d in enumerate(spec.durations_ms):
                r = by.get((d, j, s))
                if r is None:
                    continue
                f = r.findings[k]
                v = verdict_of(f)
                if v is None:  # no data: left blank (NaN), no verdict's colour
                    ax.text(c, i, "no data", ha="center", va="center", fontsize=7)
                    continue
                grid[i, c] = names.index(v)
                ax.text(c, i, _fmt_p(f.p_value), ha="center", va="center", fontsize=7)
        ax.imshow(grid, cmap=cmap, vmin=-0.5, vmax=len(names) - 0.5, aspect="auto")
        ax.set_xticks(range(len(spec.durations_ms)), [f"{d:g}" for d in spec.durations_ms])
        ax.set_yticks(range(len(rows)), [f"jitter ×{j:g}, latency ×{s:g}" for j, s in rows])
        ax.set_xlabel("action duration (ms)")
        from matplotlib.patches import Patch

        ax.set_title(f"Finding {results[0].findings[k].number} (p in each cell)", fontsize=9)
        ax.legend(
            handles=[Patch(color=VERDICTS[v][1], label=v) for v in names],
            loc="center left",
            bbox_to_anchor=(1.01, 0.5),
            fontsize=7,
            frameon=False,
        )
        fig.tight_layout()
        path = out_dir / f"map_finding{results[0].findings[k].number}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths
