"""Reading runs: a set of ROS 1 bags into per-run summaries (:class:`RunResult`).

A bag written by the headless runner and a bag recorded live with ``rosbag record`` over the
ROS bridge carry the same topics, so they read the same way. :func:`read_record` is the one
place a run's metrics are computed from a bag: :func:`recording.read_run`, then
:func:`habitbench.loop.metrics.summarize` on the recorded rewards, experts and latencies, plus the
comparison's ``post_shift_250`` and the curves the figures need. ``habitbench analyze``,
``compare``, ``paper`` (through :func:`habitbench.studies.parallel.complete_job`) and ``sweep`` all
use it. A sweep's worker computes a run it has just made with :func:`result_of` on
:func:`recording.read_written`: the same decoding and checks applied to the bytes it wrote
to the bag, without reading the file back (a reused run is read from its bag).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from habitbench.errors import HabitbenchError
from habitbench.loop.episode import config_of, shift_of
from habitbench.loop.metrics import slope_over_time, summarize
from recording import BagError, RunRecord, check_whole, read_run
from recording import topics as T
from recording.errors import IncompleteBag
from tasks.conveyor import BLOCKS_TOPIC
from tasks.registry import get_case, get_task

BAG_SUFFIX = ".bag"
SLOPE_EVERY = 70  # decisions per window of Fig. 4b, as in the paper
POST_SHIFT_WINDOW = 250  # decisions from the shift on averaged in ``post_shift_250``

#: metrics tabulated in reports (key, label)
METRICS: tuple[tuple[str, str], ...] = (
    ("slope_last15", "slope_last15"),
    ("slope_before_shift", "slope_before_shift"),
    ("loss_at_shift", "loss_at_shift"),
    ("cumulative_reward", "CR"),
    ("blocks_pushed", "blocks pushed"),
    ("deciding_share", "deciding share"),
)

#: what the analysis reads of a bag (actions and belt speed it does not need)
ANALYSED_TOPICS = (T.REWARD, T.EXPERT, T.LATENCY, BLOCKS_TOPIC, T.EXPERT_COST, T.STATE)


@dataclass
class RunResult:
    """One run, as read back from its bag."""

    path: str
    spec: dict[str, Any]
    summary: dict[str, Any]
    cumulative: np.ndarray  # CR after each decision
    slopes: np.ndarray  # CR slope in consecutive windows of SLOPE_EVERY decisions
    #: why the bag is not a whole run (read with ``include_incomplete`` only; else refused)
    problems: list[str] = field(default_factory=list)

    @property
    def controller(self) -> str:
        return str(self.spec.get("controller", "?"))

    @property
    def case(self) -> str:
        return str(self.spec.get("case", "?"))


def find_bags(paths: Iterable[str | Path]) -> list[Path]:
    """Every ``.bag`` file given or found (recursively) under the given directories, sorted."""
    found: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found.extend(sorted(p.rglob(f"*{BAG_SUFFIX}")))
        else:
            found.append(p)
    return found


def read_record(path: str | Path, include_incomplete: bool = False) -> RunResult:
    """A run's metrics, from its bag (a ``.bag`` file or a run directory holding ``run.bag``).

    ``summary`` holds the fields of :func:`habitbench.loop.metrics.summarize` and, when the run
    has a speed shift within it, ``post_shift_250``: the mean reward per decision over the
    :data:`POST_SHIFT_WINDOW` decisions from the shift on.

    A quantity the bag cannot tell (its topic is missing) is NaN (shown as unknown), never 0.

    Raises:
        IncompleteBag: the bag is not a whole run (incomplete, failed, gaps, mixed
            controllers, joined by position), unless ``include_incomplete``: then the
            result carries the problems (and is marked in tables).
        BagError: the bag is missing, truncated, corrupt, or not a habitbench run.
    """
    path = Path(path)
    bag = path / "run.bag" if path.is_dir() else path
    return result_of(read_run(bag, topics=ANALYSED_TOPICS), include_incomplete)


def result_of(rec: RunRecord, include_incomplete: bool = False) -> RunResult:
    """A run's metrics from its record (:func:`read_record` without the reading: for a
    record read otherwise, e.g. :func:`recording.reader.read_written`). Raises
    :class:`IncompleteBag` as :func:`read_record` does."""
    bag = rec.path
    if not include_incomplete:
        check_whole(rec)  # the one check of every reader of a run (recording.reader)
    spec = dict(rec.info.get("spec", {}))
    n = rec.decisions
    shift = shift_of(spec)
    if rec.end_clock_ns is not None:  # the run's own final sim time (in its digest)
        sim_time_s = rec.end_clock_ns * 1e-9
    elif rec.clock_ns.size:
        sim_time_s = float(rec.clock_ns.max()) * 1e-9
    else:
        sim_time_s = float(rec.decision_times_ns.max()) * 1e-9 if n else 0.0
    # a recording that joined a running sim: the shares are of the sim time it saw
    sim_time_s -= rec.start_ns * 1e-9
    planning = math.nan if T.EXPERT_COST in rec.unknown else 0.0
    if "mb" in rec.cost_roles and n:
        costs = rec.expert_cost[:, rec.cost_roles.index("mb")]
        planning = float(costs[costs >= 0].sum())
    counts = rec.columns.get("blocks")  # the conveyor's (pushed, missed) so far
    blocks = None
    if n and counts is not None and BLOCKS_TOPIC not in rec.unknown and counts[-1, 0] >= 0:
        blocks = (int(counts[-1, 0]), int(counts[-1, 1]))
    experts = [] if T.EXPERT in rec.unknown else rec.experts
    summary = summarize(rec.rewards, experts, rec.latencies, sim_time_s, blocks, shift, planning)
    if T.EXPERT in rec.unknown:
        summary["expert_share"] = {}  # unknown, not "no expert decided"
    if blocks is None and rec.joined == "position" and BLOCKS_TOPIC in rec.unknown:
        summary["blocks_pushed"] = summary["blocks_missed"] = math.nan  # not in the bag
    if rec.problems:
        summary["problems"] = list(rec.problems)
    if shift is not None and "loss_at_shift" in summary:  # the shift lies within the run
        summary["post_shift_250"] = float(rec.rewards[shift : shift + POST_SHIFT_WINDOW].mean())
        # the slopes as fractions of the best rate the world allows before / after: the
        # optimum rises with the belt speed, so a raw slope would rise with it
        before, after = _optima(spec)
        summary["fraction_before_shift"] = summary["slope_before_shift"] / before
        summary["fraction_after_shift"] = summary["slope_after_shift"] / after
    # distinct states decided in: those the decision layer (and so MB's model) knew
    summary["states_seen"] = len(set(rec.states)) if rec.states else math.nan
    _, slopes = slope_over_time(rec.rewards, SLOPE_EVERY)
    return RunResult(str(bag), spec, summary, np.cumsum(rec.rewards), slopes, list(rec.problems))


def _optima(spec: dict[str, Any]) -> tuple[float, float]:
    """The task's best reward rate before and after its case's change (NaN if unknown)."""
    try:
        plugin = get_task(str(spec.get("task", "conveyor")))
        config = config_of(spec)
        case = get_case(plugin, str(spec.get("case", next(iter(plugin.cases)))))
        after = plugin.config_after(case, config)
    except HabitbenchError:  # an unknown task or case, or settings it refuses
        return math.nan, math.nan
    rates = (plugin.reward_rate_bound(config, False), plugin.reward_rate_bound(after, True))
    return tuple(math.nan if r is None or r <= 0 else r for r in rates)  # type: ignore[return-value]


def read_records(
    paths: Iterable[str | Path], include_incomplete: bool = False
) -> tuple[list[RunResult], list[str]]:
    """Read many bags; unreadable and incomplete ones become warnings (``path: reason``),
    never a crash: one bad bag never stops the analysis of the others. With
    ``include_incomplete`` the incomplete ones are read too (their warning says so)."""
    results: list[RunResult] = []
    warnings: list[str] = []
    for bag in find_bags(paths):
        try:
            r = read_record(bag, include_incomplete)
        except IncompleteBag as exc:
            warnings.append(f"{exc}; left out of the statistics")
            continue
        except BagError as exc:
            warnings.append(str(exc))
            continue
        except Exception as exc:  # noqa: BLE001 - a bag no check foresaw: named, skipped
            warnings.append(f"{bag}: could not be analysed ({type(exc).__name__}: {exc})")
            continue
        if r.problems:
            warnings.append(f"{bag}: {'; '.join(r.problems)}; included, marked incomplete")
        results.append(r)
    return results, warnings


def metric(results: Iterable[RunResult], key: str) -> list[float]:
    """The values of summary ``key`` over ``results`` (NaN where a run lacks it)."""
    return [float(r.summary.get(key, math.nan)) for r in results]


def group_by(results: Iterable[RunResult], key: Any) -> dict[Any, list[RunResult]]:
    """Results grouped by ``key(result)``, groups and members in first-seen order."""
    out: dict[Any, list[RunResult]] = {}
    for r in results:
        out.setdefault(key(r), []).append(r)
    return out


def spec_label(r: RunResult) -> tuple[str, str, str]:
    """(controller, case, parameters) of a run, from the spec in its bag."""
    sets = r.spec.get("sets", {}) or {}
    params = ",".join(f"{k}={v}" for k, v in sorted(sets.items()))
    return r.controller, r.case, params
