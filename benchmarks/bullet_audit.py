"""The PyBullet world audited step by step, printed as JSON.

Random actions (seeded) through the speed shift at two inter-block distances; every physics
step is inspected in-process: contacts of the arm with bodies the cube ledger does not
simulate ("ghost" contacts), the fastest joint, the paddle's contact forces, and at the end
whether every cube counted pushed was paid. The numbers quoted for the physics issue::

    .venv/bin/python benchmarks/bullet_audit.py [--decisions 500] [--seed 1]
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from bullet_sim.conveyor_world import BulletConveyor
from tasks.conveyor import PA, ConveyorConfig


def audit(inter_block_distance: float, decisions: int, seed: int) -> dict[str, float]:
    """One audited run (shift at the middle)."""
    world = BulletConveyor(ConveyorConfig(inter_block_distance=inter_block_distance), seed=0)
    client, bullet = world.client, world.client.bullet
    seen = {"ghost": 0, "max_qd": 0.0}
    forces: list[float] = []
    step, step_for = client.step, client.step_for

    def inspect() -> None:
        cubes = world.cubes
        simulated = set(cubes.dynamic) | set(cubes.free) | set(cubes.falling)
        for p in bullet.getContactPoints(bodyA=world.arm.body):
            seen["ghost"] += p[2] not in simulated
            if p[9] > 0:
                forces.append(p[9])
        states = client.joint_states(world.arm.body, world.arm.joints)
        seen["max_qd"] = max(seen["max_qd"], *(abs(s[1]) for s in states))

    def one_step() -> None:
        step()
        inspect()

    def short_step(seconds: float) -> None:
        step_for(seconds)
        inspect()

    client.step, client.step_for = one_step, short_step  # type: ignore[method-assign]
    paid = 0
    try:
        for i, action in enumerate(np.random.default_rng(seed).integers(0, 3, decisions)):
            if i == decisions // 2:
                world.set_parameter("belt_speed", world.config.shift_speed)
            result = world.step(int(action))
            if action == PA:
                paid += round(result.reward + world.config.action_cost)
        stats = world.stats()
    finally:
        world.close()
    f = np.array(forces or [0.0])
    return {
        "ghost_contacts": seen["ghost"],
        "max_joint_speed_rad_s": round(seen["max_qd"], 4),
        "contact_force_median_N": round(float(np.median(f)), 3),
        "contact_force_max_N": round(float(f.max()), 2),
        "pushes": stats["pushes"],
        "blocks_pushed": stats["blocks_pushed"],
        "blocks_paid": paid,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--decisions", type=int, default=500)
    ap.add_argument("--seed", type=int, default=1, help="seed of the random actions")
    args = ap.parse_args()
    out = {f"IBD {ibd}": audit(ibd, args.decisions, args.seed) for ibd in (2.0, 4.0)}
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
