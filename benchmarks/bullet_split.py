"""Where a PyBullet run's time goes, per decision, against ``stepSimulation``'s own.

The row of "The one loop, close to its floor" for the PyBullet world: the Python-side world
logic and the recording, each as a multiple of the physics (``stepSimulation``) time, bar
≤ 1×. A run of the project (``habitbench run --backend bullet``, MF, ``--record full`` by
default) is executed by the runner itself; its pieces are timed from outside with this
thread's CPU clock, wrapped around the calls the runner makes:

* ``step_simulation``: PyBullet's physics steps (``physics_clock``, inside the world);
* ``camera``: the camera's frames (``ZoneCamera.capture``: TinyRenderer, then detection);
* ``world_logic``: the rest of the task's step (riding cubes placed, trajectories
  commanded, contacts and joints read, the Perception Module, bookkeeping);
* ``decision_layer``: deciding and learning (the agent's half of the loop);
* ``recording``: the decision's record built and written to the bag (joint states at the
  driver's rate at ``full``).

Prints JSON; the run with the least CPU of ``--repeats`` is reported (a shared host's noise
only adds), with the host's steal and load::

    .venv/bin/python benchmarks/bullet_split.py [--decisions 300] [--record full]
        [--repeats 3] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hoststat import load_average_1min, steal, steal_pct
from physics_clock import time_steps

from bullet_sim.camera import ZoneCamera
from habitbench.loop.runner import Run, RunSpec, prepare_output
from recording.run_log import RunLog

clock = time.thread_time


def _timed(fn: Callable[..., Any], spent: list[float]) -> Callable[..., Any]:
    def timed(*args: Any, **kwargs: Any) -> Any:
        t = clock()
        try:
            return fn(*args, **kwargs)
        finally:
            spent[0] += clock() - t

    return timed


def measure(decisions: int, record: str, seed: int, out: Path) -> dict[str, Any]:
    """One run of the project, its pieces timed; µs per decision of each."""
    run = Run(RunSpec(backend="bullet", decisions=decisions, seed=seed, record=record))
    client = run.episode.task.client
    physics = time_steps(client)
    steps0 = client.steps
    spent = {k: [0.0] for k in ("step", "camera", "decide", "learn", "record", "write")}
    capture = ZoneCamera.capture
    write = RunLog._record  # one decision's recording, made now or with a batch (RunLog.add)
    episode, agent = run.episode, run.agent
    episode.step = _timed(episode.step, spent["step"])  # type: ignore[method-assign]
    episode.record = _timed(episode.record, spent["record"])  # type: ignore[method-assign]
    agent.decide = _timed(agent.decide, spent["decide"])  # type: ignore[method-assign]
    agent.learn = _timed(agent.learn, spent["learn"])  # type: ignore[method-assign]
    ZoneCamera.capture = _timed(capture, spent["camera"])  # type: ignore[method-assign]
    RunLog._record = _timed(write, spent["write"])  # type: ignore[method-assign]
    cpu = time.process_time()
    try:
        summary = run.execute(prepare_output(out))
    finally:
        ZoneCamera.capture = capture  # type: ignore[method-assign]
        RunLog._record = write  # type: ignore[method-assign]
    cpu = time.process_time() - cpu
    steps = client.steps - steps0
    s = {k: v[0] for k, v in spent.items()}
    world = s["step"] - physics[0] - s["camera"]
    recording = s["record"] + s["write"]

    def us(x: float) -> float:
        return round(x / decisions * 1e6, 1)

    return {
        "cpu_s": round(cpu, 3),
        "physics_steps_per_decision": round(steps / decisions, 2),
        "cumulative_reward": round(float(summary["cumulative_reward"]), 6),
        "us_per_decision": {
            "step_simulation": us(physics[0]),
            "camera": us(s["camera"]),
            "world_logic": us(world),
            "decision_layer": us(s["decide"] + s["learn"]),
            "recording": us(recording),
            "whole_run": us(cpu),
        },
        "per_step_simulation": {
            "world_logic": round(world / physics[0], 3),
            "recording": round(recording / physics[0], 3),
            "world_logic_and_recording": round((world + recording) / physics[0], 3),
        },
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--decisions", type=int, default=300)
    ap.add_argument("--record", choices=("full", "decisions"), default="full")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    if a.decisions < 1 or a.repeats < 1:
        ap.error("--decisions and --repeats must be >= 1")
    before, load = steal(), load_average_1min()
    with tempfile.TemporaryDirectory() as tmp:
        runs = [
            measure(a.decisions, a.record, a.seed, Path(tmp) / f"run{k}") for k in range(a.repeats)
        ]
    best = min(runs, key=lambda r: r["cpu_s"])
    out = {
        "decisions": a.decisions,
        "record": a.record,
        "seed": a.seed,
        "best_of": a.repeats,
        **best,
        "bar": "world_logic_and_recording <= 1 (issue 25)",
        "each_repeat_ratio": [r["per_step_simulation"]["world_logic_and_recording"] for r in runs],
        "host": {
            "steal_pct": steal_pct(before, steal()),
            "load_1min_before": load,
            "python": platform.python_version(),
        },
    }
    json.dump(out, sys.stdout, indent=1)
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
