"""The world's physics clock: fixed steps while something moves, a jump while nothing does.

The simulation steps at a fixed rate whenever something moves (the arm, a released cube);
while the world is quiescent (arm at rest, all cubes riding the belt) nothing needs
integrating and the clock jumps ahead, the kinematic cubes being placed analytically when
something needs them. A PushArm's sweep is run here too (:meth:`WorldClock.push`): when it
starts, and every step of it, since it is what makes the world move. The step lengths near
the cubes are :mod:`bullet_sim.contacts`'; the replayed parts of a sweep
:mod:`bullet_sim.replay`'; the joint samples :mod:`bullet_sim.joints`'.

Every ``stepSimulation`` of a world is made by :meth:`WorldClock.step`.
"""

from __future__ import annotations

from bullet_sim.arm import SETTLE_TOL_RAD, SETTLE_TOL_RAD_S
from bullet_sim.contacts import PaddleContacts
from bullet_sim.joints import JointSampler
from bullet_sim.replay import SweepReplay
from bullet_sim.sweep import SweepPlan, crossing_delay_ns, lead_correction_ns, step_length
from bullet_sim.world import ConveyorScene, Fidelity
from tasks.base import NS_PER_S
from tasks.conveyor import BeltKinematics


class WorldClock:
    """The physics time of one world (``t_ns``) and what moves it.

    Args:
        scene: the world's bodies.
        fidelity: which physics fixes are on.
        sampler: the joint-state samples.
        replay_approach: resume a sweep that starts in a quiescent world from its
            pre-integrated approach (False: integrate every step).
    """

    def __init__(
        self,
        scene: ConveyorScene,
        fidelity: Fidelity,
        sampler: JointSampler,
        replay_approach: bool,
    ) -> None:
        self.scene, self.fidelity, self.sampler = scene, fidelity, sampler
        self.replay_approach = replay_approach
        self.dt_ns = scene.dt_ns
        self.replay = SweepReplay(scene.client, scene.arm, sampler)
        self.contacts = PaddleContacts(
            scene.client,
            scene.arm,
            scene.cubes,
            scene.config.space_length_m,
            scene.dt_ns,
            scene.contact_dt_ns,
        )

    def reset(self, belt: BeltKinematics) -> None:
        """Start a run at t = 0 on ``belt``, nothing moving."""
        self.belt = belt
        self.t_ns = 0
        self.arm_moving = False
        self.sweeping = False  # a push is under way and its outcome not yet decided
        self.push_hits = 0
        self.replay.reset()
        self.contacts.reset()

    def active(self) -> bool:
        """Something moves: the arm, a released cube, a falling one."""
        cubes = self.scene.cubes
        return self.arm_moving or bool(cubes.free) or bool(cubes.falling)

    def arm_state(self) -> tuple:
        """(names, position, velocity, effort) of the arm now."""
        return self.replay.arm_state(self.t_ns)

    def materialize(self) -> None:
        """The arm takes the state of a braking replay under way (if any) now."""
        self.replay.materialize(self.t_ns)

    def sample_joints(self, upto_ns: int) -> None:
        """Joint samples before ``upto_ns`` from the state now (it holds until a step)."""
        self.sampler.hold(upto_ns, self.arm_state)

    # -- a PushArm ----------------------------------------------------------------------
    def push(self, plan: SweepPlan, action_start: int, sense: int, end: int) -> int:
        """Sweep the paddle across the belt for a PushArm of [``action_start``, ``end``)
        whose face meets a cube at C_a's centre at ``sense``; the physics is at ``end``
        afterwards. Returns how many cubes the sweep pushed (counted by the ledger)."""
        scene, fidelity, arm = self.scene, self.fidelity, self.scene.arm
        cubes = scene.cubes
        cubes.start_push(sense)
        self.materialize()
        self.contacts.paddle_collides(True)
        self.push_hits = 0
        belt_v = self.belt.speed * scene.config.space_length_m
        approach = plan.approach[arm.side]
        if fidelity.contact_landing:
            # the face reaches the cubes' strip (measured in the approach's integration)
            # when a block at C_a's centre at the midpoint is in front of the paddle
            x_mid = scene.x((scene.config.arm_zone[0] + scene.config.arm_zone[1]) / 2)
            arrival = sense + round((approach.arrival_x - x_mid) / belt_v * NS_PER_S)
            sweep_start = max(action_start, arrival - approach.arrival_ns)
        else:
            crossing = (
                sense
                + crossing_delay_ns(False)
                + lead_correction_ns(plan.omega, arm.push_radius, belt_v)
            )
            sweep_start = max(action_start, crossing - approach.lead_ns)
        self.advance(sweep_start, exact=True)
        replay = self.replay_approach and not self.active() and scene.at_rest(plan)
        self.replay.free_sweep = (sweep_start, approach) if replay else None
        arm.start_sweep(
            plan.omega, plan.rest_offset, sweep_start if fidelity.planned_sweep else None
        )
        self.arm_moving = self.sweeping = True
        self.contacts.start_sweep(fidelity.contact_landing)
        if replay:  # resume the pre-integrated approach (nothing near the paddle yet)
            self.t_ns = self.replay.resume_approach(sweep_start, approach, self.dt_ns)
        self.advance(end)
        hits = self.push_hits + cubes.collect_pushed()
        if fidelity.one_push_rule:
            cubes.close_push()  # a touched cube still on the belt is not pushed
        return hits

    # -- time ---------------------------------------------------------------------------
    def advance(self, t_target: int, exact: bool = False) -> None:
        """Bring the physics to ``t_target`` (within one step, or exactly if ``exact``)."""
        replay, contacts = self.replay, self.contacts
        while True:
            if replay.brake is not None:  # under way, or begun by the last step
                self.t_ns, done = replay.follow_brake(t_target)
                if done:
                    self.arm_moving = False
                else:
                    if not (exact and self.t_ns < t_target):
                        return  # the recorded state holds until its next instant
                    self.materialize()
            if not (self.active() and self.t_ns + self.dt_ns <= t_target):
                break
            if not contacts.landed and self.sweeping:
                event = contacts.landing_step(self.t_ns, self.scene.belt_v)
                if event is not None:
                    self.step(event)
                    continue
                if contacts.at_edge(self.t_ns):
                    self.step(min(self.dt_ns, contacts.contact_dt_ns))
                    continue
            arm_end = self.scene.arm.profile_end_ns()
            self.step(step_length(self.t_ns, self.dt_ns, arm_end))
        if not self.active():
            self.sample_joints(t_target)
            self.t_ns = t_target
        elif exact and self.t_ns < t_target:
            self.step(t_target - self.t_ns)

    def step(self, dt_ns: int) -> None:
        """One physics step of ``dt_ns`` from ``t_ns``: the riding cubes placed, the arm
        commanded, the world integrated, then what the step decided (contacts, pushes, the
        arm at rest)."""
        scene, contacts = self.scene, self.contacts
        t, cubes, arm = self.t_ns, scene.cubes, scene.arm
        sampled = self.sampler.due_before(t + dt_ns)
        if sampled:
            before = arm.joint_tuple()
        if contacts.paddle_on:  # else only the arm moves, and it touches nothing
            cubes.sync(t)
            cubes.update_dynamic(t, self.sweeping)
            cubes.pin_carried(t, None if self.fidelity.pin_riding else cubes.dynamic)
        scene.pin_belt()
        arm.track(t + dt_ns, t)
        arm.hold_for_step(dt_ns / NS_PER_S)
        if dt_ns == self.dt_ns:
            scene.client.step()
        else:
            scene.client.step_for(dt_ns / NS_PER_S)
        self.t_ns = t + dt_ns
        replay = self.replay
        if replay.free_sweep is not None and (dt_ns != self.dt_ns or cubes.free or cubes.touched):
            replay.free_sweep = None  # it met something, or a step landed: not the free one
        if sampled:
            self.sampler.between(t, t + dt_ns, before, arm.joint_tuple())
        if self.sweeping:
            if cubes.dynamic or cubes.free:
                cubes.check_contacts(arm.contact)
            if cubes.free:
                self.push_hits += cubes.collect_pushed()
            if contacts.push_decided():
                self._decided()
        elif self.arm_moving:
            if arm.settled(tol_rad=SETTLE_TOL_RAD, tol_rad_s=SETTLE_TOL_RAD_S):
                arm.place_at_rest(arm.side, arm.rest_offset, command_hold=False)
                self.arm_moving = False
        if cubes.free:
            cubes.check_free(self.t_ns, self.sweeping)
        if cubes.falling:
            cubes.check_falling(self.t_ns)

    def _decided(self) -> None:
        """The paddle is past the belt and every cube it met has left: the outcome is known.
        The arm brakes to rest (integrated, then snapped onto its rest pose like any move
        once settled), or, with ``planned_sweep`` off, it is placed at its rest pose at once."""
        arm, cubes = self.scene.arm, self.scene.cubes
        if not self.fidelity.planned_sweep:
            arm.place_at_rest(arm.side, arm.rest_offset, command_hold=False)
            self.arm_moving = False
        self.sweeping = False
        cubes.dynamic_to_static()
        if not cubes.free and not cubes.falling and self.fidelity.planned_sweep:
            # nothing is left for the paddle to meet: it is past the belt and brakes away
            # from it. It leaves the cubes' collision group until the next sweep, so the
            # static riding cubes need not be re-placed every step
            self.contacts.paddle_collides(False)
            self.replay.start_brake(self.t_ns)
