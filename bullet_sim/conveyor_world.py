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

This module is the :class:`tasks.base.Task` wrapper only: it builds the world, keeps the
clock and runs the actions. When a sweep starts and how fast is :mod:`bullet_sim.sweep`;
which body is which block and what became of it is :mod:`bullet_sim.cubes`.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from bullet_sim.arm import SETTLE_TOL_RAD, SETTLE_TOL_RAD_S, PusherArm
from bullet_sim.camera import ZoneCamera
from bullet_sim.client import PhysicsClient
from bullet_sim.cubes import (
    GROUP_BELT,
    GROUP_CUBES,
    GROUP_PUSHER,
    GROUP_STAND,
    CubeLedger,
    FreeCube,
)
from bullet_sim.errors import WorldError
from bullet_sim.sweep import (
    DECIDED_CLEARANCE,
    SweepPlan,
    SweepPlanner,
    crossing_delay_ns,
    lead_correction_ns,
    rest_offset,
    step_length,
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
    TimingJitter,
    action_timing,
    changed_config,
)
from urdf import ARM, BELT, CUBE, STAND, TABLE, scene, urdf_path
from urdf.ur5 import JOINT_NAMES, VELOCITY_LIMIT

PHYSICS_HZ = 240
BELT_LINK = 0  # the moving surface of the belt body
#: friction coefficients (PyBullet multiplies them): a rubber belt grips a wooden cube with
#: mu = 1 x 0.6; the paddle (default 0.5) slides along a cube
BELT_FRICTION = 1.0 / 0.6  # with CUBE_FRICTION (bullet_sim.cubes)
#: a step lands when the paddle's face is this deep inside the cubes' strip (at most; at
#: least a third of it): :meth:`BulletConveyor._contact_event`
LANDING_DEPTH_M = 3e-4
MIN_STEP_NS = 1000  # the shortest landing step
#: a free sweep brakes along its one-time integration if its state when its push is decided
#: is within this of the integration's (rad; 10x in rad/s). Bit for bit they differ by up to
#: 1.5e-4 rad: PyBullet solves the arm in one batch with the belt's and cubes' contacts, so
#: their presence perturbs the arm's last digits (``tests/test_bullet_physics.py`` compares
#: replayed and integrated braking)
BRAKE_MATCH_RAD = 2e-4
#: sub-steps at the edge of the paddle (:meth:`BulletConveyor._edge_contact`)
CONTACT_HZ = 3840
EDGE_BAND_M = 0.003
#: identities of detected cubes (:meth:`BulletConveyor._label`): the fastest belt the
#: tracker follows (spaces/s) and the detection error tolerated (spaces)
MAX_BELT_SPEED = 20.0
LABEL_TOLERANCE = 0.05
MAX_LANDINGS = 10  # landing steps per sweep, at most
#: spare distance added to the bodies' bounding radii (:meth:`BulletConveyor._reach_margin`)
REACH_SPARE_M = 0.01


#: the name tests/test_bullet_world.py imports the free-cube state by
_FreeCube = FreeCube
#: joint-state sampling rate: the UR CB-series driver's 125 Hz (the e-series publishes 500)
JOINT_STATE_HZ = 125.0

#: a joint-state sample: (stamp ns, names, position, velocity, effort)
JointSample = tuple[int, tuple[str, ...], tuple[float, ...], tuple[float, ...], tuple[float, ...]]


@dataclass(frozen=True)
class Fidelity:
    """Which of the physics fixes are on (all by default; ``Fidelity.legacy()`` is the world
    before them, kept so that ``benchmarks/sim_speed.py`` can price each fix in one run).

    Attributes:
        pin_riding: every riding cube is placed at its lattice place before every physics
            step (not only those near the arm): no cube lingers, static and invisible to the
            ledger, where it was last placed ("ghost" cubes the paddle struck).
        velocity_limit: the solver clamps every arm joint to its velocity limit (pi rad/s).
        contact_landing: the physics lands a (shorter) step on the instant the paddle's face
            reaches the cubes' strip (:meth:`BulletConveyor._contact_event`), so the contact
            is found with the boxes where they are at that instant, at any time step; the
            crossing then needs no delay. Off: the contact is found at the start of the step
            in which the face arrives (up to one step early, its geometry one step of belt
            travel off), and the crossing is delayed by ``CROSSING_DELAY_NS`` (measured at
            240 Hz; the window drifts at other rates).
        one_push_rule: a cube is pushed (counted and paid) only if the paddle's face met it in
            a PushArm and it left the belt over a side before that PushArm ended; every other
            way off the belt is a miss (see :class:`bullet_sim.cubes.CubeLedger`).
        planned_sweep: a sweep follows a planned trapezoidal profile (acceleration limit
            ``bullet_sim.arm.SWEEP_ACCEL``) and its braking to rest is integrated, instead of
            a step command to the goal (which overshoots and rings) whose braking is skipped
            by placing the arm at its rest pose (a velocity jump of pi rad/s).
        joint_state_hz: joint-state samples per sim second in ``info["joint_states"]`` (0:
            none, only ``info["joint_state"]`` at the step's end).
    """

    pin_riding: bool = True
    velocity_limit: bool = True
    contact_landing: bool = True
    one_push_rule: bool = True
    planned_sweep: bool = True
    joint_state_hz: float = JOINT_STATE_HZ

    @classmethod
    def legacy(cls) -> Fidelity:
        """The world before the fixes (for comparisons only)."""
        return cls(False, False, False, False, False, 0.0)


@dataclass
class _Counters:
    """The action counts of a run (the block counts are the ledger's)."""

    looks: int = 0
    pushes: int = 0
    empty_pushes: int = 0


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
        fidelity: which physics fixes are on (default: all; see :class:`Fidelity`).
        gui: show the world in PyBullet's window (needs a display; the physics is the same).
    """

    actions = ACTIONS
    modalities = MODALITIES

    def __init__(
        self,
        cfg: ConveyorConfig | None = None,
        seed: int = 0,
        *,
        physics_hz: int = PHYSICS_HZ,
        contact_hz: int = CONTACT_HZ,
        image_size: tuple[int, int] = (128, 24),
        edge_noise_px: float = 0.0,
        miss_probability: float = 0.0,
        replay_approach: bool = True,
        paint_belt: bool = True,
        urdf_dir: str | None = None,
        fidelity: Fidelity | None = None,
        gui: bool = False,
    ) -> None:
        cfg = cfg or ConveyorConfig()
        self.gui = gui
        self.fidelity = fidelity = fidelity or Fidelity()
        if not fidelity.joint_state_hz >= 0:
            raise WorldError(f"joint_state_hz must be >= 0, got {fidelity.joint_state_hz}")
        self._js_period_ns = (
            round(NS_PER_S / fidelity.joint_state_hz) if fidelity.joint_state_hz > 0 else 0
        )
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
        self.contact_hz = contact_hz
        self._contact_dt_ns = round(NS_PER_S / contact_hz)
        self.physics_hz = physics_hz
        self._urdf_dir = urdf_dir
        self._image_size = image_size
        self._new_client()
        self.reset(seed)

    def record_per_step(self, enabled: bool) -> None:
        """Sample the joints at the driver's rate only when the samples are recorded: the
        sampling only reads the joints, so the physics is the same either way."""
        hz = self.fidelity.joint_state_hz if enabled else 0.0
        self._js_period_ns = round(NS_PER_S / hz) if hz > 0 else 0

    def _new_client(self) -> None:
        """Build the world in a new client (it is pristine until the next step)."""
        self.client = PhysicsClient(self.dt_ns / NS_PER_S, gui=self.gui)
        try:
            self._build()
        except Exception:
            self.client.close()
            raise
        self._pristine = True

    # -- construction -----------------------------------------------------------------
    def _x(self, position: float) -> float:
        """World x of belt position ``position`` (spaces)."""
        return scene.BELT_START_X + position * self.config.space_length_m

    def _build(self) -> None:
        cfg, c = self.config, self.client
        belt_origin = (scene.BELT_START_X, 0.0, scene.BELT_TOP_Z)
        self.belt_body = c.load_urdf(urdf_path(BELT, self._urdf_dir), belt_origin, fixed=True)
        self.stand_body = c.load_urdf(urdf_path(STAND, self._urdf_dir), belt_origin, fixed=True)
        self.table_body = c.load_urdf(urdf_path(TABLE, self._urdf_dir), fixed=True)
        arm_centre = (cfg.arm_zone[0] + cfg.arm_zone[1]) / 2
        # with the contact landing the paddle crosses C_a's centre and its face meets the cubes
        # at the PushArm's midpoint; before it, it crossed PUSH_LEAD_M upstream of it
        push_x = self._x(arm_centre) - (0.0 if self.fidelity.contact_landing else scene.PUSH_LEAD_M)
        arm_file = str(urdf_path(ARM, self._urdf_dir))
        self.arm = PusherArm(
            c, arm_file, push_x, enforce_velocity_limit=self.fidelity.velocity_limit
        )
        cam_centre = (cfg.camera_zone[0] + cfg.camera_zone[1]) / 2
        self.camera = ZoneCamera(
            c, self._x(cam_centre), cfg.space_length_m * 0.9, *self._image_size
        )
        self.cubes = CubeLedger(
            c, str(urdf_path(CUBE, self._urdf_dir)), self.fidelity.one_push_rule
        )
        n = math.ceil(cfg.belt_length / cfg.inter_block_distance) + 6
        for _ in range(n):
            self.cubes.new_body()
        b = c.bullet
        b.changeDynamics(self.belt_body, BELT_LINK, lateralFriction=BELT_FRICTION)
        # Collision groups, set once before the t = 0 snapshot (PyBullet cannot restore a
        # snapshot across a change of them): in this scene only the paddle can touch
        # anything of the arm, and it must never touch the conveyor, which it clears by 3 mm.
        for link in range(-1, b.getNumJoints(self.arm.body)):
            b.setCollisionFilterGroupMask(self.arm.body, link, 0, 0)
        b.setCollisionFilterGroupMask(
            self.arm.body, self.arm.pusher_link, GROUP_PUSHER, GROUP_CUBES
        )
        b.setCollisionFilterGroupMask(self.belt_body, -1, 0, 0)
        b.setCollisionFilterGroupMask(self.belt_body, BELT_LINK, GROUP_BELT, GROUP_CUBES)
        for link in range(-1, b.getNumJoints(self.stand_body)):
            b.setCollisionFilterGroupMask(self.stand_body, link, GROUP_STAND, GROUP_CUBES)
        b.setCollisionFilterGroupMask(self.table_body, -1, GROUP_STAND, GROUP_CUBES)
        self.cubes.table = self.table_body
        self.arm.place_at_rest(
            1, rest_offset(sweep_speed(cfg.belt_speed), self.fidelity.planned_sweep)
        )
        if self._paint_belt:
            # the arm and the stand never enter the camera's view (the paddle works 3.5
            # spaces downstream), the table lies under the belt: not rasterizing them saves a
            # third of a frame (checked before the belt is painted instead of drawn)
            self.camera.cull_if_unseen(self.table_body)
            self.camera.paint_static_background([(self.belt_body, BELT_LINK)])
            self.camera.cull_if_unseen(self.arm.body)
            self.camera.cull_if_unseen(self.stand_body)
        self._reach_margin = self._bounding_margin()
        self._planner = SweepPlanner(
            arm_file,
            self.arm.push_radius,
            self.dt_ns,
            self.fidelity.velocity_limit,
            self.fidelity.planned_sweep,
        )
        self._plan_for(cfg.belt_speed)  # fails early if the arm cannot push in time

    def _bounding_margin(self) -> float:
        """The paddle's and a cube's bounding radii about the points the world reads for them
        (the paddle link's centre of mass, the cube's base position) plus ``REACH_SPARE_M``:
        a cube farther than this plus a step's reach from the paddle along the belt has no
        point within that reach, so :meth:`_contact_event` need not ask (inf if the paddle's
        shape is not a box: then it asks about every cube)."""
        b = self.client.bullet
        shapes = b.getCollisionShapeData(self.arm.body, self.arm.pusher_link)
        if len(shapes) != 1 or shapes[0][2] != b.GEOM_BOX:
            return math.inf
        _, _, _, dims, _, frame_pos, _ = shapes[0]
        com = b.getDynamicsInfo(self.arm.body, self.arm.pusher_link)[3]
        r_paddle = math.hypot(*dims) / 2 + math.hypot(*frame_pos) + math.hypot(*com)
        cube = self.cubes.bodies[0]
        base, orn = b.getBasePositionAndOrientation(cube)
        if tuple(orn) != (0.0, 0.0, 0.0, 1.0):
            return math.inf
        lo, hi = b.getAABB(cube)
        r_cube = max(
            math.dist(base, (x, y, z))
            for x in (lo[0], hi[0])
            for y in (lo[1], hi[1])
            for z in (lo[2], hi[2])
        )
        return r_paddle + r_cube + REACH_SPARE_M

    # -- Task interface -------------------------------------------------------------
    def reset(self, seed: int | None = None) -> None:
        """Start again from t = 0 with the initial config; reseed detection noise.

        The world is rebuilt in a new client (20 ms) unless it has not moved since it was
        built. (It was restored from a ``saveState`` snapshot: PyBullet does not restore all
        of its solver's state, and after a run a replayed approach diverged from the same
        replay in a fresh world, so the same seed did not give the same run.)
        """
        if seed is not None:
            self.seed = seed
        self.config = self.initial_config
        if not self._pristine:
            self.client.close()
            self._new_client()

        self.rng = np.random.default_rng(self.seed)
        self._jitter = TimingJitter(self.config, self.seed)  # the reference's very draws
        self.belt = BeltKinematics(self.config.belt_speed, self.config.inter_block_distance)
        self._set_belt_velocity()
        plan = self._plan_for(self.config.belt_speed)
        self.arm.place_at_rest(1, plan.rest_offset)
        self._t = 0
        self._t_phys = 0
        self._arm_moving = False
        self.cubes.reset(self.config, self.belt)
        self._push_hits = 0
        self._sweeping = False  # a push is under way and its outcome not yet decided
        self._landed = True  # this sweep's step has landed on the face's arrival at the cubes
        self.counters = _Counters()
        self.tracker = BeltTracker()
        self.last_detections: list[tuple[int, float]] = []  # (label, belt position)
        self._last_frame: tuple[int, list[tuple[int, float]]] = (0, [])
        self._next_label = 0
        self._run_steps = 0
        self._paddle_on = True
        self._sweep: tuple[int, Any] | None = None  # (start, approach) of a free sweep
        self._brake: tuple[int, Any] | None = None  # a braking replay under way
        self._js_next = 0  # the next joint-state sample's stamp
        self._js_samples: list[JointSample] = []

    @property
    def sim_time_ns(self) -> int:
        return self._t

    def step(self, action: int, decision_time_s: float = 0.0) -> StepResult:
        self._pristine = False
        cfg = self.config
        timing = action_timing(cfg, self._t, action, decision_time_s, self._jitter)
        start, action_start, end = timing.start, timing.action_start, timing.end
        p_bs = p_bt = 0
        perceived: int | None = None
        sense: int | None = None
        reward = 0.0
        info: dict[str, Any] = {}
        signals: dict[str, float] = {"belt_innovation": 0.0, "belt_updated": 0.0}
        self._js_samples = []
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
            self.cubes.start_push()
            self._materialize()
            self._paddle_collides(True)
            self._push_hits = 0
            plan = self._plan_for(self.belt.speed)
            belt_v = self.belt.speed * cfg.space_length_m
            approach = plan.approach[self.arm.side]
            if self.fidelity.contact_landing:
                # the face reaches the cubes' strip (measured in the approach's integration)
                # when a block at C_a's centre at the midpoint is in front of the paddle
                x_mid = self._x((cfg.arm_zone[0] + cfg.arm_zone[1]) / 2)
                arrival = sense + round((approach.arrival_x - x_mid) / belt_v * NS_PER_S)
                sweep_start = max(action_start, arrival - approach.arrival_ns)
            else:
                crossing = (
                    sense
                    + crossing_delay_ns(False)
                    + lead_correction_ns(plan.omega, self.arm.push_radius, belt_v)
                )
                sweep_start = max(action_start, crossing - approach.lead_ns)
            self._advance(sweep_start, exact=True)
            replay = self.replay_approach and not self._active() and self._at_rest(plan)
            self._sweep = (sweep_start, approach) if replay else None  # a free sweep so far
            self.arm.start_sweep(
                plan.omega, plan.rest_offset, sweep_start if self.fidelity.planned_sweep else None
            )
            self._arm_moving = self._sweeping = True
            self._landed = not self.fidelity.contact_landing
            self._landings = 0
            if replay:  # resume the pre-integrated approach (nothing near the paddle yet)
                self._sample_replay(sweep_start, approach.states)
                self.arm.set_joint_state(approach.q, approach.qd)
                self._t_phys = sweep_start + approach.replay_steps * self.dt_ns
            self._advance(end)
            hits = self._push_hits + self.cubes.collect_pushed()
            if self.fidelity.one_push_rule:
                self.cubes.close_push()  # a touched cube still on the belt is not pushed
            p_bt = int(bool(self.cubes.touched))
            reward = -cfg.action_cost - cfg.push_surcharge + cfg.push_reward * hits
            self.counters.pushes += 1
            if hits == 0:
                self.counters.empty_pushes += 1
        else:
            self._advance(end)
        self._t = end
        self._sample_joints(end)
        self.cubes.sync(end)
        speed, variance = self.tracker.estimate
        signals["belt_speed_estimate"] = speed
        signals["belt_speed_std"] = math.sqrt(variance)
        info.update(
            {
                "belt_speed": self.belt.speed,
                "joint_state": self._arm_state(),
                "joint_states": self._js_samples,
                "belt_estimate": (speed, variance),
                "signals": signals,
            }
        )
        return StepResult(
            perceptions=(p_bs, p_bt),
            perceived=perceived,
            sense_time_ns=sense,
            reward=reward,
            start_ns=start,
            action_start_ns=action_start,
            end_ns=end,
            info=info,
        )

    def stats(self) -> dict[str, Any]:
        c, cubes = self.counters, self.cubes
        return {
            "blocks_pushed": cubes.blocks_pushed,
            "blocks_missed": cubes.blocks_missed,
            "looks": c.looks,
            "pushes": c.pushes,
            "empty_pushes": c.empty_pushes,
        }

    def set_parameter(self, name: str, value: Any) -> None:
        """A case's change, as the reference applies it (:func:`changed_config`): the belt
        speed, the value of a pushed cube (devaluation: nothing in the scene changes), a
        push's cost, or the camera zone (the camera moves with it)."""
        config = changed_config(self.config, name, value)
        self._pristine = False
        self.config = config
        if name == "camera_zone":
            lo, hi = config.camera_zone
            self.camera.move_to(self._x((lo + hi) / 2))
        if name != "belt_speed":
            return
        self._advance(self._t)
        self._materialize()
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
            self.belt_body,
            BELT_LINK,
            self.client.bullet.VELOCITY_CONTROL,
            targetVelocity=self._belt_v,
            force=1000.0,
        )
        self._pin_belt()

    def _pin_belt(self) -> None:
        self.client.reset_joint(self.belt_body, BELT_LINK, 0.0, self._belt_v)

    def _active(self) -> bool:
        return self._arm_moving or bool(self.cubes.free) or bool(self.cubes.falling)

    def _advance(self, t_target: int, exact: bool = False) -> None:
        """Bring the physics to ``t_target`` (within one step, or exactly if ``exact``)."""
        while True:
            if self._brake is not None:  # under way, or begun by the last step
                self._replay_brake(t_target)
                if self._brake is not None:
                    if not (exact and self._t_phys < t_target):
                        return  # the recorded state holds until its next instant
                    self._materialize()
            if not (self._active() and self._t_phys + self.dt_ns <= t_target):
                break
            if not self._landed and self._sweeping:
                event = self._contact_event()
                if event is not None:
                    self._physics_step(event)
                    continue
                if self._edge_contact():
                    self._physics_step(min(self.dt_ns, self._contact_dt_ns))
                    continue
            self._physics_step(step_length(self._t_phys, self.dt_ns, self.arm.profile_end_ns()))
        if not self._active():
            self._sample_joints(t_target)
            self._t_phys = t_target
        elif exact and self._t_phys < t_target:
            self._physics_step(t_target - self._t_phys)

    def _physics_step(self, dt_ns: int) -> None:
        t, cubes = self._t_phys, self.cubes
        arm = self.arm
        sampled = self._js_period_ns and self._js_next < t + dt_ns
        if sampled:
            before = arm.joint_tuple()
        if self._paddle_on:  # else only the arm moves, and it touches nothing
            cubes.sync(t)
            cubes.update_dynamic(t, self._sweeping)
            cubes.pin_carried(t, None if self.fidelity.pin_riding else cubes.dynamic)
        self._pin_belt()
        arm.track(t + dt_ns, t)
        arm.hold_for_step(dt_ns / NS_PER_S)
        if dt_ns == self.dt_ns:
            self.client.step()
        else:
            self.client.step_for(dt_ns / NS_PER_S)
        self._t_phys = t + dt_ns
        if self._sweep is not None and (dt_ns != self.dt_ns or cubes.free or cubes.touched):
            self._sweep = None  # it met something, or a step landed: it is not the free one
        if sampled:
            self._sample_between(t, t + dt_ns, before, arm.joint_tuple())
        if self._sweeping:
            if cubes.dynamic or cubes.free:
                cubes.check_contacts(self.arm.contact)
            if cubes.free:
                self._push_hits += cubes.collect_pushed()
            if self._push_decided():
                # the paddle is past the belt and every cube it met has left: the outcome is
                # known. The arm brakes to rest (integrated, then snapped onto its rest pose
                # like any move once settled), or, with ``planned_sweep`` off, it is placed
                # at its rest pose at once.
                if not self.fidelity.planned_sweep:
                    self.arm.place_at_rest(self.arm.side, self.arm.rest_offset, command_hold=False)
                    self._arm_moving = False
                self._sweeping = False
                cubes.dynamic_to_static()
                if not cubes.free and not cubes.falling and self.fidelity.planned_sweep:
                    # nothing is left for the paddle to meet: it is past the belt and brakes
                    # away from it. It leaves the cubes' collision group until the next
                    # sweep, so the static riding cubes need not be re-placed every step
                    self._paddle_collides(False)
                    self._start_brake_replay()
        elif self._arm_moving:
            if self.arm.settled(tol_rad=SETTLE_TOL_RAD, tol_rad_s=SETTLE_TOL_RAD_S):
                self.arm.place_at_rest(self.arm.side, self.arm.rest_offset, command_hold=False)
                self._arm_moving = False
        if cubes.free:
            cubes.check_free(self._t_phys, self._sweeping)
        if cubes.falling:
            cubes.check_falling(self._t_phys)

    # -- joint states at the driver's rate ---------------------------------------------
    def _sample_joints(self, upto_ns: int) -> None:
        """Sample the joints at every driver instant before ``upto_ns`` that is not sampled
        yet. The physics state of ``_t_phys`` holds until the next step (zero-order hold),
        so this is called before every step and before the clock jumps."""
        period = self._js_period_ns
        if not period or self._js_next >= upto_ns:
            return
        names, q, qd, tau = self._arm_state()
        sample = (names, tuple(q), tuple(qd), tuple(tau))
        while self._js_next < upto_ns:
            self._js_samples.append((self._js_next, *sample))
            self._js_next += period

    def _sample_between(self, t_a: int, t_b: int, a: tuple, b: tuple) -> None:
        """The samples stamped in [t_a, t_b), one step from state ``a`` (position, velocity,
        effort) to state ``b``: positions and velocities interpolated linearly to the stamp
        (a driver reads the joints at its own instants, not at the simulator's), the effort
        that of the step (the torque the motors applied during it)."""
        names = JOINT_NAMES
        qa, va, _ = a
        qb, vb, tau = b
        span = t_b - t_a
        tau = tuple(tau)
        q_pairs = list(zip(qa, qb, strict=True))
        v_pairs = list(zip(va, vb, strict=True))
        append, period, stamp = self._js_samples.append, self._js_period_ns, self._js_next
        while stamp < t_b:
            f = (stamp - t_a) / span
            append(
                (
                    stamp,
                    names,
                    tuple([x + f * (y - x) for x, y in q_pairs]),
                    tuple([x + f * (y - x) for x, y in v_pairs]),
                    tau,
                )
            )
            stamp += period
        self._js_next = stamp

    def _sample_replay(self, start_ns: int, states: tuple) -> None:
        """The samples of a replayed approach, from the states its integration recorded."""
        if not self._js_period_ns:
            return
        dt = self.dt_ns
        end = start_ns + (len(states) - 1) * dt
        while self._js_next < end:
            i = (self._js_next - start_ns) // dt
            self._sample_between(
                start_ns + i * dt, start_ns + (i + 1) * dt, states[i], states[i + 1]
            )

    def _plan_for(self, belt_speed: float) -> SweepPlan:
        """The sweep plan at ``belt_speed`` (see :class:`bullet_sim.sweep.SweepPlanner`)."""
        return self._planner.plan(belt_speed, self.config.action_durations_ns[PA])

    def _at_rest(self, plan: SweepPlan) -> bool:
        return abs(self.arm.rest_offset - plan.rest_offset) < 1e-12

    def _contact_event(self) -> int | None:
        """The length of a step that ends with the paddle's leading face just inside the strip
        of the belt's centreline where riding cubes have their near faces, if it can get there
        within the next step (None otherwise).

        Bullet finds contacts between bodies that overlap at a step's start and separates them
        along the axis of least penetration. Stepping across the strip's edge, the face is up
        to one step's travel (7 mm at 240 Hz) inside a cube when the contact is found: a cube
        that overlaps the paddle along the belt by less than that is pushed along the belt, by
        the paddle's narrow side, instead of across it by its face, and the cubes have moved
        by up to one step of belt travel. Landing a step once the face is ``LANDING_DEPTH_M``
        inside the strip makes the contact the one of the first touch (face if the boxes
        overlap by more than that along the belt, side otherwise), whatever the time step.
        Each landing step assumes the paddle's largest possible speed (the pan's velocity
        limit, which the solver enforces), so it does not overshoot; while the pan still
        accelerates it takes two or three.
        """
        arm = self.arm
        half = (scene.CUBE_SIZE + scene.PUSHER_THICKNESS) / 2
        if self._landings >= MAX_LANDINGS or arm.pusher_position()[1] * arm.side > half:
            self._landed = True  # past the cubes' strip: nothing new to meet
            return None
        v_cap = 1.02 * VELOCITY_LIMIT * arm.push_radius + self._belt_v  # closing speed bound
        reach = v_cap * self.dt_ns / NS_PER_S
        closest = self.client.closest_points
        cubes = self.cubes
        t = self._t_phys
        cubes.sync(t)
        cubes.pin_carried(t)  # where the lattice puts them now
        # a cube whose centre is farther along the belt from the paddle's than the two boxes'
        # half-diagonals plus ``reach`` has no point within ``reach``: not asked
        x_p = arm.pusher_position()[0]
        far = reach + self._reach_margin
        x0, space = scene.BELT_START_X, self.config.space_length_m
        gaps = [
            p[8]
            for j, body in cubes.carried.items()
            if abs(x0 + cubes.riding_position(j, t) * space - x_p) <= far
            for p in closest(arm.body, body, reach, arm.pusher_link, -1)
        ]
        apart = [d for d in gaps if d > 0.0]
        if not apart or min(gaps) <= 0.0:
            return None  # nothing within a step, or a contact already found at this start
        self._landings += 1
        return max(MIN_STEP_NS, int((min(apart) + LANDING_DEPTH_M) / v_cap * NS_PER_S))

    def _start_brake_replay(self) -> None:
        """A sweep that met nothing and is (within ``BRAKE_MATCH_RAD``) in the state its one-time
        integration (:func:`bullet_sim.sweep.calibrate`) had when its push was decided brakes
        along that integration (the arm alone moves, touching nothing: the same dynamics);
        else it is integrated. ``replay_approach=False`` integrates every braking."""
        if self._sweep is None:
            return
        start, approach = self._sweep
        self._sweep = None
        if not approach.brake or self._t_phys != start + approach.brake_t[0]:
            return
        states = self.client.joint_states(self.arm.body, self.arm.joints)
        q0, qd0, _ = approach.brake[0]
        if (
            max(abs(s[0] - q) for s, q in zip(states, q0, strict=True)) <= BRAKE_MATCH_RAD
            and max(abs(s[1] - v) for s, v in zip(states, qd0, strict=True)) <= 10 * BRAKE_MATCH_RAD
        ):
            self._brake = (start, approach)

    def _replay_brake(self, t_target: int) -> None:
        """Follow the recorded braking up to ``t_target`` (samples included); at its end the
        arm is at rest."""
        start, approach = self._brake  # type: ignore[misc]
        states, times = approach.brake, approach.brake_t
        end = start + times[-1]
        upto = min(t_target, end)
        if self._js_period_ns:
            while self._js_next < upto:
                i = bisect.bisect_right(times, self._js_next - start) - 1
                self._sample_between(
                    start + times[i], start + times[i + 1], states[i], states[i + 1]
                )
        if t_target >= end:
            self._t_phys = end
            self.arm.set_joint_state(*states[-1][:2])
            self._brake = None
            self.arm.place_at_rest(self.arm.side, self.arm.rest_offset, command_hold=False)
            self._arm_moving = False
        else:
            self._t_phys = start + times[bisect.bisect_right(times, t_target - start) - 1]

    def _brake_state(self) -> tuple:
        """The recorded braking's state at ``_t_phys`` (position, velocity, effort)."""
        start, approach = self._brake  # type: ignore[misc]
        return approach.brake[approach.brake_t.index(self._t_phys - start)]

    def _materialize(self) -> None:
        """Leave a braking replay where it is: the arm takes its recorded state now."""
        if self._brake is None:
            return
        q, qd, _ = self._brake_state()
        self.arm.set_joint_state(q, qd)
        self._brake = None

    def _arm_state(self) -> tuple:
        """(names, position, velocity, effort) of the arm now (a braking replay's included)."""
        if self._brake is None:
            return self.arm.joint_state()
        q, qd, tau = self._brake_state()
        return (JOINT_NAMES, list(q), list(qd), list(tau))

    def _paddle_collides(self, on: bool) -> None:
        """Put the paddle in (or out of) the cubes' collision group."""
        if on != self._paddle_on:
            self._paddle_on = on
            self.client.bullet.setCollisionFilterGroupMask(
                self.arm.body,
                self.arm.pusher_link,
                GROUP_PUSHER if on else 0,
                GROUP_CUBES if on else 0,
            )

    def _edge_contact(self) -> bool:
        """A cube meets the paddle's edge or narrow side while its face crosses the cubes'
        strip: a riding cube whose footprint along the belt overlaps the paddle's by less than
        ``EDGE_BAND_M`` or misses it by less than that, or a cube bumped in this push.

        Such corner and side impacts (a cube run into by the paddle's edge, spun, slowed) are
        the one place where the outcome depends on how finely the impact is integrated, so
        these steps are taken at ``contact_hz`` (sub-steps of the physics step).
        """
        if self._contact_dt_ns >= self.dt_ns:
            return False
        cubes = self.cubes
        x_p, y_p, _ = self.arm.pusher_position()
        half = (scene.CUBE_SIZE + scene.PUSHER_THICKNESS) / 2
        step_travel = VELOCITY_LIMIT * self.arm.push_radius * self.dt_ns / NS_PER_S
        if abs(y_p) > half + step_travel:
            return False  # the paddle is not over the cubes' strip, nor one step from it
        if any(f.bumped_in == cubes.push_count for f in cubes.free.values()):
            return True
        reach = (scene.CUBE_SIZE + scene.PUSHER_WIDTH) / 2
        x0, space, t = scene.BELT_START_X, self.config.space_length_m, self._t_phys
        for j in cubes.carried:
            x = x0 + cubes.riding_position(j, t) * space
            if abs(abs(x - x_p) - reach) < EDGE_BAND_M:
                return True
        return False

    def _push_decided(self) -> bool:
        y = self.arm.pusher_position()[1] * self.arm.side
        if y < (scene.CUBE_SIZE + scene.PUSHER_THICKNESS) / 2 + DECIDED_CLEARANCE:
            return False  # it may still meet a cube riding the centreline
        return not self.cubes.push_pending()

    # -- perception ---------------------------------------------------------------------
    def _look(self, sense_ns: int, signals: dict[str, float]) -> tuple[int, np.ndarray]:
        self.cubes.sync(sense_ns)
        self.cubes.pin_carried(sense_ns)
        rgb, _ = self.camera.capture()  # the mask is not used: detection reads the image
        xs = self.camera.detect_rgb(rgb, self.rng, self.edge_noise_px, self.miss_probability)
        space = self.config.space_length_m
        positions = self._label((sense_ns, [(x - scene.BELT_START_X) / space for x in xs]))
        self.last_detections = positions
        lo, hi = self.config.camera_zone
        seen = int(any(lo <= x < hi for _, x in positions))
        innovation = self.tracker.observe(sense_ns / NS_PER_S, positions)
        if innovation is not None:
            signals["belt_innovation"] = innovation
            signals["belt_updated"] = 1.0
        return seen, rgb

    def _label(self, frame: tuple[int, list[float]]) -> list[tuple[int, float]]:
        """Give each detected cube (belt positions, left to right) an identity: the one it had
        in the previous frame if it can be the same cube (at most ``MAX_BELT_SPEED`` x dt
        downstream of it, and not upstream by more than ``LABEL_TOLERANCE``; belts run one
        way), else a new one. From the images alone, as a vision pipeline's tracker would."""
        t_ns, xs = frame
        prev_t, prev = self._last_frame
        dt = (t_ns - prev_t) / NS_PER_S
        out: list[tuple[int, float]] = []
        free = list(prev)
        for x in xs:
            match = None
            for label, x_prev in free:
                if -LABEL_TOLERANCE <= x - x_prev <= MAX_BELT_SPEED * dt + LABEL_TOLERANCE:
                    match = (label, x_prev)
                    break
            if match is None:
                self._next_label += 1
                label = self._next_label
            else:
                free.remove(match)
                label = match[0]
            out.append((label, x))
        self._last_frame = (t_ns, out)
        return out

    # -- the ledger under the names tests/test_bullet_world.py reaches for -----------
    @property
    def _carried(self) -> dict[int, int]:
        return self.cubes.carried

    @property
    def _free(self) -> dict[int, FreeCube]:
        return self.cubes.free

    @property
    def _offsets(self) -> dict[int, tuple[float, tuple[float, ...]]]:
        return self.cubes.offsets

    def _pin_carried(self, t_ns: int, bodies: set[int] | None = None) -> None:
        self.cubes.pin_carried(t_ns, bodies)
