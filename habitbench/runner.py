"""The headless runner: one run of a controller on a task, recorded to a ROS 1 bag.

The loop is the architecture of the paper, with time made explicit::

    state = perception(…)
    decision = layer.decide(state)                      # experts think: costs sim time
    result = task.step(decision.action, decision.latency_s)   # belt moves during both
    next_state = perception.observe(result)
    layer.learn(state, action, reward, next_state)      # both experts learn, always

A run directory holds ``run.bag`` and, once the run is complete, ``summary.json`` (written
last, atomically): a directory with a summary is a finished run.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import habitbench
from decision.errors import DecisionError, PluginFault
from decision.faults import watch
from decision.layer import DecisionLayer
from decision.timing import TIME_MODELS, TimeModel
from habitbench.config import resolve
from habitbench.errors import ConfigError, OutputExistsError, RunFailed
from habitbench.metrics import summarize
from recording import topics as T
from recording.bag import BagRecorder, DecisionRecord, Messages
from tasks.registry import get_task

CASES = ("regular", "speed-shift")
BAG_NAME = "run.bag"
SUMMARY_NAME = "summary.json"


@dataclass(frozen=True)
class RunSpec:
    """Everything that defines a run. Same spec, same results (under a deterministic time
    model)."""

    controller: str = "mf"
    task: str = "conveyor"
    backend: str = "reference"
    case: str = "regular"
    decisions: int = 2500
    seed: int = 0
    sets: Mapping[str, str] = field(default_factory=dict)
    time_model: str = "modelled"
    time_scale: float = 1.0
    shift_decision: int = 1250
    shift_speed: float = 13.2
    decision_timeout_s: float | None = 30.0
    camera_images: bool = True

    def validate(self) -> None:
        if isinstance(self.decisions, bool) or not isinstance(self.decisions, int):
            raise ConfigError(f"decisions must be a positive integer, got {self.decisions!r}")
        if self.decisions <= 0:
            raise ConfigError(f"decisions must be a positive integer, got {self.decisions}")
        entry = get_task(self.task)
        if self.backend not in entry.backends:
            raise ConfigError(
                f"task {self.task!r} has no backend {self.backend!r}; "
                f"choose {', '.join(entry.backends)}"
            )
        if self.case not in entry.cases:
            raise ConfigError(
                f"task {self.task!r} has no case {self.case!r}; choose {', '.join(entry.cases)}"
            )
        if self.time_model not in TIME_MODELS:
            raise ConfigError(
                f"unknown time model {self.time_model!r}; choose {', '.join(TIME_MODELS)}"
            )
        if not self.time_scale > 0:
            raise ConfigError(f"time scale must be > 0, got {self.time_scale}")
        if self.case == "speed-shift":
            if not 0 < self.shift_decision < self.decisions:
                raise ConfigError(
                    f"shift decision {self.shift_decision} must lie within the run's "
                    f"{self.decisions} decisions"
                )
            if not self.shift_speed > 0:
                raise ConfigError(f"shift speed must be > 0, got {self.shift_speed}")
        if self.decision_timeout_s is not None and not self.decision_timeout_s > 0:
            raise ConfigError(f"decision timeout must be > 0 s, got {self.decision_timeout_s}")

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["sets"] = dict(self.sets)
        return d


def prepare_output(out: str | Path) -> Path:
    """Create ``out`` for a new run; refuse a used or unwritable directory, touching nothing."""
    path = Path(out)
    if path.exists():
        if not path.is_dir():
            raise OutputExistsError(f"--out {path} exists and is not a directory")
        if any(path.iterdir()):
            raise OutputExistsError(
                f"--out {path} already holds files; choose a new directory (nothing overwritten)"
            )
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"cannot create --out {path}: {exc.strerror}") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise ConfigError(f"cannot write to --out {path}: permission denied")
    return path


def _write_json_atomic(path: Path, data: Mapping[str, Any]) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)


class Run:
    """One run in progress. ``execute()`` does it all; the pieces are public for drivers
    (Gymnasium env, ROS sim node) that reuse the task-and-perception half."""

    def __init__(self, spec: RunSpec) -> None:
        spec.validate()
        self.spec = spec
        self.params, task_params = resolve(spec.controller, spec.sets)
        entry = get_task(spec.task)
        task_params = {**entry.case_params.get(spec.case, {}), **task_params}
        self.task = entry.make(spec.backend, task_params, spec.seed)
        self.perception = entry.make_perception(self.task)
        try:
            self.layer = DecisionLayer.build(
                spec.controller, len(self.task.actions), spec.seed, self.params,
                TimeModel(spec.time_model, spec.time_scale), spec.decision_timeout_s)
        except DecisionError as exc:
            self.task.close()
            raise ConfigError(str(exc)) from None
        self.roles = sorted(self.layer.experts)

    def run_info(self) -> dict[str, Any]:
        return {
            "habitbench": habitbench.__version__,
            "spec": self.spec.as_dict(),
            "actions": list(self.task.actions),
            "roles": self.roles,
            "experts": {r: type(e).name for r, e in self.layer.experts.items()},
        }

    def execute(self, out_dir: Path, progress: bool = False) -> dict[str, Any]:
        """Run all decisions, recording to ``out_dir/run.bag``; return the summary."""
        spec, task, layer, perception = self.spec, self.task, self.layer, self.perception
        n = spec.decisions
        rewards = np.zeros(n)
        latencies = np.zeros(n)
        experts: list[str] = []
        planning = 0.0
        shift = spec.shift_decision if spec.case == "speed-shift" else None
        actions = task.actions
        cost_label = ",".join(self.roles)
        bag_path = out_dir / BAG_NAME
        status: dict[str, Any] = {"status": "ok"}
        done = 0
        bar = _progress(n, progress, f"{spec.controller} s{spec.seed}")
        task.reset(spec.seed)
        state = perception.reset(task.sim_time_ns)
        signals: dict[str, float] = {}
        with BagRecorder(bag_path) as bag, watch():
            bag.write(T.RUN_INFO, 0, Messages.string(json.dumps(self.run_info(), sort_keys=True)))
            bag.write(T.CLOCK, 0, Messages.clock(0))
            try:
                for i in range(n):
                    if i == shift:
                        task.set_parameter("belt_speed", spec.shift_speed)
                    t0 = task.sim_time_ns
                    decision = layer.decide(state, signals)
                    result = task.step(int(decision.action), decision.latency_s)
                    next_state = perception.observe(result)
                    layer.learn(state, int(decision.action), result.reward, next_state,
                                result.terminal, decision)
                    consulted = decision.info.get("consulted", {})
                    planning += consulted.get("mb", 0.0)
                    signals = {**result.info.get("signals", {}),
                               "step_s": (result.end_ns - result.start_ns) * 1e-9}
                    rewards[i] = result.reward
                    latencies[i] = decision.latency_s
                    experts.append(decision.expert)
                    self._record(bag, t0, result, decision, actions, consulted, cost_label)
                    if result.terminal:
                        layer.end_trial()
                        state = perception.reset(task.sim_time_ns)
                    else:
                        state = next_state
                    done = i + 1
                    if bar is not None:
                        bar.update(1)
                    if task.finished:  # trial-based tasks end after their last trial
                        break
            except PluginFault as exc:
                status = {"status": "failed", "error": str(exc), "failed_at_decision": done}
            finally:
                if bar is not None:
                    bar.close()
        summary = summarize(
            rewards[:done], experts, latencies[:done], task.sim_time_ns * 1e-9,
            _blocks(task), shift, planning,
            extra={**status, "spec": spec.as_dict(), "task_stats": task.stats()},
        ) if done else {**status, "decisions": 0, "spec": spec.as_dict()}
        _write_json_atomic(out_dir / SUMMARY_NAME, summary)
        task.close()
        if status["status"] != "ok":
            raise RunFailed(f"run stopped at decision {done}: {status['error']} "
                            f"(bag so far: {bag_path})")
        return summary

    def _record(self, bag: BagRecorder, t0: int, result: Any, decision: Any,
                actions: tuple[str, ...], consulted: Mapping[str, float], label: str) -> None:
        stats = self.task.stats()
        bag.write_decision(DecisionRecord(
            decided_ns=t0, action_ns=result.action_start_ns, done_ns=result.end_ns,
            sensed_ns=result.sense_time_ns or 0,
            state=self.perception.state_array(), state_dims=self.perception.dims,
            expert=decision.expert, latency_s=decision.latency_s,
            expert_cost=[consulted.get(r, -1.0) for r in self.roles], cost_label=label,
            action=actions[decision.action], perceptions=result.perceptions,
            reward=result.reward,
            blocks=(stats.get("blocks_pushed", 0), stats.get("blocks_missed", 0)),
            info=result.info, camera_images=self.spec.camera_images))


def _blocks(task: Any) -> tuple[int, int] | None:
    s = task.stats()
    if "blocks_pushed" in s:
        return s["blocks_pushed"], s["blocks_missed"]
    return None


def _progress(total: int, enabled: bool, desc: str) -> Any:
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="dec", file=sys.stderr, leave=False)


def run(spec: RunSpec, out: str | Path, progress: bool = False) -> dict[str, Any]:
    """Validate, prepare ``out``, execute, and return the summary."""
    runner = Run(spec)  # validates everything before touching the output directory
    out_dir = prepare_output(out)
    return runner.execute(out_dir, progress=progress)
