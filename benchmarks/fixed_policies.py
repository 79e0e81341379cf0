"""Reward per decision of fixed action sequences on the reference belt, printed as JSON.

Why the habit does or does not break at the speed shift is a property of the task before it is
one of the learner: this prints what each open-loop policy earns under each timing reading
(``tasks.conveyor.TIMING_PRESETS``) at the regular speed and at the shifted one, and, for
"PushArm always", across the action durations the findings map sweeps. Then, per seed, what
the habitual expert (MF, the paper's parameters, the default timing) has made of it through the
speed shift: its share of PushArms and its reward per decision in the 375 decisions (15 %)
before the shift, just after it and at the end. Deterministic for the seeds. docs/paper.md
("Why") quotes them::

    .venv/bin/python benchmarks/fixed_policies.py [--decisions 3000] [--seed 1] [--mf-seeds 20]
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from decision.layer import DecisionLayer
from tasks.conveyor import TIMING_PRESETS, ConveyorConfig, ReferenceConveyor
from tasks.perception import MemoryStates

DN, LC, PA = 0, 1, 2
POLICIES: dict[str, list[int]] = {
    "PA": [PA],
    "DN-PA": [DN, PA],
    "DN-DN-PA": [DN, DN, PA],
    "DN-DN-DN-DN-PA": [DN, DN, DN, DN, PA],
    "LC-PA": [LC, PA],
    "PA-PA-LC": [PA, PA, LC],
    "LC-DN-PA": [LC, DN, PA],
}
#: MF's per-decision cost under the default modelled clock (decision/timing.py), s
DECISION_S = 4e-5
DURATIONS_MS = (95, 97, 99, 100, 101, 103, 105, 107)


def rate(config: ConveyorConfig, policy: list[int], decisions: int, seed: int) -> float:
    """Mean reward per decision of ``policy`` repeated for ``decisions`` decisions."""
    task = ReferenceConveyor(config, seed)
    total = 0.0
    for i in range(decisions):
        total += task.step(policy[i % len(policy)], DECISION_S).reward
    return round(total / decisions, 4)


def mf_through_the_shift(seed: int, decisions: int = 2500) -> dict[str, float]:
    """One MF run of the Speed Shift case (shift at the middle): PushArm share and reward per
    decision in the 15 % windows before the shift, just after it and at the end."""
    cfg = ConveyorConfig()
    layer = DecisionLayer.build("mf", 3, seed=seed)
    task = ReferenceConveyor(cfg, seed)
    perception = MemoryStates(task.modalities)
    state = perception.reset(task.sim_time_ns)
    actions, rewards = [], []
    shift = decisions // 2
    for i in range(decisions):
        if i == shift:
            task.set_parameter("belt_speed", cfg.shift_speed)
        d = layer.decide(state)
        r = task.step(int(d.action), d.latency_s)
        nxt = perception.observe(r)
        layer.learn(state, int(d.action), r.reward, nxt, False, d)
        state = nxt
        actions.append(int(d.action))
        rewards.append(r.reward)
    a, rw, w = np.array(actions), np.array(rewards), round(0.15 * decisions)
    windows = {"before": slice(shift - w, shift), "after": slice(shift, shift + w)}
    windows["end"] = slice(decisions - w, decisions)
    out = {f"pa_share_{k}": round(float((a[s] == PA).mean()), 3) for k, s in windows.items()}
    out.update({f"reward_{k}": round(float(rw[s].mean()), 4) for k, s in windows.items()})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--decisions", type=int, default=3000, help="decisions per policy")
    ap.add_argument("--seed", type=int, default=1, help="seed of the timing jitter")
    ap.add_argument("--mf-seeds", type=int, default=20, help="MF runs through the shift")
    args = ap.parse_args()
    base = ConveyorConfig()
    speeds = (base.belt_speed, base.shift_speed)
    out: dict = {"decisions": args.decisions, "seed": args.seed, "timings": {}}
    for name, preset in TIMING_PRESETS.items():
        table = {}
        for speed in speeds:
            cfg = ConveyorConfig(belt_speed=speed, **preset)
            table[f"BS {speed}"] = {
                p: rate(cfg, seq, args.decisions, args.seed) for p, seq in POLICIES.items()
            }
        out["timings"][name] = table
    sweep = {}
    for ms in DURATIONS_MS:
        row = {}
        for jitter in (0, 1):
            for speed in speeds:
                d = round(ms * 1e6)
                cfg = ConveyorConfig(
                    belt_speed=speed,
                    action_durations_ns=(d, d, d),
                    action_jitter_ns=jitter * TIMING_PRESETS["paper"]["action_jitter_ns"],
                    latency_jitter_ns=jitter * TIMING_PRESETS["paper"]["latency_jitter_ns"],
                )
                row[f"BS {speed}, jitter x{jitter}"] = rate(cfg, [PA], args.decisions, args.seed)
        sweep[f"{ms} ms"] = row
    out["pa_always_by_duration"] = sweep
    runs = [mf_through_the_shift(seed) for seed in range(args.mf_seeds)]
    fell = [r for r in runs if r["reward_after"] < r["reward_before"] - 0.02]
    out["mf_through_the_shift"] = {
        "runs": runs,
        "seeds": args.mf_seeds,
        "fell_after_shift": len(fell),  # reward just after < before - 0.02
        "mean_reward_after_of_those_that_fell": round(
            float(np.mean([r["reward_after"] for r in fell])) if fell else float("nan"), 4
        ),
    }
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
