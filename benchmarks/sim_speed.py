"""Speed of the PyBullet conveyor world, printed as JSON (one core, ratios in one run).

1. Train the habitual expert (MF, the paper's parameters) on the reference backend.
2. Run the trained layer (still learning) on the PyBullet backend, camera included, and time
   it with the process clock: the real-time factor (sim seconds per CPU second) of the task
   alone and of the whole loop (decision layer included).
3. In the same process, time bare ``stepSimulation`` calls of the same scene (arm holding,
   cubes on the belt) and the camera's frames.

4. Before/after the physics fixes (``bullet_sim.world.Fidelity``), side by side in
   the same process, the same trained layer (copied) for each: the world before them
   (``Fidelity.legacy()``), each fix alone on top of it, and all of them (the default), with
   the real-time factor of the task and its price (RTF before / RTF with the fix).
5. Where the task's time goes (``split``, the same world and layer in the same process):
   ``stepSimulation`` alone (this thread's CPU clock around each call, ~1 µs to read, counted
   in the rest; a wall clock would count other processes' time slices on a loaded host)
   against everything else the task does per physics step (placing riding cubes, the
   trajectory command, joint-state and contact queries, bookkeeping), and the task with its
   driver-rate joint sampling off (what ``--record decisions`` runs: the samples are not
   recorded, so not taken).
6. ``--baseline TREE``: the task's real-time factor of this tree and of another source tree
   (e.g. a ``git worktree`` of main before a change), each in a fresh process with its tree
   first on ``PYTHONPATH``, alternating ``--repeats`` times so that both see the same machine
   load; the medians, their ratio, and the load average and steal time (``/proc/stat``) over
   each measurement. Equal ``physics_steps`` and rewards show the two ran the same world.

Every figure is process CPU time; the load average and the steal over the whole run are
printed with it (the host is shared: absolute speeds are only comparable side by side).

    .venv/bin/python benchmarks/sim_speed.py [--train 5000] [--decisions 2500] [--no-fixes]
        [--baseline TREE [--repeats 3]]
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

from physics_clock import time_steps

from decision.layer import DecisionLayer
from tasks.conveyor import ConveyorConfig, ReferenceConveyor
from tasks.perception import MemoryStates


def drive(layer, task, n):
    """Run ``n`` decisions; return (task CPU seconds, loop CPU seconds, rewards)."""
    perception = MemoryStates(task.modalities)
    state = perception.reset(task.sim_time_ns)
    task_s = 0.0
    total = 0.0
    t_loop = time.process_time()
    for _ in range(n):
        decision = layer.decide(state)
        t0 = time.process_time()
        result = task.step(int(decision.action), decision.latency_s)
        task_s += time.process_time() - t0
        nxt = perception.observe(result)
        layer.learn(state, int(decision.action), result.reward, nxt, False, decision)
        state = nxt
        total += result.reward
    return task_s, time.process_time() - t_loop, total


def cpu_jiffies() -> tuple[int, int]:
    """(steal, total) jiffies of all CPUs, from the first line of /proc/stat."""
    fields = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    return fields[7], sum(fields[:8])


def steal_pct(before: tuple[int, int], after: tuple[int, int]) -> float:
    """Share of all CPU time the hypervisor gave to others between two readings, %."""
    total = after[1] - before[1]
    return round(100.0 * (after[0] - before[0]) / total, 2) if total else 0.0


def time_split(layer, decisions: int) -> dict:
    """Physics against the rest of the task, and the task without joint sampling (item 5)."""
    from bullet_sim.conveyor_world import BulletConveyor

    world = BulletConveyor(ConveyorConfig(), seed=0)
    client = world.client
    physics = time_steps(client)
    steps0 = client.steps
    task_s, _, _ = drive(copy.deepcopy(layer), world, decisions)
    steps = client.steps - steps0
    out = {
        "physics_us_per_step": round(physics[0] / steps * 1e6, 2),
        "rest_us_per_step": round((task_s - physics[0]) / steps * 1e6, 2),
        "physics_share_of_task": round(physics[0] / task_s, 3),
    }
    world.close()
    world = BulletConveyor(ConveyorConfig(), seed=0)
    world.record_per_step(False)
    task_s, _, _ = drive(copy.deepcopy(layer), world, decisions)
    out["rtf_task_without_joint_sampling"] = round(world.sim_time_ns / 1e9 / task_s, 1)
    world.close()
    return out


def task_only(train: int, decisions: int) -> dict:
    """The task's real-time factor of the default world, trained MF (mode ``--task-only``)."""
    from bullet_sim.conveyor_world import BulletConveyor

    layer = DecisionLayer.build("mf", 3, seed=0)
    drive(layer, ReferenceConveyor(ConveyorConfig()), train)
    world = BulletConveyor(ConveyorConfig(), seed=0)
    steps0 = world.client.steps
    task_s, _, reward = drive(layer, world, decisions)
    out = {
        "rtf_task": round(world.sim_time_ns / 1e9 / task_s, 1),
        "task_cpu_s": round(task_s, 3),
        "physics_steps": world.client.steps - steps0,
        "reward_per_decision": round(reward / decisions, 4),
        "task_cpu_per_physics_step_us": round(task_s / (world.client.steps - steps0) * 1e6, 2),
    }
    world.close()
    return out


def side_by_side(baseline: str, train: int, decisions: int, repeats: int) -> dict:
    """This tree against ``baseline``, alternating fresh processes (see the module doc)."""
    trees = {"this": str(Path(__file__).resolve().parents[1]), "baseline": baseline}
    runs: dict[str, list[dict]] = {name: [] for name in trees}
    for _ in range(repeats):
        for name, tree in trees.items():
            env = dict(os.environ, PYTHONPATH=tree)
            cmd = [sys.executable, __file__, "--task-only", "--train", str(train)]
            cmd += ["--decisions", str(decisions)]
            j0, load0 = cpu_jiffies(), os.getloadavg()[0]
            proc = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
            if proc.returncode:
                raise SystemExit(f"{name} ({tree}) failed: {proc.stderr.strip()[-400:]}")
            run = json.loads(proc.stdout)
            run["steal_pct"] = steal_pct(j0, cpu_jiffies())
            run["load_average_1min"] = [round(load0, 2), round(os.getloadavg()[0], 2)]
            runs[name].append(run)
    median = {n: statistics.median(r["rtf_task"] for r in rs) for n, rs in runs.items()}
    return {
        "trees": trees,
        "runs": runs,
        "median_rtf_task": median,
        "speedup_this_over_baseline": round(median["this"] / median["baseline"], 3),
        "same_world": all(
            a["physics_steps"] == b["physics_steps"]
            and a["reward_per_decision"] == b["reward_per_decision"]
            for a, b in zip(runs["this"], runs["baseline"], strict=True)
        ),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--train", type=int, default=5000, help="MF training decisions (reference)")
    ap.add_argument("--decisions", type=int, default=2500, help="timed decisions (bullet)")
    ap.add_argument("--bare-steps", type=int, default=3000)
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--no-fixes", action="store_true", help="skip the before/after table")
    ap.add_argument("--baseline", metavar="TREE", help="another source tree, side by side")
    ap.add_argument("--repeats", type=int, default=3, help="alternations with --baseline")
    ap.add_argument("--task-only", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.task_only:
        print(json.dumps(task_only(args.train, args.decisions)))
        return
    jiffies0, load0 = cpu_jiffies(), os.getloadavg()[0]

    from bullet_sim.conveyor_world import BulletConveyor
    from bullet_sim.world import Fidelity

    layer = DecisionLayer.build("mf", 3, seed=0)
    _, _, train_reward = drive(layer, ReferenceConveyor(ConveyorConfig()), args.train)
    fixes = {}
    if not args.no_fixes:
        legacy = Fidelity.legacy()
        configs = {"before (legacy)": legacy}
        for f in dataclasses.fields(Fidelity):
            value = getattr(Fidelity(), f.name)
            configs[f"+ {f.name}"] = dataclasses.replace(legacy, **{f.name: value})
        configs["after (all fixes)"] = Fidelity()
        for name, fid in configs.items():
            w = BulletConveyor(ConveyorConfig(), seed=0, fidelity=fid)
            steps0 = w.client.steps
            t_s, _, rew = drive(copy.deepcopy(layer), w, args.decisions)
            fixes[name] = {
                "rtf_task": round(w.sim_time_ns / 1e9 / t_s, 1),
                "physics_steps": w.client.steps - steps0,
                "reward_per_decision": round(rew / args.decisions, 4),
            }
            w.close()
        base = fixes["before (legacy)"]["rtf_task"]
        for v in fixes.values():
            v["price_x"] = round(base / v["rtf_task"], 3)
    split = time_split(layer, args.decisions)
    world = BulletConveyor(ConveyorConfig(), seed=0)
    camera_s = [0.0]
    capture = world.camera.capture

    def timed_capture():
        t = time.process_time()
        out = capture()
        camera_s[0] += time.process_time() - t
        return out

    world.camera.capture = timed_capture  # type: ignore[method-assign]
    steps_before = world.client.steps
    frames_before = world.camera.frames
    task_s, loop_s, reward = drive(layer, world, args.decisions)
    sim_s = world.sim_time_ns / 1e9
    steps = world.client.steps - steps_before
    looks = world.camera.frames - frames_before
    stats = world.stats()

    world.camera.capture = capture  # type: ignore[method-assign]
    # bare stepping of the same scene: arm holding its pose, the cubes where they are
    world.client.step()
    t0 = time.process_time()
    for _ in range(args.bare_steps):
        world.client.step()
    bare_s = time.process_time() - t0
    step_s = bare_s / args.bare_steps
    bare_rtf = world.client.time_step_s / step_s

    t0 = time.process_time()
    for _ in range(args.frames):
        world.camera.capture()
    frame_ms = (time.process_time() - t0) / args.frames * 1e3

    task_rtf = sim_s / task_s
    side = (
        side_by_side(str(Path(args.baseline).resolve()), args.train, args.decisions, args.repeats)
        if args.baseline
        else None
    )
    print(
        json.dumps(
            {
                "machine": (
                    f"{platform.processor() or platform.machine()}, {platform.python_version()}"
                ),
                "physics_hz": world.physics_hz,
                "image_px": [world.camera.width, world.camera.height],
                "train_decisions_reference": args.train,
                "train_reward_per_decision": round(train_reward / args.train, 4),
                "decisions": args.decisions,
                "reward_per_decision": round(reward / args.decisions, 4),
                "sim_s": round(sim_s, 3),
                "task_cpu_s": round(task_s, 3),
                "loop_cpu_s": round(loop_s, 3),
                "rtf_task": round(task_rtf, 1),
                "rtf_loop": round(sim_s / loop_s, 1),
                "physics_steps": steps,
                "physics_steps_per_sim_s": round(steps / sim_s, 1),
                "camera_frames": looks,
                "pushes": stats["pushes"],
                "bare_step_us": round(step_s * 1e6, 2),
                "rtf_bare_stepping": round(bare_rtf, 1),
                "task_overhead_vs_bare": round(bare_rtf / task_rtf, 3),
                "camera_ms_per_frame": round(frame_ms, 3),
                "camera_ms_per_frame_in_task": round(camera_s[0] / max(looks, 1) * 1e3, 3),
                "camera_share_of_task": round(camera_s[0] / task_s, 3),
                "load_average_1min": [round(load0, 2), round(os.getloadavg()[0], 2)],
                "steal_pct": steal_pct(jiffies0, cpu_jiffies()),
                "cpus": os.cpu_count(),
                "task_cpu_per_physics_step_us": round(task_s / max(steps, 1) * 1e6, 2),
                "split": split,
                "fixes": fixes,
                "side_by_side": side,
            },
            indent=2,
        )
    )
    world.close()


if __name__ == "__main__":
    main()
