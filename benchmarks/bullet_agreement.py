"""Agreement of the PyBullet world with the reference task, printed as JSON.

Same action sequences on both backends (zero decision time), 2,500 decisions: the fixed
cyclic policies (every rotation of DN-DN-DN-DN-PA and of DN-DN-PA) and uniform random ones,
in the regular and the speed-shift case (BS 8 -> 13.2 at decision 1250). A decision agrees
when the perceptions and the reward are the same. Disagreements are broken down by action
and kind, for docs/bullet.md.

    .venv/bin/python benchmarks/bullet_agreement.py [--decisions 2500] [--seeds 2]
"""

from __future__ import annotations

import argparse
import json
from collections import Counter

import numpy as np

from tasks.conveyor import ConveyorConfig, ReferenceConveyor

NAMES = ("DN", "LC", "PA")


def compare(world, actions, shift_at):
    world.reset(0)
    ref = ReferenceConveyor(ConveyorConfig())
    kinds: Counter[str] = Counter()
    same = 0
    for i, a in enumerate(actions):
        if i == shift_at:
            world.set_parameter("belt_speed", 13.2)
            ref.set_parameter("belt_speed", 13.2)
        s, r = world.step(int(a)), ref.step(int(a))
        if s.perceptions == r.perceptions and abs(s.reward - r.reward) < 1e-9:
            same += 1
        else:
            kinds[f"{NAMES[a]} bullet {s.perceptions} {s.reward:+.2f} vs reference "
                  f"{r.perceptions} {r.reward:+.2f}"] += 1
    return same / len(actions), dict(kinds), world.stats(), ref.stats()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--decisions", type=int, default=2500)
    ap.add_argument("--seeds", type=int, default=2)
    args = ap.parse_args()
    from bullet_sim.conveyor_world import BulletConveyor

    world = BulletConveyor(ConveyorConfig())
    n = args.decisions
    runs = {}
    for case, shift in (("regular", None), ("speed-shift", n // 2)):
        for cycle in ([0, 0, 0, 0, 2], [0, 0, 2]):
            for rot in range(len(cycle)):
                c = cycle[rot:] + cycle[:rot]
                acts = [c[i % len(c)] for i in range(n)]
                runs[f"{case} cyclic {'-'.join(NAMES[a] for a in c)}"] = compare(
                    world, acts, shift)
        for seed in range(1, args.seeds + 1):
            acts = np.random.default_rng(seed).integers(0, 3, n)
            runs[f"{case} random seed {seed}"] = compare(world, acts, shift)
    out = {name: {"agreement": round(rate, 4), "disagreements": kinds,
                  "bullet_stats": ws, "reference_stats": rs}
           for name, (rate, kinds, ws, rs) in runs.items()}
    rates = [v["agreement"] for v in out.values()]
    print(json.dumps({"decisions": n, "min_agreement": min(rates),
                      "mean_agreement": round(float(np.mean(rates)), 4), "runs": out}, indent=1))
    world.close()


if __name__ == "__main__":
    main()
