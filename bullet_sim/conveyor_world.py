"""The conveyor task in PyBullet: a UR5 pushes cubes off a belt that a camera watches.

It implements :class:`tasks.base.Task` exactly like the reference
(:class:`tasks.conveyor.ReferenceConveyor`, the executable specification): same
actions, modalities, durations, sensing instants and counters. The block *lattice* (where
cube ``j`` is at time ``t``) comes from the reference's :class:`BeltKinematics`; what the robot
perceives and earns is physical:

* **LookCam**: at the action midpoint the camera renders C_c (TinyRenderer) and blocks are
  detected from the segmentation mask (:mod:`bullet_sim.camera`); ``p_bs`` = a detected
  cube centre lies in C_c.
* **PushArm**: the pan joint sweeps the paddle across the belt at full speed, timed so that
  its face meets a cube that is at C_a's centre at the action midpoint
  (:mod:`bullet_sim.arm`, :mod:`urdf.scene`). A cube is *touched* when
  ``getContactPoints`` reports the paddle pressing on it; ``p_bt`` = a cube was touched; the
  reward is ``-cost + push_reward`` per touched cube that has physically left the belt by the
  end of the action.

Physics: cubes on the belt ride it kinematically (pose and velocity set from the lattice
before every step, so they move at exactly BS x space length); a cube the paddle touches is
released to full dynamics (the belt body's velocity is set, so friction still drags it along).
A cube that reaches the belt's end drops into the bin: it is counted missed and collected.
Pushed cubes are collected once they have left the belt. The simulation steps at a fixed
rate whenever something moves (the arm, a released cube); while the world is quiescent (arm
at rest, all cubes riding the belt) nothing needs integrating and the clock jumps ahead, the
kinematic cubes being placed analytically. See ``docs/bullet.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from bullet_sim.arm import FACE, PusherArm
from bullet_sim.camera import ZoneCamera
from bullet_sim.client import PhysicsClient
from bullet_sim.errors import WorldError
from bullet_sim.sweep import (
    CROSSING_DELAY_NS,
    SweepPlan,
    SweepPlanner,
    lead_correction_ns,
    rest_offset,
    sweep_speed,
)
from bullet_sim.tracker import BeltTracker
from tasks.base import NS_PER_S, StepResult, Task
from tasks.conveyor import (
    ACTIONS,
    BS_MODALITY,
    BT_MODALITY,
    LC,
    MODALITIES,
    PA,
    BeltKinematics,
    ConveyorConfig,
    action_timing,
)
from urdf import ARM, BELT, CUBE, STAND, scene, urdf_path

PHYSICS_HZ = 240
PARK_Z = -2.0  # where collected cubes wait, far below everything
BELT_LINK = 0  # the moving surface of the belt body
#: friction coefficients (PyBullet multiplies them): a rubber belt grips a wooden cube with
#: mu = 1 x 0.6; the paddle (default 0.5) slides along a cube
BELT_FRICTION = 1.0 / 0.6
CUBE_FRICTION = 0.6
GROUP_CUBES, GROUP_BELT, GROUP_STAND, GROUP_PUSHER = 1, 2, 4, 8  # collision filter groups
#: the arm counts as at rest (and is snapped onto its rest pose) within this (0.2 mm at the
#: paddle)
SETTLE_TOL_RAD = 4e-4
RECAPTURE_SPEED_TOL = 2e-3  # m/s: a bumped cube this close to belt speed rides it again


@dataclass
class _Counters:
    blocks_pushed: int = 0
    blocks_missed: int = 0
    looks: int = 0
    pushes: int = 0
    empty_pushes: int = 0


@dataclass
class _FreeCube:
    block: int  # lattice index
    touched_in: int = -1  # push number in which the paddle's face met it
    bumped_in: int = -1  # push number in which it first met the paddle's side instead


class BulletConveyor(Task):
    """The conveyor task in a PyBullet world (DIRECT mode, one client per instance).

    Args:
        cfg: the task parameters (the same object the reference takes).
        seed: seeds the detection noise (the physics itself is deterministic).
        physics_hz: simulation rate while something moves.
        image_size: camera (width, height) in pixels.
        edge_noise_px: standard deviation of the silhouette-edge detection noise, pixels.
        miss_probability: probability that a visible cube is not detected.
        replay_approach: resume a sweep that starts in a quiescent world from its
            pre-integrated approach (see :func:`bullet_sim.sweep.calibrate`); False
            integrates every step.
        paint_belt: paint the (unchanging) belt into camera frames from a reference frame
            instead of rasterizing it (see :meth:`ZoneCamera.paint_static_background`).
        urdf_dir: directory holding the scene's URDFs (default: the ``urdf`` package).
    """

    actions = ACTIONS
    modalities = MODALITIES

    def __init__(self, cfg: ConveyorConfig | None = None, seed: int = 0, *,
                 physics_hz: int = PHYSICS_HZ, image_size: tuple[int, int] = (128, 24),
                 edge_noise_px: float = 0.0, miss_probability: float = 0.0,
                 replay_approach: bool = True, paint_belt: bool = True,
                 urdf_dir: str | None = None) -> None:
        cfg = cfg or ConveyorConfig()
        cfg.validate()  # refuse BS <= 0, IBD <= 0, a camera zone downstream of the arm zone
        if not physics_hz > 0:
            raise WorldError(f"physics_hz must be > 0, got {physics_hz}")
        if edge_noise_px < 0 or not 0 <= miss_probability <= 1:
            raise WorldError("edge_noise_px must be >= 0 and miss_probability in [0, 1]")
        self.initial_config = cfg
        self.config = cfg
        self.seed = seed
        self.edge_noise_px = edge_noise_px
        self.miss_probability = miss_probability
        self.replay_approach = replay_approach
        self._paint_belt = paint_belt
        self.dt_ns = round(NS_PER_S / physics_hz)
        self.physics_hz = physics_hz
        self.client = PhysicsClient(self.dt_ns / NS_PER_S)
        self._urdf_dir = urdf_dir
        self._image_size = image_size
        try:
            self._build()
        except Exception:
            self.client.close()
            raise
        self._snapshot = self.client.save_state()
        self._snapshot_cubes = len(self._cubes)
        self.reset(seed)

    # -- construction -----------------------------------------------------------------
    def _x(self, position: float) -> float:
        """World x of belt position ``position`` (spaces)."""
        return scene.BELT_START_X + position * self.config.space_length_m

    def _build(self) -> None:
        cfg, c = self.config, self.client
        belt_origin = (scene.BELT_START_X, 0.0, scene.BELT_TOP_Z)
        self.belt_body = c.load_urdf(urdf_path(BELT, self._urdf_dir), belt_origin, fixed=True)
        self.stand_body = c.load_urdf(urdf_path(STAND, self._urdf_dir), belt_origin, fixed=True)
        arm_centre = (cfg.arm_zone[0] + cfg.arm_zone[1]) / 2
        push_x = self._x(arm_centre) - scene.PUSH_LEAD_M
        arm_file = str(urdf_path(ARM, self._urdf_dir))
        self.arm = PusherArm(c, arm_file, push_x)
        cam_centre = (cfg.camera_zone[0] + cfg.camera_zone[1]) / 2
        self.camera = ZoneCamera(c, self._x(cam_centre), cfg.space_length_m * 0.9,
                                 *self._image_size)
        self._cube_file = str(urdf_path(CUBE, self._urdf_dir))
        self._cubes: list[int] = []
        n = math.ceil(cfg.belt_length / cfg.inter_block_distance) + 6
        for _ in range(n):
            self._new_cube()
        b = c.bullet
        b.changeDynamics(self.belt_body, BELT_LINK, lateralFriction=BELT_FRICTION)
        # Collision groups, set once before the t = 0 snapshot (PyBullet cannot restore a
        # snapshot across a change of them): in this scene only the paddle can touch
        # anything of the arm, and it must never touch the conveyor, which it clears by 3 mm.
        for link in range(-1, b.getNumJoints(self.arm.body)):
            b.setCollisionFilterGroupMask(self.arm.body, link, 0, 0)
        b.setCollisionFilterGroupMask(self.arm.body, self.arm.pusher_link, GROUP_PUSHER,
                                      GROUP_CUBES)
        b.setCollisionFilterGroupMask(self.belt_body, -1, 0, 0)
        b.setCollisionFilterGroupMask(self.belt_body, BELT_LINK, GROUP_BELT, GROUP_CUBES)
        for link in range(-1, b.getNumJoints(self.stand_body)):
            b.setCollisionFilterGroupMask(self.stand_body, link, GROUP_STAND, GROUP_CUBES)
        self.arm.place_at_rest(1, rest_offset(sweep_speed(cfg.belt_speed)))
        if self._paint_belt:
            self.camera.paint_static_background([(self.belt_body, BELT_LINK)])
            # the arm and the stand never enter the camera's view (the paddle works 3.5
            # spaces downstream): not rasterizing them saves a third of a frame
            self.camera.cull_if_unseen(self.arm.body)
            self.camera.cull_if_unseen(self.stand_body)
        self._planner = SweepPlanner(arm_file, self.arm.push_radius, self.dt_ns)
        self._plan_for(cfg.belt_speed)  # fails early if the arm cannot push in time

    def _new_cube(self) -> int:
        i = len(self._cubes)
        body = self.client.load_urdf(self._cube_file, (-1.0 - 0.1 * i, 0.0, PARK_Z), maximal=True)
        b = self.client.bullet
        b.changeDynamics(body, -1, lateralFriction=CUBE_FRICTION, mass=0.0, linearDamping=0.0,
                         angularDamping=0.0)  # parked: static
        b.setCollisionFilterGroupMask(body, -1, GROUP_CUBES,
                                      GROUP_CUBES | GROUP_BELT | GROUP_STAND | GROUP_PUSHER)
        self._cubes.append(body)
        return body

    # -- Task interface -------------------------------------------------------------
    def reset(self, seed: int | None = None) -> None:
        """Restore the t = 0 snapshot (and the initial config); reseed detection noise."""
        if seed is not None:
            self.seed = seed
        self.config = self.initial_config
        b = self.client.bullet
        while len(self._cubes) > self._snapshot_cubes:  # cubes added after the snapshot
            b.removeBody(self._cubes.pop())
        self.client.restore_state(self._snapshot)
        for body in self._cubes:
            b.changeDynamics(body, -1, mass=0.0)
        self.rng = np.random.default_rng(self.seed)
        self.belt = BeltKinematics(self.config.belt_speed, self.config.inter_block_distance)
        self._set_belt_velocity()
        plan = self._plan_for(self.config.belt_speed)
        self.arm.place_at_rest(1, plan.rest_offset)
        self._t = 0
        self._t_phys = 0
        self._arm_moving = False
        self._pool = list(reversed(self._cubes))  # pop() gives the first cube first
        self._generation = {body: 0 for body in self._cubes}
        self._carried: dict[int, int] = {}  # lattice index -> body
        #: riding cubes that a bump displaced: lattice index -> (offset in spaces, orientation)
        self._offsets: dict[int, tuple[float, tuple[float, ...]]] = {}
        self._sync_until = -math.inf  # belt displacement of the next spawn or arrival
        self._dynamic: set[int] = set()  # riding cubes simulated (near the arm, while it moves)
        self._free: dict[int, _FreeCube] = {}  # body -> state
        self._next_block = 0
        self._resolved: set[int] = set()
        self._push_count = 0
        self._push_hits = 0
        self._sweeping = False  # a push is under way and its outcome not yet decided
        self._touched: set[int] = set()
        self.counters = _Counters()
        self.tracker = BeltTracker()
        self.last_detections: list[tuple[int, float]] = []

    @property
    def sim_time_ns(self) -> int:
        return self._t

    def step(self, action: int, decision_time_s: float = 0.0) -> StepResult:
        cfg = self.config
        timing = action_timing(cfg, self._t, action, decision_time_s)
        start, action_start, end = timing.start, timing.action_start, timing.end
        p_bs = p_bt = 0
        perceived: int | None = None
        sense: int | None = None
        reward = 0.0
        info: dict[str, Any] = {}
        signals: dict[str, float] = {"belt_innovation": 0.0, "belt_updated": 0.0}
        self._advance(action_start)
        if action == LC:
            sense = timing.sense
            perceived = BS_MODALITY
            self._advance(sense)
            p_bs, image = self._look(sense, signals)
            info["image"] = image
            info["camera_intrinsics"] = self.camera.intrinsics
            reward = -cfg.action_cost
            self.counters.looks += 1
        elif action == PA:
            sense = timing.sense
            perceived = BT_MODALITY
            self._push_count += 1
            self._push_hits = 0
            self._touched = set()
            plan = self._plan_for(self.belt.speed)
            belt_v = self.belt.speed * cfg.space_length_m
            crossing = sense + CROSSING_DELAY_NS + lead_correction_ns(
                plan.omega, self.arm.push_radius, belt_v)
            approach = plan.approach[self.arm.side]
            sweep_start = max(action_start, crossing - approach.lead_ns)
            self._advance(sweep_start, exact=True)
            replay = self.replay_approach and not self._active() and self._at_rest(plan)
            self.arm.start_sweep(plan.omega, plan.rest_offset)
            self._arm_moving = self._sweeping = True
            if replay:  # resume the pre-integrated approach (nothing near the paddle yet)
                self.arm.set_joint_state(approach.q, approach.qd)
                self._t_phys = sweep_start + approach.replay_steps * self.dt_ns
            self._advance(end)
            hits = self._push_hits + self._collect_pushed()
            p_bt = int(bool(self._touched))
            reward = -cfg.action_cost + cfg.push_reward * hits
            self.counters.pushes += 1
            if hits == 0:
                self.counters.empty_pushes += 1
        else:
            self._advance(end)
        self._t = end
        self._sync_lattice(end)
        speed, variance = self.tracker.estimate
        signals["belt_speed_estimate"] = speed
        signals["belt_speed_std"] = math.sqrt(variance)
        info.update({
            "belt_speed": self.belt.speed,
            "joint_state": self.arm.joint_state(),
            "belt_estimate": (speed, variance),
            "signals": signals,
        })
        return StepResult(perceptions=(p_bs, p_bt), perceived=perceived, sense_time_ns=sense,
                          reward=reward, start_ns=start, action_start_ns=action_start,
                          end_ns=end, info=info)

    def stats(self) -> dict[str, Any]:
        c = self.counters
        return {"blocks_pushed": c.blocks_pushed, "blocks_missed": c.blocks_missed,
                "looks": c.looks, "pushes": c.pushes, "empty_pushes": c.empty_pushes}

    def set_parameter(self, name: str, value: float) -> None:
        if name != "belt_speed":
            raise KeyError(f"the conveyor can change only belt_speed mid-run, not {name!r}")
        self.config = self.config.with_updates(belt_speed=float(value))
        self._advance(self._t)
        self.belt.set_speed(self._t, float(value))
        self._set_belt_velocity()
        plan = self._plan_for(float(value))
        if abs(plan.rest_offset - self.arm.rest_offset) > 1e-9:
            self.arm.move_rest(plan.rest_offset)  # a real move to the new rest pose
            self._arm_moving = True

    def close(self) -> None:
        self.client.close()

    # -- world evolution --------------------------------------------------------------
    def _set_belt_velocity(self) -> None:
        """Drive the belt surface's prismatic joint at belt speed (re-pinned every step)."""
        self._belt_v = self.belt.speed * self.config.space_length_m
        self.client.bullet.setJointMotorControl2(
            self.belt_body, BELT_LINK, self.client.bullet.VELOCITY_CONTROL,
            targetVelocity=self._belt_v, force=1000.0)
        self._pin_belt()

    def _pin_belt(self) -> None:
        self.client.reset_joint(self.belt_body, BELT_LINK, 0.0, self._belt_v)

    def _active(self) -> bool:
        return self._arm_moving or bool(self._free)

    def _advance(self, t_target: int, exact: bool = False) -> None:
        """Bring the physics to ``t_target`` (within one step, or exactly if ``exact``)."""
        while self._active() and self._t_phys + self.dt_ns <= t_target:
            self._physics_step(self.dt_ns)
        if not self._active():
            self._t_phys = t_target
        elif exact and self._t_phys < t_target:
            self._physics_step(t_target - self._t_phys)

    def _physics_step(self, dt_ns: int) -> None:
        t = self._t_phys
        self._sync_lattice(t)
        self._update_dynamic(t)
        self._pin_carried(t, self._dynamic)
        self._pin_belt()
        if dt_ns == self.dt_ns:
            self.client.step()
        else:
            self.client.step_for(dt_ns / NS_PER_S)
        self._t_phys = t + dt_ns
        if self._sweeping:
            if self._dynamic or self._free:
                self._check_contacts()
            if self._free:
                self._push_hits += self._collect_pushed()
            if self._push_decided():
                # the paddle is past the belt and every cube it met has left: the outcome is
                # known. The arm's braking to rest (deterministic, unobservable by the task,
                # over before any next sweep can start) is not integrated.
                self.arm.place_at_rest(self.arm.side, self.arm.rest_offset, command_hold=False)
                self._arm_moving = self._sweeping = False
                self._dynamic_to_static()
        elif self._arm_moving and self._steps_since_check():
            if self.arm.settled(tol_rad=SETTLE_TOL_RAD, tol_rad_s=10 * SETTLE_TOL_RAD):
                self.arm.place_at_rest(self.arm.side, self.arm.rest_offset, command_hold=False)
                self._arm_moving = False
        if self._free:
            self._check_free()

    def _plan_for(self, belt_speed: float) -> SweepPlan:
        """The sweep plan at ``belt_speed`` (see :class:`bullet_sim.sweep.SweepPlanner`)."""
        return self._planner.plan(belt_speed, self.config.action_durations_ns[PA])

    def _at_rest(self, plan: SweepPlan) -> bool:
        return abs(self.arm.rest_offset - plan.rest_offset) < 1e-12

    def _steps_since_check(self) -> bool:
        return self.client.steps % 2 == 0

    def _push_decided(self) -> bool:
        y = self.arm.pusher_position()[1] * self.arm.side
        if y < (scene.CUBE_SIZE + scene.PUSHER_THICKNESS) / 2 + 0.002:
            return False  # it may still meet a cube riding the centreline
        return not any(f.touched_in == self._push_count for f in self._free.values())

    def _dynamic_to_static(self) -> None:
        for body in self._dynamic:
            self.client.change_dynamics(body, -1, mass=0.0)
        self._dynamic = set()

    def _update_dynamic(self, t_ns: int) -> None:
        """Riding cubes near C_a are simulated while the arm moves; the others are static
        bodies (mass 0) placed by the lattice: nothing can touch them, so nothing to solve."""
        if not self._sweeping and not self._dynamic:
            return
        lo, hi = self.config.arm_zone
        want = set()
        if self._sweeping:
            for j, body in self._carried.items():
                if lo - 1.5 <= self._riding_position(j, t_ns) < hi + 1.0:
                    want.add(body)
        if want != self._dynamic:
            for body in want - self._dynamic:
                self.client.change_dynamics(body, -1, mass=scene.CUBE_MASS)
            for body in self._dynamic - want:
                if body in self._carried.values():
                    self.client.change_dynamics(body, -1, mass=0.0)
            self._dynamic = want

    def _pin_carried(self, t_ns: int, bodies: set[int] | None = None) -> None:
        """Place riding cubes (all, or those in ``bodies``) where the lattice puts them."""
        set_pose, set_velocity = self.client.set_pose, self.client.set_velocity
        position = self.belt.block_position
        v = self.belt.speed * self.config.space_length_m
        z = scene.BELT_TOP_Z + scene.CUBE_SIZE / 2
        x0, space = scene.BELT_START_X, self.config.space_length_m
        offsets = self._offsets
        for j, body in self._carried.items():
            if bodies is None or body in bodies:
                if j in offsets:
                    dx, orn = offsets[j]
                    set_pose(body, (x0 + (position(j, t_ns) + dx) * space, 0.0, z), orn)
                else:
                    set_pose(body, (x0 + position(j, t_ns) * space, 0.0, z), (0.0, 0.0, 0.0, 1.0))
                set_velocity(body, (v, 0.0, 0.0), (0.0, 0.0, 0.0))

    def _riding_position(self, j: int, t_ns: int) -> float:
        offset = self._offsets.get(j)
        return self.belt.block_position(j, t_ns) + (offset[0] if offset else 0.0)

    def _sync_lattice(self, t_ns: int) -> None:
        """Spawn the cubes the lattice says have entered; drop those at the belt's end."""
        cfg, belt = self.config, self.belt
        d = belt.displacement(t_ns)
        if d < self._sync_until:
            return  # no cube enters or reaches the end before the belt has moved that far
        while belt.block_position(self._next_block, t_ns) >= 0.0:
            j = self._next_block
            self._next_block += 1
            if belt.block_position(j, t_ns) >= cfg.belt_length:
                self._resolve(j, pushed=False)  # entered and left while no step looked
                continue
            body = self._pool.pop() if self._pool else self._new_cube()
            self._generation[body] = self._generation.get(body, 0) + 1
            self._carried[j] = body  # static until it comes near the moving arm
        for j in [j for j in self._carried if self._riding_position(j, t_ns) >= cfg.belt_length]:
            body = self._carried.pop(j)
            self._offsets.pop(j, None)
            self._dynamic.discard(body)
            self._park(body)
            self._resolve(j, pushed=False)  # into the bin
        ibd = cfg.inter_block_distance
        ends = [j * ibd + cfg.belt_length - self._offsets.get(j, (0.0,))[0]
                for j in self._carried]
        self._sync_until = min([self._next_block * ibd, *ends])

    def _resolve(self, j: int, pushed: bool) -> None:
        if j in self._resolved:
            return
        self._resolved.add(j)
        if pushed:
            self.counters.blocks_pushed += 1
        else:
            self.counters.blocks_missed += 1

    def _park(self, body: int) -> None:
        c = self.client
        c.change_dynamics(body, -1, mass=0.0)
        i = self._cubes.index(body)
        c.set_pose(body, (-1.0 - 0.1 * i, 0.0, PARK_Z), (0, 0, 0, 1))
        c.set_velocity(body, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        self._pool.append(body)

    def _check_contacts(self) -> None:
        """Release every cube the paddle pressed on in the last step to full dynamics."""
        for j, body in list(self._carried.items()):
            if body in self._dynamic:
                contact = self.arm.contact(body)
                if contact:
                    del self._carried[j]
                    self._offsets.pop(j, None)
                    self._sync_until = -math.inf
                    self._dynamic.discard(body)
                    if contact == FACE:
                        self._free[body] = _FreeCube(j, touched_in=self._push_count)
                        self._touched.add(body)
                    else:  # it ran into the paddle's side: bumped, and not pushed this time
                        self._free[body] = _FreeCube(j, bumped_in=self._push_count)
        for body, cube in self._free.items():
            if (body not in self._touched and cube.bumped_in != self._push_count
                    and self.arm.contact(body) == FACE):
                cube.touched_in = self._push_count
                self._touched.add(body)

    def _off_belt(self, body: int) -> bool:
        (x, y, z), _ = self.client.get_pose(body)
        beyond_end = x >= self._x(self.config.belt_length)
        beside = abs(y) > (scene.BELT_WIDTH + scene.CUBE_SIZE) / 2
        return beyond_end or beside or z < scene.BELT_TOP_Z - scene.CUBE_SIZE / 2

    def _collect_pushed(self) -> int:
        """Cubes touched in this push that have left the belt: pushed, rewarded, collected."""
        hits = 0
        for body in [b for b, f in self._free.items() if f.touched_in == self._push_count]:
            if self._off_belt(body):
                self._resolve(self._free.pop(body).block, pushed=True)
                self._park(body)
                hits += 1
        return hits

    def _check_free(self) -> None:
        """Free cubes that left the belt without earning a reward are collected as missed."""
        for body in [b for b, f in self._free.items() if f.touched_in != self._push_count
                     or not self._sweeping]:
            if self._off_belt(body):
                self._resolve(self._free.pop(body).block, pushed=False)
                self._park(body)
            elif self._riding_again(body):
                self._recapture(body)

    def _riding_again(self, body: int) -> bool:
        """A bumped cube that sits upright on the centre of the belt at belt speed rides it."""
        c = self.client
        (x, y, z), orn = c.get_pose(body)
        (vx, vy, vz), w = c.get_velocity(body)
        v = self.belt.speed * self.config.space_length_m
        rest_z = scene.BELT_TOP_Z + scene.CUBE_SIZE / 2
        return (abs(vx - v) < RECAPTURE_SPEED_TOL and abs(vy) < RECAPTURE_SPEED_TOL
                and abs(vz) < RECAPTURE_SPEED_TOL and max(map(abs, w)) < 0.05
                and abs(z - rest_z) < 5e-4 and abs(y) < 1e-3)

    def _recapture(self, body: int) -> None:
        """Carry the cube kinematically again, from where it is (offset from its lattice
        place) and as it is oriented."""
        cube = self._free.pop(body)
        (x, _, _), orn = self.client.get_pose(body)
        lattice = self.belt.block_position(cube.block, self._t_phys)
        self._offsets[cube.block] = ((x - scene.BELT_START_X) / self.config.space_length_m
                                     - lattice, tuple(orn))
        self._carried[cube.block] = body
        self._sync_until = -math.inf
        self.client.change_dynamics(body, -1, mass=0.0)

    # -- perception ---------------------------------------------------------------------
    def _look(self, sense_ns: int, signals: dict[str, float]) -> tuple[int, np.ndarray]:
        self._sync_lattice(sense_ns)
        self._pin_carried(sense_ns)
        rgb, seg = self.camera.capture()
        detections = self.camera.detect(seg, self._cubes, self.rng, self.edge_noise_px,
                                        self.miss_probability)
        space = self.config.space_length_m
        positions = [((d.body, self._generation[d.body]), (d.x - scene.BELT_START_X) / space)
                     for d in detections]
        self.last_detections = [(body, x) for (body, _), x in positions]
        lo, hi = self.config.camera_zone
        seen = int(any(lo <= x < hi for _, x in positions))
        innovation = self.tracker.observe(sense_ns / NS_PER_S, positions)
        if innovation is not None:
            signals["belt_innovation"] = innovation
            signals["belt_updated"] = 1.0
        return seen, rgb
