"""The headless runner: one run of a controller on a task, recorded to a ROS 1 bag.

It drives the one loop of :mod:`habitbench.loop.episode` (world half and decide half) as fast as
the machine allows, sim time advancing by each decision's latency and each action's duration.

A run directory holds ``run.bag`` and, once the run is complete, ``summary.json`` (written
last, atomically): a directory with a summary is a finished run.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
from collections.abc import Iterator, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from decision.controller import Controller
from decision.errors import NonFiniteReward, PluginFault
from decision.faults import watch
from decision.timing import TIME_MODELS
from habitbench.errors import ConfigError, Interrupted, OutputExistsError, RunFailed
from habitbench.limits import (
    MAX_DECISIONS,
    MAX_TIME_SCALE,
    MAX_TIMEOUT_S,
    check_count,
    check_number,
)
from habitbench.loop.config import resolve, with_task_defaults
from habitbench.loop.episode import Agent, Episode
from habitbench.outputs import check_output, write_json_atomic
from habitbench.version import __version__
from recording import DEFAULT_COMPRESSION, BagRecorder, WriteFailed, check_recording
from recording.run_log import RunLog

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
    decision_timeout_s: float | None = 30.0
    camera_images: bool = True
    #: how the bag is written (not what the run does): the recording level
    #: (``full``/``decisions``) and the chunk compression (``none``/``lz4``/``bz2``)
    record: str = "full"
    bag_compression: str = DEFAULT_COMPRESSION

    def validate(self) -> None:
        """The run's own options; the task, its backend, case and settings are checked when
        the episode is built (by the task's plugin)."""
        check_count("decisions", self.decisions, MAX_DECISIONS)
        if self.time_model not in TIME_MODELS:
            raise ConfigError(
                f"unknown time model {self.time_model!r}; choose {', '.join(TIME_MODELS)}"
            )
        check_number("time scale", self.time_scale, MAX_TIME_SCALE)
        if self.decision_timeout_s is not None:
            check_number("decision timeout (s)", self.decision_timeout_s, MAX_TIMEOUT_S)
        check_recording(self.bag_compression, self.record)

    def resolved(self) -> tuple[Controller, dict[str, Any]]:
        """The controller (loaded, every parameter validated) and the task's settings, with
        the task's defaults for this controller under the user's ``--set``s: resolved once
        per spec and kept on it, so that the one :meth:`check` of a sweep's point in the
        parent is what the run uses in its worker (the spec carries it there, pickled).
        """
        key = (self.controller, self.task, tuple(sorted(self.sets.items())))
        kept = self.__dict__.get("_resolved")
        if kept is None or kept[0] != key:  # keyed on its inputs: ``sets`` is a mutable map
            value = resolve(
                self.controller, with_task_defaults(self.task, self.controller, self.sets)
            )
            kept = (key, value)
            object.__setattr__(self, "_resolved", kept)  # a cache, not a field: frozen still
        return kept[1]

    def check(self) -> None:
        """Everything :class:`Run` would refuse, without building the world: the options,
        the controller and its parameters, the task, backend, case and settings. Why: a
        sweep or comparison checks every point before its first run starts."""
        from tasks.registry import build_config, check_backend, get_task

        self.validate()
        _, task_settings = self.resolved()
        check_backend(self.task, self.backend)
        build_config(get_task(self.task), self.case, task_settings)

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["sets"] = dict(self.sets)
        return d


def prepare_output(out: str | Path) -> Path:
    """Create ``out`` for a new run; refuse a used or unwritable directory, touching nothing.

    The place is judged by the one check of every ``--out``
    (:func:`habitbench.outputs.check_output`); a run adds only that its directory be new or
    empty."""
    path = check_output(out)
    if path.exists() and any(path.iterdir()):
        raise OutputExistsError(
            f"--out {path} already holds files; choose a new directory (nothing overwritten)"
        )
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"cannot create --out {path}: {exc.strerror}") from None
    return path


class Run:
    """One run in progress; ``execute()`` does it all. Building it checks every option, the
    task's settings and the controller's parameters, before any output exists."""

    def __init__(self, spec: RunSpec) -> None:
        spec.validate()
        self.spec = spec
        self.controller, task_settings = spec.resolved()
        self.episode = Episode(
            spec.task,
            spec.backend,
            spec.case,
            task_settings,
            spec.seed,
            spec.decisions,
            spec.camera_images and spec.record == "full",
            per_step=spec.record == "full",
        )
        try:
            self.agent = Agent.build(
                self.controller,
                len(self.episode.actions),
                spec.seed,
                spec.time_model,
                spec.time_scale,
                spec.decision_timeout_s,
            )
        except BaseException:
            self.episode.close()
            raise
        self.roles = self.agent.roles
        self.recorder: BagRecorder | None = None  # the run's bag writer, once it has run

    def run_info(self) -> dict[str, Any]:
        return {
            "habitbench": __version__,
            "spec": self.spec.as_dict(),
            "actions": list(self.episode.actions),
            "roles": self.roles,
            "experts": {r: type(e).name for r, e in self.agent.layer.experts.items()},
        }

    def execute(
        self,
        out_dir: Path,
        progress: bool = False,
        keep: bool = False,
        stop_on_signals: bool = False,
    ) -> dict[str, Any]:
        """Run all decisions, recording to ``out_dir/run.bag``; return the summary. The task
        is closed whatever happens (a PyBullet client must not leak). ``keep``: the
        recorder (``self.recorder``) keeps what the run's record is read from
        (:func:`recording.reader.read_written`).

        ``stop_on_signals`` (a run of its own, in the main thread): SIGINT and SIGTERM end
        the run after the decision in progress; the bag is closed with an end record of
        status ``stopped`` (a reader sees every decision made and that the run is
        incomplete), the summary is written, then :class:`Interrupted` is raised. Without
        it (a sweep's worker) the parent decides what a signal means."""
        try:
            with _stopping_on_signals(self) if stop_on_signals else contextlib.nullcontext():
                return self._execute(out_dir, progress, keep)
        finally:
            self.episode.close()

    #: the signal that asked the run to stop (set by the handler, read once per decision)
    _stop_signal = 0

    def _execute(self, out_dir: Path, progress: bool, keep: bool) -> dict[str, Any]:
        spec, episode, agent = self.spec, self.episode, self.agent
        n = spec.decisions
        bag_path = out_dir / BAG_NAME
        status: dict[str, Any] = {"status": "ok"}
        done = 0
        bar = _progress(n, progress, f"{spec.controller} s{spec.seed}")
        state = episode.begin()
        self.recorder = BagRecorder(bag_path, spec.bag_compression, spec.record, keep)
        log = RunLog(self.run_info, self.recorder)
        try:
            with self.recorder, watch():
                log.begin()
                try:
                    for i in range(n):
                        if self._stop_signal:
                            name = signal.Signals(self._stop_signal).name
                            status = {
                                "status": "stopped",
                                "stop_reason": f"interrupted by {name} at decision {done} of {n}",
                            }
                            break
                        decision = agent.decide(state)
                        step = episode.step(decision.action, decision.latency_s)
                        result = step.result
                        agent.learn(
                            state,
                            decision,
                            result.reward,
                            step.next_state,
                            result.terminal,
                            step.signals,
                        )
                        log.add(
                            episode.record(
                                step,
                                decision.expert,
                                decision.latency_s,
                                agent.costs(decision),
                                agent.cost_label,
                                index=i,
                            )
                        )
                        state = episode.next_trial() if result.terminal else step.next_state
                        done = i + 1
                        if bar is not None:
                            bar.update(1)
                        if episode.finished:  # trial-based tasks end after their last trial
                            break
                except (PluginFault, NonFiniteReward) as exc:
                    status = {"status": "failed", "error": str(exc), "failed_at_decision": done}
                finally:
                    if bar is not None:
                        bar.close()
                    log.flush()  # the decisions made are recorded, whatever ended the run
                # not written when an exception passes: a bag without it is of a run killed
                # or crashed before its end
                log.end(episode.task.sim_time_ns, **status, decisions_done=done)
        except WriteFailed as exc:  # a full disk: the recorder closed the bag as it could
            raise RunFailed(f"run stopped at decision {done}: {exc}") from None
        extra = {**status, "spec": spec.as_dict(), "task_stats": episode.task.stats()}
        summary = (
            episode.summary(
                log.rewards,
                log.experts,
                log.latencies,
                agent.planning_s,
                episode.task.sim_time_ns * 1e-9,
                extra,
            )
            if done
            else {**status, "decisions": 0, "spec": spec.as_dict()}
        )
        write_json_atomic(out_dir / SUMMARY_NAME, summary)
        if status["status"] == "stopped":
            raise Interrupted(
                f"{status['stop_reason']}: {bag_path} holds the {done} decisions made, "
                "marked incomplete",
                self._stop_signal,
                runs_kept=False,
            )
        if status["status"] != "ok":
            raise RunFailed(
                f"run stopped at decision {done}: {status['error']} (bag so far: {bag_path})"
            )
        return summary


@contextlib.contextmanager
def _stopping_on_signals(run: Run) -> Iterator[None]:
    """SIGINT and SIGTERM ask ``run`` to stop after its current decision (a flag, checked
    once per decision: a record is never cut in half, the bag is always closed)."""

    def handler(signum: int, frame: Any) -> None:
        run._stop_signal = signum

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _progress(total: int, enabled: bool, desc: str) -> Any:
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="dec", file=sys.stderr, leave=False)


def run(
    spec: RunSpec, out: str | Path, progress: bool = False, stop_on_signals: bool = False
) -> dict[str, Any]:
    """Validate, prepare ``out``, execute, and return the summary (``stop_on_signals``: see
    :meth:`Run.execute`)."""
    runner = Run(spec)  # validates everything before touching the output directory
    out_dir = prepare_output(out)
    return runner.execute(out_dir, progress=progress, stop_on_signals=stop_on_signals)
