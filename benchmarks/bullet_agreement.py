"""Agreement of the PyBullet world with the reference task, printed as JSON.

Same action sequences on both backends (zero decision time), 2,500 decisions: the fixed
cyclic policies (every rotation of DN-DN-DN-DN-PA and of DN-DN-PA) and uniform random ones,
in the regular and the speed-shift case (BS 8 -> 13.2 at decision 1250). A decision agrees
when the perceptions and the reward are the same. Disagreements are broken down by action
and kind, for docs/bullet.md.

    .venv/bin/python benchmarks/bullet_agreement.py [--decisions 2500] [--seeds 2]

With ``--convergence N``: instead, the total reward of DN-DN-PA, DN x4-PA and a random
sequence (seed 1), N decisions each, at BS 8 and 13.2, on the reference and on the PyBullet
world at 240, 480 and 960 Hz (the physics rate is ``BulletConveyor(physics_hz=...)``), and the
largest relative spread between the rates; ``--timing phase-locked`` runs them under that
timing preset (``tasks.conveyor.TIMING_PRESETS``) instead of the default ``paper``, and
``--random-seeds K`` adds random sequences of seeds 2 .. K. ``--explain`` adds, per row, every
block whose fate differs between the rates, with what happened to it at each rate (the cube
ledger's events: the paddle's first contact, face or side, and the block's position at that
PushArm's midpoint; recaptures; later face contacts; pushed or missed) and its cause:

* ``edge of C_a``: the first contact is the face at some rates and the side at others, for a
  block within ``EDGE_SPACES`` of an edge of C_a at the PushArm's midpoint;
* ``bumped``: the paddle's side met it first at every rate (a block just outside C_a, or a
  free cube); what it did afterwards, free, under full dynamics, differs;
* ``face, then``: the face met it first at every rate; whether it left the belt over a side
  before the PushArm ended differs;
* ``met at some rates``: the paddle met it at some rates only.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter

import numpy as np

from tasks.conveyor import TIMING_PRESETS, ConveyorConfig, ReferenceConveyor

NAMES = ("DN", "LC", "PA")
RATES_HZ = (240, 480, 960)
EDGE_SPACES = 0.02  # a block this near an edge of C_a at the midpoint is "at the edge"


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
            kinds[
                f"{NAMES[a]} bullet {s.perceptions} {s.reward:+.2f} vs reference "
                f"{r.perceptions} {r.reward:+.2f}"
            ] += 1
    return same / len(actions), dict(kinds), world.stats(), ref.stats()


def explain(events: dict[int, list], arm_zone: tuple[float, float]) -> list[dict]:
    """The blocks whose fate (pushed or not) differs between the rates, each with its events
    at every rate and its cause (the module's docstring). ``events``: rate -> the ledger's
    events of one run."""
    fates = {
        hz: {j: what for _, j, what, _ in ev if what in ("pushed", "missed")}
        for hz, ev in events.items()
    }
    blocks = sorted(set().union(*(f.keys() for f in fates.values())))
    out = []
    for j in blocks:
        if len({fates[hz].get(j) for hz in fates}) < 2:
            continue
        life = {
            hz: [(k, what, round(x, 5)) for k, b, what, x in ev if b == j]
            for hz, ev in events.items()
        }
        first = {
            hz: next(((what, x) for _, what, x in life[hz] if what in ("face", "side")), None)
            for hz in life
        }
        kinds = {f[0] if f else None for f in first.values()}
        where = next((f[1] for f in first.values() if f), None)
        if None in kinds:
            cause = "met at some rates"
        elif kinds == {"face", "side"}:
            edge = min(abs(where - arm_zone[0]), abs(where - arm_zone[1]))
            cause = "edge of C_a" if edge < EDGE_SPACES else "face or side, away from the edges"
        elif kinds == {"side"}:
            cause = "bumped"
        else:
            cause = "face, then"
        out.append(
            {
                "block": j,
                "cause": cause,
                "position_at_midpoint": where,
                "fate": {f"{hz} Hz": fates[hz].get(j) for hz in fates},
                "events": {
                    f"{hz} Hz": " > ".join(f"{what} (push {k}, at {x})" for k, what, x in life[hz])
                    for hz in life
                },
            }
        )
    return out


def convergence(
    n: int, timing: str = "paper", random_seeds: int = 1, with_blocks: bool = False
) -> dict:
    """Rewards of fixed sequences at 240, 480 and 960 Hz (and on the reference), under the
    timing preset ``timing``; random sequences of seeds 1 .. ``random_seeds`` (the first is
    the row ``random``, the others ``random seed k``); with ``with_blocks``, each row's
    blocks whose fate differs between the rates (:func:`explain`)."""
    from bullet_sim.conveyor_world import BulletConveyor

    sequences = {"DN-DN-PA": [0, 0, 2], "DNx4-PA": [0, 0, 0, 0, 2]}
    randoms = {"random" if k == 1 else f"random seed {k}": k for k in range(1, random_seeds + 1)}
    out: dict = {}
    for speed in (8.0, 13.2):
        cfg = ConveyorConfig(belt_speed=speed, **TIMING_PRESETS[timing])
        for name in [*sequences, *randoms]:
            acts = (
                [int(a) for a in np.random.default_rng(randoms[name]).integers(0, 3, n)]
                if name in randoms
                else [sequences[name][i % len(sequences[name])] for i in range(n)]
            )
            ref = ReferenceConveyor(cfg)
            row = {"reference": round(sum(ref.step(a).reward for a in acts), 2)}
            events = {}
            for hz in RATES_HZ:
                world = BulletConveyor(cfg, physics_hz=hz)
                world.cubes.events = events[hz] = []
                row[f"{hz} Hz"] = round(sum(world.step(a).reward for a in acts), 2)
                world.close()
            rates = [row[f"{hz} Hz"] for hz in RATES_HZ]
            row["spread"] = round((max(rates) - min(rates)) / max(map(abs, rates)), 4)
            if with_blocks:
                row["blocks"] = explain(events, cfg.arm_zone)
            out[f"BS {speed} {name}"] = row
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--decisions", type=int, default=2500)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument(
        "--convergence",
        type=int,
        default=0,
        metavar="N",
        help="rewards at 240/480/960 Hz of fixed sequences of N decisions",
    )
    ap.add_argument(
        "--timing",
        choices=sorted(TIMING_PRESETS),
        default="paper",
        help="timing preset of --convergence (default: paper)",
    )
    ap.add_argument(
        "--random-seeds",
        type=int,
        default=1,
        metavar="K",
        help="random sequences of seeds 1..K in --convergence (default 1)",
    )
    ap.add_argument(
        "--explain",
        action="store_true",
        help="with --convergence: every block whose fate differs between the rates, and why",
    )
    args = ap.parse_args()
    if args.explain and not args.convergence:
        ap.error("--explain goes with --convergence N")
    if args.convergence:
        print(
            json.dumps(
                {
                    "decisions": args.convergence,
                    "timing": args.timing,
                    "runs": convergence(
                        args.convergence, args.timing, args.random_seeds, args.explain
                    ),
                },
                indent=1,
            )
        )
        return
    from bullet_sim.conveyor_world import BulletConveyor

    world = BulletConveyor(ConveyorConfig())
    n = args.decisions
    runs = {}
    for case, shift in (("regular", None), ("speed-shift", n // 2)):
        for cycle in ([0, 0, 0, 0, 2], [0, 0, 2]):
            for rot in range(len(cycle)):
                c = cycle[rot:] + cycle[:rot]
                acts = [c[i % len(c)] for i in range(n)]
                runs[f"{case} cyclic {'-'.join(NAMES[a] for a in c)}"] = compare(world, acts, shift)
        for seed in range(1, args.seeds + 1):
            acts = np.random.default_rng(seed).integers(0, 3, n)
            runs[f"{case} random seed {seed}"] = compare(world, acts, shift)
    out = {
        name: {
            "agreement": round(rate, 4),
            "disagreements": kinds,
            "bullet_stats": ws,
            "reference_stats": rs,
        }
        for name, (rate, kinds, ws, rs) in runs.items()
    }
    rates = [v["agreement"] for v in out.values()]
    print(
        json.dumps(
            {
                "decisions": n,
                "min_agreement": min(rates),
                "mean_agreement": round(float(np.mean(rates)), 4),
                "runs": out,
            },
            indent=1,
        )
    )
    world.close()


if __name__ == "__main__":
    main()
