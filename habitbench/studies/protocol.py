"""The paper's experimental protocol (SPEC §5, Renaudo et al. 2014 §4.3-4.5) as runs.

Three phases:

1. ``search``: each expert alone in the Regular case on the paper's grid (5 seeds per point),
   ranked by mean cumulative reward, then by its sd (lower first);
2. ``paper``: MF alone, MB alone and MB+MF (random meta-controller), Regular and Speed Shift,
   with the paper's chosen parameters, and beside them the negative controls
   (always-PushArm, a uniformly random policy);
3. ``best``: MF alone and MB alone, both cases, with the best point of the search.

Layout of ``OUT`` (every run directory holds ``run.bag`` and ``summary.json``)::

    OUT/protocol.json                              the protocol, as run
    OUT/runs/search/<expert>/<k=v,...>/seed-<s>/   phase 1
    OUT/runs/paper/<controller>/<case>/seed-<s>/   phase 2
    OUT/runs/best/<expert>/<case>/seed-<s>/        phase 3
    OUT/report.md, OUT/figures/*.png               made from the bags only
    OUT/failures.json                              runs that raised, with their messages

Seeds: evaluation runs use seeds ``0 .. seeds-1``; search runs use ``1000 ..``, so the best
parameters are not scored on the very runs that chose them.
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, TypedDict

from habitbench.analysis import RunResult, describe, metric
from habitbench.errors import ConfigError
from habitbench.loop.runner import RunSpec
from habitbench.outputs import write_json_atomic
from habitbench.studies.parallel import Job, Outcome, run_many
from recording import DEFAULT_COMPRESSION

#: fields of a protocol that say how its bags are written (not part of its identity)
RECORDING_FIELDS = ("record", "bag_compression")

#: the paper's chosen parameters (§4.3)
PAPER_PARAMS: dict[str, dict[str, float]] = {
    "mf": {"alpha": 0.1, "gamma": 0.9999, "tau": 0.05},
    "mb": {"alpha": 0.5, "gamma": 0.5, "tau": 0.1},
}

#: the paper's search grid (§4.3): τ_MB also takes 0.01
PAPER_GRID: dict[str, dict[str, tuple[float, ...]]] = {
    "mf": {
        "alpha": (0.01, 0.05, 0.1, 0.5, 0.9),
        "gamma": (0.5, 0.98, 0.9999),
        "tau": (0.05, 0.1, 0.5, 0.9),
    },
    "mb": {
        "alpha": (0.01, 0.05, 0.1, 0.5, 0.9),
        "gamma": (0.5, 0.98, 0.9999),
        "tau": (0.01, 0.05, 0.1, 0.5, 0.9),
    },
}

#: --quick: a corner of the grid that still holds the paper's points
QUICK_GRID: dict[str, dict[str, tuple[float, ...]]] = {
    "mf": {"alpha": (0.1, 0.5), "gamma": (0.9999,), "tau": (0.05, 0.5)},
    "mb": {"alpha": (0.5,), "gamma": (0.5, 0.98), "tau": (0.1, 0.5)},
}

PHASES = ("search", "paper", "best")
EXPERTS = ("mf", "mb")
CONTROLLERS = ("mf", "mb", "random")
#: the negative controls run beside them in phase 2 (policies that ignore every input:
#: docs/paper.md, "The claims, fixed before the runs")
NEGATIVE_CONTROLS = ("always-push", "uniform")
SEARCH_SEED_BASE = 1000


def fmt_value(v: Any) -> str:
    """A parameter value as it appears in ``--set`` and in directory names."""
    return repr(float(v)) if isinstance(v, float) else str(v)


def point_name(point: Mapping[str, Any]) -> str:
    """``alpha=0.1,gamma=0.9999,tau=0.05``: a grid point, in a fixed key order."""
    return ",".join(f"{k}={fmt_value(v)}" for k, v in sorted(point.items()))


def grid_points(grid: Mapping[str, Sequence[Any]]) -> list[dict[str, Any]]:
    """Every combination of the grid's values, in a fixed order."""
    keys = sorted(grid)
    return [
        dict(zip(keys, combo, strict=True)) for combo in itertools.product(*(grid[k] for k in keys))
    ]


#: the paper's two cases of the conveyor task
CASES = ("regular", "speed-shift")


@dataclass(frozen=True)
class Protocol:
    """Everything that defines a protocol. The same protocol gives the same runs."""

    backend: str = "reference"
    seeds: int = 20
    decisions: int = 2500
    search_seeds: int = 5
    shift_decision: int = 1250
    shift_speed: float = 13.2
    time_model: str = "modelled"
    grid: Mapping[str, Mapping[str, Sequence[float]]] = field(default_factory=lambda: PAPER_GRID)
    sets: Mapping[str, str] = field(default_factory=dict)  # extra --set for every run
    phases: tuple[str, ...] = PHASES
    camera_images: bool = False
    quick: bool = False
    #: how bags are written, not which runs: left out of :meth:`as_dict` (``protocol.json``),
    #: so finished runs of another recording format are reused (each run's spec names it)
    record: str = "decisions"
    bag_compression: str = DEFAULT_COMPRESSION

    @classmethod
    def quick_version(cls, **changes: Any) -> Protocol:
        """The smoke version: 3 seeds, 400 decisions, a corner of the grid."""
        base = cls(
            seeds=3, decisions=400, search_seeds=2, shift_decision=200, grid=QUICK_GRID, quick=True
        )
        return replace(base, **changes)

    def validate(self) -> None:
        for name in ("seeds", "decisions", "search_seeds"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ConfigError(f"{name} must be a positive integer, got {v!r}")
        if not 0 < self.shift_decision < self.decisions:
            raise ConfigError(
                f"shift decision {self.shift_decision} must lie within the "
                f"{self.decisions} decisions"
            )
        bad = [p for p in self.phases if p not in PHASES]
        if bad or not self.phases:
            raise ConfigError(f"unknown phase(s) {bad}; choose from {', '.join(PHASES)}")
        if "best" in self.phases and "search" not in self.phases:
            raise ConfigError("phase 'best' needs phase 'search'")
        # every setting a phase will run, with the extra settings, as each run would check
        # it, before any run starts (a bad value must not fail after the good ones ran); the
        # grid only if it is searched (phase 'best' runs grid points too, and needs 'search')
        if "search" in self.phases:
            for expert, grid in self.grid.items():
                for point in grid_points(grid):
                    for case in CASES:
                        self.spec(expert, case, 0, {expert: point}).check()
        if "paper" in self.phases:
            for controller in CONTROLLERS + NEGATIVE_CONTROLS:
                for case in CASES:
                    self.spec(controller, case, 0, PAPER_PARAMS).check()
        for case in CASES:
            self.spec("random", case, 0, {}).check()

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["grid"] = {e: {k: list(v) for k, v in g.items()} for e, g in self.grid.items()}
        d["sets"] = dict(self.sets)
        d["phases"] = list(self.phases)
        for key in RECORDING_FIELDS:
            d.pop(key)
        return d

    # -- jobs -------------------------------------------------------------------------
    def spec(
        self, controller: str, case: str, seed: int, params: Mapping[str, Mapping[str, Any]]
    ) -> RunSpec:
        """A run of ``controller`` with per-role ``params`` (plus the protocol's extra sets)."""
        roles = ("mf", "mb") if controller == "random" else (controller,)
        sets = {
            f"{role}.{k}": fmt_value(v)
            for role in roles
            for k, v in sorted(params.get(role, {}).items())
        }
        for key, value in self.sets.items():
            role = key.split(".", 1)[0] if "." in key else None
            if role in ("mf", "mb") and role not in roles:
                continue  # an MB setting does not apply to an MF-only run
            sets[key] = value
        if case == "speed-shift":  # the protocol places the conveyor's shift
            sets = {
                "task.shift_decision": str(self.shift_decision),
                "task.shift_speed": fmt_value(self.shift_speed),
                **sets,
            }
        return RunSpec(
            controller=controller,
            backend=self.backend,
            case=case,
            decisions=self.decisions,
            seed=seed,
            sets=sets,
            time_model=self.time_model,
            camera_images=self.camera_images,
            record=self.record,
            bag_compression=self.bag_compression,
        )

    def search_jobs(self, root: Path) -> list[tuple[str, dict[str, Any], Job]]:
        out = []
        for expert in EXPERTS:
            for point in grid_points(self.grid.get(expert, {})):
                for k in range(self.search_seeds):
                    seed = SEARCH_SEED_BASE + k
                    spec = self.spec(expert, "regular", seed, {expert: point})
                    d = root / "runs" / "search" / expert / point_name(point) / f"seed-{seed}"
                    out.append((expert, point, (spec, d)))
        return out

    def eval_jobs(
        self,
        root: Path,
        phase: str,
        controllers: Sequence[str],
        params: Mapping[str, Mapping[str, Any]],
    ) -> list[Job]:
        jobs = []
        for controller in controllers:
            for case in CASES:
                for seed in range(self.seeds):
                    d = root / "runs" / phase / controller / case / f"seed-{seed:03d}"
                    jobs.append((self.spec(controller, case, seed, params), d))
        return jobs


@dataclass
class SearchRow:
    """One grid point of the search, scored on its seeds."""

    expert: str
    point: dict[str, Any]
    cr_mean: float
    cr_sd: float
    slope_mean: float
    runs: int


def rank_search(rows: Sequence[SearchRow]) -> dict[str, list[SearchRow]]:
    """Per expert: best first, by mean CR (higher), then CR sd (lower), then name."""
    out: dict[str, list[SearchRow]] = {}
    for r in rows:
        out.setdefault(r.expert, []).append(r)
    for rs in out.values():
        rs.sort(
            key=lambda r: (
                -_finite(r.cr_mean, -math.inf),
                _finite(r.cr_sd, math.inf),
                point_name(r.point),
            )
        )
    return out


def _finite(x: float, default: float) -> float:
    return x if math.isfinite(x) else default


@dataclass
class ProtocolResult:
    """The outcome of a protocol: results by phase, search ranking, failures, warnings."""

    protocol: Protocol
    root: Path
    search: dict[str, list[SearchRow]] = field(default_factory=dict)
    best_params: dict[str, dict[str, Any]] = field(default_factory=dict)
    phases: dict[str, list[RunResult]] = field(default_factory=dict)
    failures: list[tuple[str, str]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    computed: int = 0
    reused: int = 0
    #: the workers' wall and CPU seconds summed over every job (see ``Outcome.wall_s``)
    work_wall_s: float = 0.0
    work_cpu_s: float = 0.0


def _collect(outcomes: Sequence[Outcome], result: ProtocolResult) -> list[RunResult]:
    good = []
    for o in outcomes:
        result.warnings.extend(o.warnings)
        result.work_wall_s += o.wall_s
        result.work_cpu_s += o.cpu_s
        if o.ok:
            good.append(o.result)
            result.reused += int(o.reused)
            result.computed += int(not o.reused)
        else:
            result.failures.append((_rel(o.run_dir, result.root), o.error))
    return good


def _rel(path: str, root: Path) -> str:
    try:
        return str(Path(path).relative_to(root))
    except ValueError:
        return str(path)


def write_protocol_file(protocol: Protocol, root: Path, command: str | None) -> None:
    """``OUT/protocol.json``; refuses an OUT that holds a different protocol."""
    root.mkdir(parents=True, exist_ok=True)
    path = root / "protocol.json"
    new = protocol.as_dict()
    if path.exists():
        try:
            old = json.loads(path.read_text()).get("protocol")
        except ValueError:
            old = None
        if old is not None and old != new:
            raise ConfigError(
                f"{root} holds runs of a different protocol (see {path}); "
                "choose a new --out or rerun with the same options"
            )
    data = {"protocol": new, "command": command}
    write_json_atomic(path, data)


class _RunOptions(TypedDict):
    """The keyword arguments every phase passes on to :func:`run_many`."""

    n_jobs: int
    executor: str
    address: str | None
    progress: bool


def run_protocol(
    protocol: Protocol,
    out: str | Path,
    n_jobs: int = 1,
    executor: str = "local",
    address: str | None = None,
    progress: bool = False,
    command: str | None = None,
) -> ProtocolResult:
    """Run (or complete) the protocol in ``out``; finished runs are reused."""
    protocol.validate()
    root = Path(out)
    write_protocol_file(protocol, root, command)
    result = ProtocolResult(protocol, root)
    kw: _RunOptions = {
        "n_jobs": n_jobs,
        "executor": executor,
        "address": address,
        "progress": progress,
    }
    search = protocol.search_jobs(root) if "search" in protocol.phases else []
    paper = (
        protocol.eval_jobs(root, "paper", CONTROLLERS + NEGATIVE_CONTROLS, PAPER_PARAMS)
        if "paper" in protocol.phases
        else []
    )
    # phases 1 and 2 are independent: one batch keeps every worker busy
    first = [job for _, _, job in search] + paper
    outcomes = run_many(first, desc="search+paper" if search else "paper", **kw)
    search_outcomes, paper_outcomes = outcomes[: len(search)], outcomes[len(search) :]
    if search:
        rows = []
        by_point: dict[tuple[str, str], list[RunResult]] = {}
        points: dict[tuple[str, str], dict[str, Any]] = {}
        good = _collect(search_outcomes, result)
        good_dirs = {r.path: r for r in good}
        for (expert, point, (_, d)), _o in zip(search, search_outcomes, strict=True):
            key = (expert, point_name(point))
            points[key] = point
            r = good_dirs.get(str(d / "run.bag"))
            by_point.setdefault(key, [])
            if r is not None:
                by_point[key].append(r)
        for key, runs in by_point.items():
            cr = describe(metric(runs, "cumulative_reward"))
            sl = describe(metric(runs, "slope_last15"))
            rows.append(SearchRow(key[0], points[key], cr.mean, cr.sd, sl.mean, cr.n))
        result.search = rank_search(rows)
        result.best_params = {
            e: dict(rs[0].point) for e, rs in result.search.items() if rs and rs[0].runs
        }
    if paper:
        result.phases["paper"] = _collect(paper_outcomes, result)
    if "best" in protocol.phases and result.best_params:
        best = protocol.eval_jobs(
            root, "best", [e for e in EXPERTS if e in result.best_params], result.best_params
        )
        result.phases["best"] = _collect(run_many(best, desc="best", **kw), result)
    failures = root / "failures.json"
    if result.failures:
        failures.write_text(
            json.dumps([{"run": d, "error": e} for d, e in result.failures], indent=2) + "\n"
        )
    elif failures.exists():
        failures.unlink()
    return result
