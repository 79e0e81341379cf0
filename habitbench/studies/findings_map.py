"""The map of the findings: the paper's evaluation at every reading of its unstated timing.

The paper states State Max Duration (0.1 s) and that the system ran on ROS, but neither the
actions' durations nor the timing noise nor how long a decision takes. Each finding may hold
under one reading and fail under another; the map measures where. Axes (a *cell* is one
point of their product):

* ``duration_ms``: every action's duration (DN, LC and PA alike);
* ``jitter``: the timing jitter of a ROS-based system, as a multiple of the ``paper``
  preset's (0: exact timing; :class:`tasks.conveyor.TimingJitter`);
* ``latency_scale``: every decision's charged time multiplied (``--time-scale``: a slower
  or faster computer; MB's planning budget is in sim seconds, so MB plans less when it is
  slower).

In every cell the paper protocol's evaluation groups run (MF, MB, MB+MF, both cases,
``seeds`` seeds, the paper's parameters) and the findings' tests are computed, as
``habitbench paper`` computes them. Runs live under ``OUT/cells/<cell>/``; finished runs are
reused, so an interrupted map resumes.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from habitbench.analysis.findings import Finding, evaluate_findings
from habitbench.analysis.runs import RunResult
from habitbench.analysis.stats import NO_DATA
from habitbench.errors import ConfigError
from habitbench.studies.map_axes import DURATIONS_MS, JITTERS, LATENCY_SCALES
from habitbench.studies.parallel import Job, run_many
from habitbench.studies.protocol import CONTROLLERS, PAPER_PARAMS, Protocol
from recording import DEFAULT_COMPRESSION
from tasks.conveyor import TIMING_PRESETS


@dataclass(frozen=True)
class Cell:
    """One reading of the timing."""

    duration_ms: float
    jitter: float
    latency_scale: float

    @property
    def name(self) -> str:
        return f"d{self.duration_ms:g}-j{self.jitter:g}-s{self.latency_scale:g}"

    def sets(self) -> dict[str, str]:
        """The task settings of the cell (over the ``paper`` timing preset)."""
        paper = TIMING_PRESETS["paper"]
        d = int(round(self.duration_ms * 1e6))
        return {
            "task.action_durations_ns": f"{d},{d},{d}",
            "task.action_jitter_ns": str(int(round(paper["action_jitter_ns"] * self.jitter))),
            "task.latency_jitter_ns": str(int(round(paper["latency_jitter_ns"] * self.jitter))),
        }


@dataclass(frozen=True)
class FindingsMap:
    """Everything that defines a map. The same map gives the same runs."""

    durations_ms: tuple[float, ...] = DURATIONS_MS
    jitters: tuple[float, ...] = JITTERS
    latency_scales: tuple[float, ...] = LATENCY_SCALES
    seeds: int = 20
    decisions: int = 2500
    backend: str = "reference"
    sets: Mapping[str, str] = field(default_factory=dict)
    #: how bags are written (not part of the map's identity: left out of :meth:`as_dict`)
    record: str = "decisions"
    bag_compression: str = DEFAULT_COMPRESSION

    def validate(self) -> None:
        for name in ("durations_ms", "jitters", "latency_scales"):
            values = getattr(self, name)
            if not values or any(not (math.isfinite(v) and v >= 0) for v in values):
                raise ConfigError(
                    f"--{name.replace('_', '-')} needs finite values >= 0, got {values}"
                )
        if any(d <= 0 for d in self.durations_ms) or any(s <= 0 for s in self.latency_scales):
            raise ConfigError("action durations and latency scales must be > 0")
        if self.seeds < 2 or self.decisions < 20:
            raise ConfigError("a map needs >= 2 seeds and >= 20 decisions per run")
        # every cell's timing is a run's settings: checked by the run's own checks (an
        # action over 60 s, a latency scale over 10^6), so a bad cell is refused before the
        # first run, not found out by every run of it failing
        for cell in self.cells:
            for spec, _ in self.jobs(Path("."), cell)[:1]:
                spec.check()

    @property
    def cells(self) -> list[Cell]:
        return [
            Cell(d, j, s)
            for d in self.durations_ms
            for j in self.jitters
            for s in self.latency_scales
        ]

    def protocol(self, cell: Cell) -> Protocol:
        return Protocol(
            backend=self.backend,
            seeds=self.seeds,
            decisions=self.decisions,
            shift_decision=self.decisions // 2,
            phases=("paper",),
            sets={**cell.sets(), **self.sets},
            record=self.record,
            bag_compression=self.bag_compression,
        )

    def jobs(self, root: Path, cell: Cell) -> list[Job]:
        """The cell's evaluation runs (the protocol's paper phase at the cell's timing)."""
        out = []
        for spec, run_dir in self.protocol(cell).eval_jobs(
            root / "cells" / cell.name, "paper", CONTROLLERS, PAPER_PARAMS
        ):
            out.append((replace(spec, time_scale=cell.latency_scale), run_dir))
        return out

    def as_dict(self) -> dict[str, Any]:
        return {
            "durations_ms": list(self.durations_ms),
            "jitters": list(self.jitters),
            "latency_scales": list(self.latency_scales),
            "seeds": self.seeds,
            "decisions": self.decisions,
            "backend": self.backend,
            "sets": dict(self.sets),
        }


def verdict_of(finding: Finding) -> str | None:
    """A map cell's verdict on ``finding``, or None when the cell has no data to test it
    (its runs failed, or too few finished: p is NaN); such a cell is neither reproduced nor
    not reproduced."""
    if math.isnan(finding.p_value) or finding.verdict == NO_DATA:
        return None
    return finding.verdict


@dataclass
class CellResult:
    cell: Cell
    findings: list[Finding]
    mb_states: float  # mean number of states MB knew at the end of its regular runs
    runs: int
    failed: int


def run_map(
    spec: FindingsMap,
    out: str | Path,
    n_jobs: int = 1,
    executor: str = "local",
    address: str | None = None,
    progress: bool = False,
    command: str | None = None,
) -> list[CellResult]:
    """Run (or complete) the map in ``out`` and return every cell's findings."""
    spec.validate()
    root = Path(out)
    root.mkdir(parents=True, exist_ok=True)
    marker = root / "map.json"
    if marker.exists():
        old = json.loads(marker.read_text()).get("map")
        if old is not None and old != spec.as_dict():
            raise ConfigError(
                f"{root} holds another map (see {marker}); choose a new --out "
                "or rerun with the same options"
            )
    marker.write_text(
        json.dumps({"map": spec.as_dict(), "command": command}, indent=2, sort_keys=True) + "\n"
    )
    cells = spec.cells
    jobs: list[Job] = []
    owner: list[int] = []
    for k, cell in enumerate(cells):
        cell_jobs = spec.jobs(root, cell)
        jobs += cell_jobs
        owner += [k] * len(cell_jobs)
    # run_many hands the runs out dearest first (parallel.longest_first)
    outcomes = run_many(jobs, n_jobs, progress, executor=executor, address=address, desc="map")
    results = []
    for k, cell in enumerate(cells):
        mine = [(jobs[i], outcomes[i]) for i in range(len(jobs)) if owner[i] == k]
        groups: dict[tuple[str, str], list[RunResult]] = {}
        failed = 0
        for (run_spec, _), o in mine:
            if o.ok:
                groups.setdefault((run_spec.controller, run_spec.case), []).append(o.result)
            else:
                failed += 1
        states = [r.summary.get("states_seen", math.nan) for r in groups.get(("mb", "regular"), [])]
        results.append(
            CellResult(
                cell,
                evaluate_findings(groups),
                float(np.nanmean(states)) if states else math.nan,
                len(mine),
                failed,
            )
        )
    return results
