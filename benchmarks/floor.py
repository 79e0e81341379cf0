#!/usr/bin/env python3
"""The floor: what a decision of the reference conveyor with MF costs when nothing else runs.

``floor_mf`` is a self-contained loop of the task as SPEC.md states it (the belt's lattice,
the ``paper`` timing's jitter, the two 8-element memories, the state index, Q-learning with a
softmax, the decision's 4 µs charged to sim time), written apart from ``tasks/`` and
``decision/``: it imports no project code but for the constants it reads. For a seed it must
give the project's run exactly (every reward, action and the final clock; ``tests/test_floor.py``
asserts it), which checks the task's rules a second way; its cost per decision is the floor
the project's one loop is measured against.

Prints one JSON object: in-process CPU per decision (``time.process_time``, minimum over
``--repeats``, the floor and the project alternating in one process) of the floor and of
``habitbench.loop.runner.run`` at ``--record decisions`` and ``full``, and each as a multiple of
the floor; MB's run against the floor of its sweeps (:func:`mb_sweeps_floor`: sweeps a decision
times one bare numpy sweep of its focused model, plus the focus step), with the host's steal
and load beside them. The sweep and the focus step are timed just after each MB run, and
``mb_multiple_paired`` gives each MB run over the floor timed beside it, with their median.
``mb_rest_of_loop`` splits an MB decision in its plans and the rest of the loop, each as a
multiple of the same floor: where the rest alone is near the bar, no plan meets it.
Timed apart, the two moved with the host's speed from minute to minute: 2.2x to 4.3x in three
runs of the same tree.

    .venv/bin/python benchmarks/floor.py [--decisions 2500] [--repeats 3] [--seed 0]
        [--collector habitbench|python]
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import platform
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from hoststat import load_average_1min, steal, steal_pct  # noqa: E402

# The numbers the floor takes from the paper's settings (SPEC.md §2-§5), by value:
ACTION_NS = 100_000_000  # every action lasts State Max Duration under the paper timing
LATENCY_MEAN_NS, LATE_END_MEAN_NS = 2_000_000, 1_000_000  # the ROS jitter's means
JITTER_SHAPE, JITTER_STREAM = 2.0, 0x7113  # Gamma(2) delays, drawn from the seed's own stream
MF_STREAM = 2  # the role key of MF's random stream (common random numbers across controllers)
MF_DECISION_NS = 4_000  # one habitual decision's modelled cost (decision/timing.py)
BELT_SPEED, IBD, BELT_LENGTH = 8.0, 4.0, 8.0  # spaces/s, spaces, spaces
CAMERA_ZONE, ARM_ZONE = (1.5, 2.5), (5.5, 6.5)
COST, PUSH_REWARD = 0.03, 1.0
MEMORY, STATE_MAX_NS = 8, 100_000_000
ALPHA, GAMMA, TAU = 0.1, 0.9999, 0.05
DN, LC, PA = 0, 1, 2
ACTIONS = ("DN", "LC", "PA")


@dataclass
class FloorRun:
    rewards: list[float]
    actions: list[int]
    clock_ns: int
    pushed: int
    missed: int


def floor_mf(seed: int, decisions: int) -> FloorRun:
    """MF alone on the reference conveyor, Regular case, paper timing and parameters."""
    # every draw made up front: Generator.gamma(k, θ) is θ·standard_gamma(k), and an array of
    # draws is the stream of single ones, so the values are those the task draws one by one
    jitter = np.random.default_rng([seed, JITTER_STREAM]).standard_gamma(
        JITTER_SHAPE, 2 * decisions
    )
    lat_scale, end_scale = LATENCY_MEAN_NS / JITTER_SHAPE, LATE_END_MEAN_NS / JITTER_SHAPE
    late_starts = [int(round(lat_scale * g)) for g in jitter[0::2].tolist()]
    late_ends = [int(round(end_scale * g)) for g in jitter[1::2].tolist()]
    uniforms = (
        np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(MF_STREAM,)))
        .random(decisions)
        .tolist()
    )
    exp = math.exp  # equal to numpy's exp on this task's arguments (the test compares runs)
    mask = (1 << MEMORY) - 1
    t = 0
    m_bs = m_bt = 0
    last_shift = 0
    ids: dict[int, int] = {0: 0}
    q: list[list[float]] = [[0.0, 0.0, 0.0]]
    passed = 0  # blocks that reached the belt's end (pushed or missed)
    pending: list[int] = []  # pushed blocks not yet past the end, ascending
    pushed = missed = 0
    rewards: list[float] = []
    actions: list[int] = []
    s = 0
    for i in range(decisions):
        # decide: softmax over the state's Q row, one uniform draw, inverse CDF
        row = q[s]
        top = max(row)
        e0, e1, e2 = exp((row[0] - top) / TAU), exp((row[1] - top) / TAU), exp((row[2] - top) / TAU)
        total = e0 + e1 + e2
        p0 = e0 / total
        c1 = p0 + e1 / total
        x = uniforms[i] * (c1 + e2 / total)
        a = 0 if x < p0 else (1 if x < c1 else 2)
        # act: the decision's charge, the transport's delay, the action, its late end
        start = t + MF_DECISION_NS + late_starts[i]
        sense = start + ACTION_NS // 2
        end = start + ACTION_NS + late_ends[i]
        r = 0.0
        perceived = -1
        datum = 0
        if a != DN:
            d = BELT_SPEED * (sense / 1e9)
            lo, hi = CAMERA_ZONE if a == LC else ARM_ZONE
            inside = [
                j
                for j in range(
                    max(math.floor((d - hi) / IBD) + 1, 0), math.floor((d - lo) / IBD) + 1
                )
                if j >= passed and j not in pending
            ]
            if a == LC:
                r, perceived, datum = -COST, 0, int(bool(inside))
            else:
                pending.extend(inside)
                pushed += len(inside)
                r, perceived, datum = -COST + PUSH_REWARD * len(inside), 1, int(bool(inside))
        t = end
        reached = math.floor((BELT_SPEED * (t / 1e9) - BELT_LENGTH) / IBD) + 1
        while passed < reached:
            if pending and pending[0] == passed:
                pending.pop(0)
            else:
                missed += 1
            passed += 1
        # perceive: memories shift every State Max Duration, and at a perception's instant
        if perceived >= 0:
            elapsed = sense - last_shift
            n = elapsed // STATE_MAX_NS
            if n > 0 and elapsed % STATE_MAX_NS == 0:
                n -= 1  # a shift due at the sense instant is the perception's own
            if n > 0:
                m_bs, m_bt = (m_bs << n) & mask, (m_bt << n) & mask
                last_shift += n * STATE_MAX_NS
            m_bs = ((m_bs << 1) & mask) | (datum if perceived == 0 else 0)
            m_bt = ((m_bt << 1) & mask) | (datum if perceived == 1 else 0)
            last_shift = sense
        n = (t - last_shift) // STATE_MAX_NS
        if n > 0:
            n = min(n, MEMORY)
            m_bs, m_bt = (m_bs << n) & mask, (m_bt << n) & mask
            last_shift += ((t - last_shift) // STATE_MAX_NS) * STATE_MAX_NS
        key = m_bs | (m_bt << MEMORY)
        s2 = ids.get(key)
        if s2 is None:
            s2 = ids[key] = len(q)
            q.append([0.0, 0.0, 0.0])
        # learn: one-hot Q-learning, Eqs. (2)-(3)
        row = q[s]
        row[a] += ALPHA * (r + GAMMA * max(q[s2]) - row[a])
        rewards.append(r)
        actions.append(a)
        s = s2
    return FloorRun(rewards, actions, t, pushed, missed)


def project_run(seed: int, decisions: int, record: str, out: Path, controller: str = "mf"):
    """The project's own run (``habitbench run`` in-process), its bag read back."""
    from habitbench.loop.runner import RunSpec, run
    from recording import read_run

    summary = run(
        RunSpec(controller=controller, decisions=decisions, seed=seed, record=record), out
    )
    return summary, read_run(out / "run.bag")


@dataclass
class MBFloor:
    """MB's floor: the sweeps a decision of the project's MB run, and a timer of one bare
    sweep and one focus step of its final model (numpy on the focused sub-model, what a
    sweep cannot do with less). The floor is sweeps a decision x a sweep's cost + the
    focus's. (The floor of "The one loop, close to its floor": MB's sweeps.)"""

    sweeps_per_decision: float
    focus_states: int
    known_states: int
    one_sweep: Callable[[], object]
    focus_step: Callable[[], object]

    def time(self, n: int = 2000) -> tuple[float, float]:
        """(sweep µs, focus µs) now, each the best of 3 rounds of ``n`` calls: timed beside
        each MB run, since the host's speed moves between minutes more than MB does."""

        def best_us(fn: Callable[[], object]) -> float:
            return min(_cpu(lambda: [fn() for _ in range(n)]) for _ in range(3)) / n * 1e6

        return best_us(self.one_sweep), best_us(self.focus_step)

    def floor_us(self, sweep_us: float, focus_us: float) -> float:
        return self.sweeps_per_decision * sweep_us + focus_us


def mb_sweeps_floor(seed: int, decisions: int, out: Path) -> MBFloor:
    """The project's MB run, counting the value-iteration sweeps of every plan; its final
    model for :class:`MBFloor`'s timer."""
    from decision.experts.flexible import RowMax
    from habitbench.loop.runner import Run, RunSpec, prepare_output

    runner = Run(RunSpec(controller="mb", decisions=decisions, seed=seed, record="decisions"))
    mb = runner.agent.layer.experts["mb"]
    runner.execute(prepare_output(out), progress=False)
    current = mb.n_states - 1
    focus = mb.focus_states(current)
    sa, src, dst, edges = mb._sub_model(focus)
    prob, q2 = mb.edge_p.data[edges], mb.q.data[: mb.n_states].copy()
    r, gamma = q2.reshape(-1)[sa].copy(), mb.params.gamma

    # each state's value as its columns' running maximum, as the project's sweep takes it
    # (numpy's reduction over rows, a call of its inner loop per state, costs twice as much):
    # the floor is what a sweep cannot do with less
    state_values = RowMax(q2)

    def one_sweep() -> None:
        values = state_values()[dst] * prob
        backed = r + gamma * np.bincount(src, weights=values, minlength=len(sa))
        np.maximum.reduce(np.abs(backed - q2.reshape(-1)[sa]))

    return MBFloor(
        sweeps_per_decision=round(mb.sweeps_made / max(mb.plans_made, 1), 2),
        focus_states=int(len(focus)),
        known_states=int(mb.n_states),
        one_sweep=one_sweep,
        focus_step=lambda: mb.focus_states(current),
    )


def mb_rest_of_loop(seed: int, decisions: int, out: Path) -> tuple[float, float] | None:
    """``(decision µs, plan µs)`` of one MB run (``--record decisions``), each plan timed with
    the process clock around it: what the rest of the loop (the task, learning, recording,
    the softmax and the layer) costs beside MB's plans. The wrapper is put on the expert
    itself; a copy of the loop compiled with mypyc calls its own method, and this is None."""
    from habitbench.loop.runner import Run, RunSpec, prepare_output

    runner = Run(RunSpec(controller="mb", decisions=decisions, seed=seed, record="decisions"))
    mb = runner.agent.layer.experts["mb"]
    plan, clock, spent = mb.plan, time.process_time_ns, [0]

    def timed_plan(current: int) -> dict[str, float]:
        t0 = clock()
        try:
            return plan(current)
        finally:
            spent[0] += clock() - t0

    mb.plan = timed_plan
    whole = _cpu(lambda: runner.execute(prepare_output(out), progress=False))
    if not spent[0]:
        return None
    return whole / decisions * 1e6, spent[0] / decisions / 1e3


def matches(floor: FloorRun, rec) -> bool:
    """Whether the floor's run is the project's: every reward and action, and the clock."""
    return (
        rec.rewards.tolist() == floor.rewards
        and [ACTIONS.index(x) for x in rec.actions] == floor.actions
        and rec.end_clock_ns == floor.clock_ns
    )


def _rest_of_loop(split: list[tuple[float, float, float]]) -> dict[str, object] | None:
    """The MB run whose plans were timed, its least costly repeat: per decision, the plans,
    the rest of the loop, and that rest alone as a multiple of MB's floor timed beside it.
    Where the rest alone is above the bar (2.5x), no plan, however fast, meets it."""
    if not split:
        return None
    whole, plans, floor_us = min(split)
    return {
        "decision_us": round(whole, 2),
        "plans_us": round(plans, 2),
        "rest_us": round(whole - plans, 2),
        "plans_multiple_of_its_sweeps": round(plans / floor_us, 2),
        "rest_multiple_of_its_sweeps": round((whole - plans) / floor_us, 2),
    }


def _cpu(fn) -> float:
    t0 = time.process_time()
    fn()
    return time.process_time() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--decisions", type=int, default=2500)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--collector",
        choices=("habitbench", "python"),
        default="habitbench",
        help="the garbage collector as habitbench's own processes run it (heap frozen, "
        "parallel.COLLECTOR_THRESHOLDS; the default) or Python's defaults",
    )
    a = ap.parse_args()
    if a.decisions < 1 or a.repeats < 1:
        ap.error("--decisions and --repeats must be >= 1")
    from habitbench.loop.runner import RunSpec, run
    from habitbench.studies.parallel import freeze_heap

    if a.collector == "habitbench":  # as the command line and a sweep's workers run
        freeze_heap()

    floor = floor_mf(a.seed, a.decisions)
    with tempfile.TemporaryDirectory() as tmp:
        _, rec = project_run(a.seed, a.decisions, "decisions", Path(tmp) / "check")
        same = matches(floor, rec)
        mb_floor = mb_sweeps_floor(a.seed, a.decisions, Path(tmp) / "mb_floor")
        before = steal()
        times: dict[str, list[float]] = {"floor": [], "decisions": [], "full": [], "mb": []}
        mb_timed: list[tuple[float, float]] = []  # (sweep µs, focus µs) beside each MB run
        mb_split: list[tuple[float, float, float]] = []  # (decision, plan, floor µs), timed
        for k in range(a.repeats):
            times["floor"].append(_cpu(lambda: floor_mf(a.seed, a.decisions)))
            for level in ("decisions", "full"):
                out = Path(tmp) / f"{level}{k}"
                spec = RunSpec(decisions=a.decisions, seed=a.seed, record=level)
                times[level].append(_cpu(lambda spec=spec, out=out: run(spec, out)))
            out = Path(tmp) / f"mb{k}"
            spec = RunSpec(controller="mb", decisions=a.decisions, seed=a.seed, record="decisions")
            times["mb"].append(_cpu(lambda spec=spec, out=out: run(spec, out)))
            mb_timed.append(mb_floor.time())
            rest = mb_rest_of_loop(a.seed, a.decisions, Path(tmp) / f"mb_rest{k}")
            if rest is not None:
                mb_split.append((*rest, mb_floor.floor_us(*mb_timed[-1])))
        stolen = steal_pct(before, steal())
    us = {k: round(min(v) / a.decisions * 1e6, 2) for k, v in times.items()}
    sweep_us, focus_us = min(t[0] for t in mb_timed), min(t[1] for t in mb_timed)
    floor_us = mb_floor.floor_us(sweep_us, focus_us)
    # each MB run against the floor timed just after it: the ratio side by side
    paired = [
        mb_s / a.decisions * 1e6 / mb_floor.floor_us(*t)
        for mb_s, t in zip(times["mb"], mb_timed, strict=True)
    ]
    print(
        json.dumps(
            {
                "decisions": a.decisions,
                "seed": a.seed,
                "collector": {"as": a.collector, "thresholds": list(gc.get_threshold())},
                "reproduces_project_run": bool(same),
                "floor_reward": round(sum(floor.rewards), 6),
                "us_per_decision": us,
                "multiple_of_floor": {
                    "mf_decisions": round(us["decisions"] / us["floor"], 1),
                    "mf_full": round(us["full"] / us["floor"], 1),
                },
                "mb_decisions_us": us["mb"],
                "mb_sweeps_floor": {
                    "sweeps_per_decision": mb_floor.sweeps_per_decision,
                    "sweep_us": round(sweep_us, 2),
                    "focus_us": round(focus_us, 2),
                    "floor_us": round(floor_us, 2),
                    "focus_states": mb_floor.focus_states,
                    "known_states": mb_floor.known_states,
                },
                "mb_multiple_of_its_sweeps": round(us["mb"] / floor_us, 2),
                "mb_multiple_paired": {
                    "each_repeat": [round(x, 2) for x in paired],
                    "median": round(statistics.median(paired), 2),
                },
                "mb_rest_of_loop": _rest_of_loop(mb_split),
                "host": {
                    "steal_pct": stolen,
                    "load_1min": load_average_1min(),
                    "python": platform.python_version(),
                },
            },
            indent=1,
        )
    )
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
