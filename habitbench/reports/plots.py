"""The paper's figures (Renaudo et al. 2014, Figs. 4-5), from bags, headless and deterministic.

Matplotlib runs on the Agg backend with fixed rcParams, and PNGs are saved without the
``Software`` metadata, so the same runs give byte-identical files.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from habitbench.analysis.runs import SLOPE_EVERY, RunResult  # noqa: E402
from habitbench.analysis.stats import mean_curve  # noqa: E402

if TYPE_CHECKING:
    from matplotlib.typing import RcKeyType

RC: dict[RcKeyType, Any] = {
    "figure.dpi": 100,
    "savefig.dpi": 100,
    "font.family": "DejaVu Sans",
    "font.size": 9,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "lines.linewidth": 1.4,
    "path.simplify": False,
    "svg.hashsalt": "habitbench",
}
COLORS = {"MF": "#1f77b4", "MB": "#d62728", "MB+MF": "#2ca02c"}
LABELS = {
    "mf": "MF",
    "mb": "MB",
    "random": "MB+MF",
    "always-push": "always-PushArm",
    "uniform": "uniform random",
}
METADATA = {"Software": None}


def _color(label: str, i: int) -> str:
    return COLORS.get(label, f"C{i % 10}")


def _save(fig: plt.Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png", metadata=METADATA)
    plt.close(fig)
    return path


def fig4a(
    groups: Mapping[str, Sequence[RunResult]],
    path: Path,
    title: str = "Fig. 4a: CR slope over the last 15 % (Regular)",
) -> Path:
    """Histogram of ``slope_last15`` per expert; solid line = mean, dashed = mean ± sd."""
    with plt.rc_context(RC):
        fig, ax = plt.subplots(figsize=(6, 3.6))
        all_slopes = np.concatenate(
            [[r.summary["slope_last15"] for r in runs] for runs in groups.values() if runs]
            or [[0.0]]
        )
        lo, hi = float(np.nanmin(all_slopes)), float(np.nanmax(all_slopes))
        bins = np.linspace(lo - 0.005, hi + 0.005, 31)
        for i, (label, runs) in enumerate(groups.items()):
            s = np.array([r.summary["slope_last15"] for r in runs], dtype=float)
            if not len(s):
                continue
            c = _color(label, i)
            # matplotlib's stub narrows bins to Sequence[float]; hist takes any array-like
            ax.hist(
                s,
                bins=bins,  # type: ignore[arg-type]
                color=c,
                alpha=0.45,
                label=f"{label} (n={len(s)})",
            )
            m, sd = float(np.mean(s)), float(np.std(s, ddof=1)) if len(s) > 1 else 0.0
            ax.axvline(m, color=c, linestyle="-")
            for x in (m - sd, m + sd):
                ax.axvline(x, color=c, linestyle="--", linewidth=1.0)
        ax.set_xlabel("CR slope (reward per decision)")
        ax.set_ylabel("runs")
        ax.set_title(title)
        ax.legend(loc="upper left")
        fig.tight_layout()
        return _save(fig, path)


def fig4b(
    groups: Mapping[str, Sequence[RunResult]],
    path: Path,
    shift_decision: int | None = None,
    title: str = f"Fig. 4b: mean CR slope over time (every {SLOPE_EVERY} decisions)",
) -> Path:
    """Mean CR slope per window of 70 decisions; one line per group (expert and case)."""
    with plt.rc_context(RC):
        fig, ax = plt.subplots(figsize=(7, 3.6))
        for i, (label, runs) in enumerate(groups.items()):
            if not runs:
                continue
            mean, low, high = mean_curve([r.slopes for r in runs])
            x = (np.arange(len(mean)) + 0.5) * SLOPE_EVERY
            expert = label.split(" ")[0]
            style = "--" if "regular" in label.lower() else "-"
            c = _color(expert, i)
            ax.plot(x, mean, style, color=c, label=label)
            ax.fill_between(x, low, high, color=c, alpha=0.12, linewidth=0)
        if shift_decision:
            ax.axvline(shift_decision, color="k", linewidth=0.8, linestyle=":")
        ax.set_xlabel("decision")
        ax.set_ylabel("CR slope (reward per decision)")
        ax.set_title(title)
        ax.legend(loc="lower right", fontsize=8)
        fig.tight_layout()
        return _save(fig, path)


def fig5(
    groups: Mapping[str, Sequence[RunResult]],
    path: Path,
    title: str,
    shift_decision: int | None = None,
) -> Path:
    """Mean cumulative reward over decisions with its 95 % CI band, one line per group."""
    with plt.rc_context(RC):
        fig, ax = plt.subplots(figsize=(6, 3.8))
        for i, (label, runs) in enumerate(groups.items()):
            if not runs:
                continue
            mean, low, high = mean_curve([r.cumulative for r in runs])
            x = np.arange(1, len(mean) + 1)
            c = _color(label, i)
            ax.plot(
                x,
                mean,
                color=c,
                label=f"{label} (n={len(runs)})",
                linewidth=2.0 if label == "MB+MF" else 1.2,
            )
            ax.fill_between(x, low, high, color=c, alpha=0.2, linewidth=0)
        if shift_decision:
            ax.axvline(shift_decision, color="k", linewidth=0.8, linestyle=":")
        ax.set_xlabel("decision")
        ax.set_ylabel("cumulative reward")
        ax.set_title(title)
        ax.legend(loc="upper left")
        fig.tight_layout()
        return _save(fig, path)


def paper_figures(
    by_controller_case: Mapping[tuple[str, str], Sequence[RunResult]],
    out_dir: Path,
    shift_decision: int | None,
) -> list[Path]:
    """Figs. 4a, 4b, 5a, 5b from runs grouped by ``(controller, case)``."""
    g = by_controller_case
    paths = []
    reg = {LABELS[c]: g[(c, "regular")] for c in ("mf", "mb") if g.get((c, "regular"))}
    if reg:
        paths.append(fig4a(reg, out_dir / "fig4a_slope_histogram.png"))
    over_time = {
        f"{LABELS[c]} {case}": g[(c, case)]
        for c in ("mf", "mb")
        for case in ("regular", "speed-shift")
        if g.get((c, case))
    }
    if over_time:
        paths.append(fig4b(over_time, out_dir / "fig4b_slope_over_time.png", shift_decision))
    for case, name, title in (
        ("regular", "fig5a_cr_regular.png", "Fig. 5a: Regular case"),
        ("speed-shift", "fig5b_cr_speed_shift.png", "Fig. 5b: Speed Shift case"),
    ):
        groups = {LABELS[c]: g[(c, case)] for c in ("mf", "mb", "random") if g.get((c, case))}
        if groups:
            paths.append(
                fig5(
                    groups, out_dir / name, title, shift_decision if case == "speed-shift" else None
                )
            )
    shifted = {
        LABELS.get(c, c): g[(c, "speed-shift")]
        for c in ("mf", "mb", "random", "always-push", "uniform")
        if g.get((c, "speed-shift"))
    }
    if shifted:
        paths.append(fig_per_seed(shifted, out_dir / "fig6_slope_per_seed.png"))
    return paths


def fig_per_seed(
    groups: Mapping[str, Sequence[RunResult]], path: Path, margin: float = 0.01
) -> Path:
    """Every seed's CR slope just before vs just after the shift, one panel per group: a
    mean hides a bimodal outcome (some seeds break, others gain). Below the band: the seed
    broke (its loss exceeds ``margin``)."""
    with plt.rc_context(RC):
        fig, axes = plt.subplots(
            1,
            len(groups),
            figsize=(3.2 * len(groups), 3.4),
            squeeze=False,
            sharex=True,
            sharey=True,
        )
        values = [
            v
            for runs in groups.values()
            for r in runs
            for v in (r.summary.get("slope_before_shift"), r.summary.get("slope_after_shift"))
            if v is not None and np.isfinite(v)
        ]
        lo, hi = (min(values), max(values)) if values else (0.0, 0.3)
        pad = 0.05 * (hi - lo or 1.0)
        line = np.array([lo - pad, hi + pad])
        for i, (ax, (label, runs)) in enumerate(zip(axes[0], groups.items(), strict=True)):
            before = np.array([r.summary.get("slope_before_shift", np.nan) for r in runs])
            after = np.array([r.summary.get("slope_after_shift", np.nan) for r in runs])
            broke = before - after > margin
            ax.fill_between(line, line - margin, line + margin, color="0.9", linewidth=0)
            ax.plot(line, line, color="0.5", linewidth=0.8)
            ax.scatter(before[~broke], after[~broke], s=14, color=_color(label, i))
            ax.scatter(before[broke], after[broke], s=18, marker="x", color="k")
            ax.set_title(f"{label}: {int(broke.sum())} of {len(runs)} break", fontsize=9)
            ax.set_xlabel("slope just before the shift")
            ax.set_xlim(line)
            ax.set_ylim(line)
        axes[0][0].set_ylabel("slope just after the shift")
        fig.tight_layout()
        return _save(fig, path)
