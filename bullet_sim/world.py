"""The conveyor scene in one PyBullet client: the bodies, their collision groups, the belt's
drive, and which physics fixes are on.

Apart from the task (:mod:`bullet_sim.conveyor_world`) because a world is rebuilt, not
restored, between runs: everything that is built once per client is here, and nothing here
changes during a run but the belt's drive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from bullet_sim.arm import PusherArm
from bullet_sim.camera import ZoneCamera
from bullet_sim.client import PhysicsClient
from bullet_sim.cubes import GROUP_BELT, GROUP_CUBES, GROUP_PUSHER, GROUP_STAND, CubeLedger
from bullet_sim.joints import JOINT_STATE_HZ
from bullet_sim.sweep import SweepPlan, SweepPlanner, rest_offset, sweep_speed
from tasks.base import NS_PER_S
from tasks.conveyor import PA, ConveyorConfig
from urdf import ARM, BELT, CUBE, STAND, TABLE, scene, urdf_path

BELT_LINK = 0  # the moving surface of the belt body
#: friction coefficients (PyBullet multiplies them): a rubber belt grips a wooden cube with
#: mu = 1 x 0.6; the paddle (default 0.5) slides along a cube
BELT_FRICTION = 1.0 / 0.6  # with CUBE_FRICTION (bullet_sim.cubes)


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
            reaches the cubes' strip (:meth:`bullet_sim.contacts.PaddleContacts.landing_step`),
            so the contact is found with the boxes where they are at that instant, at any time
            step; the crossing then needs no delay. Off: the contact is found at the start of
            the step in which the face arrives (up to one step early, its geometry one step of
            belt travel off), and the crossing is delayed by ``CROSSING_DELAY_NS`` (measured at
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


class ConveyorScene:
    """The belt, stand, table, arm, camera and cubes of one world, in a new client.

    Args:
        config: the task parameters the scene is built for (its geometry does not change
            during a run).
        fidelity: which physics fixes are on.
        dt_ns, contact_dt_ns: the physics step and the edge sub-step.
        image_size: camera (width, height) in pixels.
        paint_belt: paint the belt into camera frames instead of rasterizing it.
        urdf_dir: directory holding the scene's URDFs (None: the ``urdf`` package).
        gui: show the world in PyBullet's window.
    """

    def __init__(
        self,
        config: ConveyorConfig,
        fidelity: Fidelity,
        *,
        dt_ns: int,
        contact_dt_ns: int,
        image_size: tuple[int, int],
        paint_belt: bool,
        urdf_dir: str | None,
        gui: bool,
    ) -> None:
        self.config, self.fidelity = config, fidelity
        self.dt_ns, self.contact_dt_ns = dt_ns, contact_dt_ns
        self.client = PhysicsClient(dt_ns / NS_PER_S, gui=gui)
        try:
            self._build(image_size, paint_belt, urdf_dir)
        except Exception:
            self.client.close()
            raise

    def x(self, position: float) -> float:
        """World x of belt position ``position`` (spaces)."""
        return scene.BELT_START_X + position * self.config.space_length_m

    def _build(self, image_size: tuple[int, int], paint_belt: bool, urdf_dir: str | None) -> None:
        cfg, c, fidelity = self.config, self.client, self.fidelity
        belt_origin = (scene.BELT_START_X, 0.0, scene.BELT_TOP_Z)
        self.belt_body = c.load_urdf(urdf_path(BELT, urdf_dir), belt_origin, fixed=True)
        self.stand_body = c.load_urdf(urdf_path(STAND, urdf_dir), belt_origin, fixed=True)
        self.table_body = c.load_urdf(urdf_path(TABLE, urdf_dir), fixed=True)
        arm_centre = (cfg.arm_zone[0] + cfg.arm_zone[1]) / 2
        # with the contact landing the paddle crosses C_a's centre and its face meets the cubes
        # at the PushArm's midpoint; before it, it crossed PUSH_LEAD_M upstream of it
        push_x = self.x(arm_centre) - (0.0 if fidelity.contact_landing else scene.PUSH_LEAD_M)
        arm_file = str(urdf_path(ARM, urdf_dir))
        self.arm = PusherArm(c, arm_file, push_x, enforce_velocity_limit=fidelity.velocity_limit)
        cam_centre = (cfg.camera_zone[0] + cfg.camera_zone[1]) / 2
        self.camera = ZoneCamera(c, self.x(cam_centre), cfg.space_length_m * 0.9, *image_size)
        self.cubes = CubeLedger(c, str(urdf_path(CUBE, urdf_dir)), fidelity.one_push_rule)
        self.cubes.belt_surface = (self.belt_body, BELT_LINK)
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
        self.arm.place_at_rest(1, rest_offset(sweep_speed(cfg.belt_speed), fidelity.planned_sweep))
        if paint_belt:
            # the arm and the stand never enter the camera's view (the paddle works 3.5
            # spaces downstream), the table lies under the belt: not rasterizing them saves a
            # third of a frame (checked before the belt is painted instead of drawn)
            self.camera.cull_if_unseen(self.table_body)
            self.camera.paint_static_background([(self.belt_body, BELT_LINK)])
            self.camera.cull_if_unseen(self.arm.body)
            self.camera.cull_if_unseen(self.stand_body)
        self._planner = SweepPlanner(
            arm_file,
            self.arm.push_radius,
            self.dt_ns,
            fidelity.velocity_limit,
            fidelity.planned_sweep,
        )
        self.belt_v = 0.0  # the belt surface's speed, m/s (:meth:`drive_belt`)
        self.plan_for(cfg.belt_speed)  # fails early if the arm cannot push in time

    def plan_for(self, belt_speed: float) -> SweepPlan:
        """The sweep plan at ``belt_speed`` (see :class:`bullet_sim.sweep.SweepPlanner`)."""
        return self._planner.plan(belt_speed, self.config.action_durations_ns[PA])

    def at_rest(self, plan: SweepPlan) -> bool:
        """The arm rests where ``plan`` starts its sweeps."""
        return abs(self.arm.rest_offset - plan.rest_offset) < 1e-12

    def drive_belt(self, belt_speed_m_s: float) -> None:
        """Drive the belt surface's prismatic joint at ``belt_speed_m_s`` (re-pinned every
        step: :meth:`pin_belt`)."""
        self.belt_v = belt_speed_m_s
        self.client.bullet.setJointMotorControl2(
            self.belt_body,
            BELT_LINK,
            self.client.bullet.VELOCITY_CONTROL,
            targetVelocity=self.belt_v,
            force=1000.0,
        )
        self.pin_belt()

    def pin_belt(self) -> None:
        self.client.reset_joint(self.belt_body, BELT_LINK, 0.0, self.belt_v)

    def close(self) -> None:
        self.client.close()
