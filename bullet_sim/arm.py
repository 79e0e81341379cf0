"""The UR5 with its pusher paddle: push pose, sweeps across the belt, contact sensing.

The belt runs radially (+x) from the robot, so a rotation of ``shoulder_pan_joint`` moves
the paddle tangentially, across the belt. The arm rests on one side of the belt (paddle at
``y = ±rest_offset``) and each PushArm sweeps it to the other side: one sweep per push, no
return stroke. The sweep is a position-controlled move of the pan joint with its speed
clamped to ``omega`` (<= the joint's pi rad/s limit) and its torque to the joint's 150 N·m.
"""

from __future__ import annotations

import math

import numpy as np
import pybullet

from bullet_sim.client import PhysicsClient
from bullet_sim.errors import WorldError
from urdf import scene
from urdf.ur5 import EFFORT_LIMITS, JOINT_NAMES, VELOCITY_LIMIT, forward_kinematics

#: the arm counts as at rest (and is placed exactly on its rest pose) within this of it (5 um
#: at the paddle) and with every joint slower than ``SETTLE_TOL_RAD_S`` (1 mrad/s, under
#: 0.6 mm/s at the paddle: the hold motors leave the elbow ~0.2 mrad/s of reaction for a few
#: steps after the pan stops)
SETTLE_TOL_RAD = 1e-5
SETTLE_TOL_RAD_S = 1e-3
TOOL_DOWN = (1.0, 0.0, 0.0, 0.0)  # flange z down, flange x along the belt (+x)
#: elbow-up seed for the push pose's inverse kinematics
IK_SEED = (0.2, -2.3, -1.3, 2.1, -math.pi / 2, 1.77)
PAN_GAIN = 1.0  # position gain of the pan motor: speed-clamped until ~omega*dt from target
#: 1/s: the hold motors' position feedback. PyBullet's position gain is per step (the motor
#: asks for gain x error / dt), so it is set from this rate for each step's length
#: (:func:`step_gain`): the same response at any rate, and no jolt in a short step
HOLD_RATE = 150.0
NONE, SIDE, FACE = 0, 1, 2  # kinds of pusher contact
FACE_RATIO = 2.0  # a face contact: normal within atan(1/2) = 27 degrees of the sweep direction
#: accelerations of a planned sweep, rad/s^2. The pan joint's 150 N·m accelerate the
#: stretched arm (about 1.7 kg m^2 about the pan axis: measured, 88 rad/s^2 at full torque), so
#: both ends use 80 rad/s^2 (136 N·m), as fast as the joint allows with a margin for the
#: tracking: the braking after the push bounds how soon the arm is at rest (docs/bullet.md,
#: "A real stop"), and the exact tracking of :meth:`PusherArm.track` makes it ring-free.
SWEEP_ACCEL = 80.0
SWEEP_DECEL = 80.0
_HOLD_FORCES = list(EFFORT_LIMITS[1:])
ARRIVE_GAIN = 400.0  # 1/s: the same once the reference has reached the goal
TRACK_GAIN = 150.0  # 1/s: the trajectory controller's position feedback (see PusherArm.track)


def step_gain(rate: float, dt_s: float) -> float:
    """PyBullet's per-step position gain that makes a position error decay as
    ``exp(-rate t)`` over a step of ``dt_s``: ``1 - exp(-rate dt)``. (A fixed gain is a decay
    per *step*: its rate in time changes with the step.)"""
    return 1.0 - math.exp(-rate * dt_s)


#: (position, velocity, effort) of the six joints
_JointTuple = tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]


def trapezoid_duration(distance: float, v_max: float, accel: float, decel: float) -> float:
    """Duration (s) of the rest-to-rest move of :func:`trapezoid`."""
    reach = v_max * v_max * (1 / accel + 1 / decel) / 2
    if distance < reach:
        v_max = math.sqrt(2 * distance / (1 / accel + 1 / decel))
    return v_max / accel + v_max / decel + max(0.0, distance - reach) / v_max


def trapezoid(
    distance: float, v_max: float, accel: float, decel: float, t: float
) -> tuple[float, float]:
    """Position and velocity at ``t`` s of a rest-to-rest move over ``distance`` >= 0 at speed
    ``v_max``, accelerating at ``accel`` and braking at ``decel`` (a triangle when too short
    to reach ``v_max``)."""
    return Trapezoid(distance, v_max, accel, decel).at(t)


class Trapezoid:
    """The move of :func:`trapezoid`, its phases computed once (a sweep evaluates its
    reference at every step): the same arithmetic, in the same order."""

    __slots__ = ("distance", "v_max", "accel", "decel", "ta", "ta_tc", "total", "q_ta")

    def __init__(self, distance: float, v_max: float, accel: float, decel: float) -> None:
        reach = v_max * v_max * (1 / accel + 1 / decel) / 2
        if distance < reach:
            v_max = math.sqrt(2 * distance / (1 / accel + 1 / decel))
        ta, td = v_max / accel, v_max / decel
        tc = (distance - v_max * (ta + td) / 2) / v_max
        self.distance, self.v_max, self.accel, self.decel = distance, v_max, accel, decel
        self.ta, self.ta_tc, self.total = ta, ta + tc, ta + tc + td
        self.q_ta = 0.5 * accel * ta * ta

    def at(self, t: float) -> tuple[float, float]:
        """Position and velocity at ``t`` s."""
        if t <= 0:
            return 0.0, 0.0
        if t < self.ta:
            return 0.5 * self.accel * t * t, self.accel * t
        if t < self.ta_tc:
            return self.q_ta + self.v_max * (t - self.ta), self.v_max
        if t < self.total:
            r = self.total - t
            return self.distance - 0.5 * self.decel * r * r, self.decel * r
        return self.distance, 0.0


class PusherArm:
    """Joint control and sensing of the arm; it never decides when to push."""

    def __init__(
        self,
        client: PhysicsClient,
        urdf_file: str,
        push_x: float,
        *,
        enforce_velocity_limit: bool = True,
    ) -> None:
        self.client = client
        b = client.bullet
        self.body = client.load_urdf(urdf_file, fixed=True)
        infos = [b.getJointInfo(self.body, j) for j in range(b.getNumJoints(self.body))]
        names = [i[1].decode() for i in infos]
        links = [i[12].decode() for i in infos]
        try:
            self.joints = [names.index(n) for n in JOINT_NAMES]
            self.pusher_link = links.index("pusher")
            self.flange_link = links.index("tool0")
        except ValueError as exc:
            raise WorldError(f"arm URDF {urdf_file} lacks a UR5 joint or link: {exc}") from None
        for j in range(-1, b.getNumJoints(self.body)):
            b.changeDynamics(self.body, j, linearDamping=0.0, angularDamping=0.0)
        if enforce_velocity_limit:
            # the URDF's velocity limit is only a motor setting in PyBullet; a contact impulse
            # could still spin a wrist joint to tens of rad/s. A UR controller never lets a
            # joint exceed it (it stops the arm): the solver clamps every joint to it.
            for j in self.joints:
                b.changeDynamics(self.body, j, maxJointVelocity=VELOCITY_LIMIT)
        self.push_radius = push_x
        self.centre_pose = self._solve_push_pose(push_x)
        self._hold_targets = [float(v) for v in self.centre_pose[1:]]
        self._centre_pan = float(self.centre_pose[0])
        self.side = 1  # +1: paddle rests at +y; each sweep flips it
        self.rest_offset = 0.05
        self.omega = VELOCITY_LIMIT
        self._pan_target = 0.0
        self._hold_dt = 0.0
        #: a planned sweep under way: (start ns, start angle, signed distance, speed)
        self._profile: tuple[int, float, float, float] | None = None
        self._profile_end: int | None = None  # its end, ns (computed once per profile)
        self._move: Trapezoid | None = None  # its reference
        self._ref: tuple[int, float] = (-1, 0.0)  # the last reference evaluated: (ns, angle)
        #: reads of the arm's state cached until it changes (a step, or a joint reset): the
        #: same PyBullet query twice in one state costs a server round trip for nothing
        self._resets = 0
        self._fk: tuple[tuple[int, int], tuple[float, float, float]] | None = None
        self._states: tuple[tuple[int, int], tuple, _JointTuple | None] | None = None

    # -- geometry -------------------------------------------------------------------
    def _solve_push_pose(self, push_x: float) -> np.ndarray:
        b = self.client.bullet
        for j, q_seed in zip(self.joints, IK_SEED, strict=True):
            b.resetJointState(self.body, j, q_seed)
        target = (push_x, 0.0, scene.FLANGE_Z)
        q = b.calculateInverseKinematics(
            self.body,
            self.flange_link,
            target,
            TOOL_DOWN,
            restPoses=list(IK_SEED),
            maxNumIterations=1000,
            residualThreshold=1e-10,
        )
        q = np.array([(v + math.pi) % (2 * math.pi) - math.pi for v in q[:6]])
        err = np.abs(forward_kinematics(q)[:3, 3] - np.array(target)).max()
        if err > 1e-4:
            raise WorldError(f"the arm cannot reach the push point {target} (IK error {err:.2g} m)")
        return q

    def pan_for_offset(self, y: float) -> float:
        """Pan angle that puts the paddle at lateral offset ``y`` (m) on the push circle."""
        return self._centre_pan + math.atan2(y, self.push_radius)

    # -- commands -------------------------------------------------------------------
    def place_at_rest(self, side: int, rest_offset: float, command_hold: bool = True) -> None:
        """Put the arm in the rest pose on ``side`` at zero velocity, motors holding it.

        ``command_hold=False`` skips re-commanding the five joints that only ever hold the
        push pose (their commands persist; they must be issued after a snapshot restore).
        """
        self.side = side
        self.rest_offset = rest_offset
        pan = self.pan_for_offset(side * rest_offset)
        self.set_joint_state((pan, *self._hold_targets), (0.0,) * 6)
        self._pan_target = pan
        self._set_profile(None)
        if command_hold:
            self._hold_dt = 0.0
            self.hold_for_step(self.client.time_step_s)
        self._command_pan(pan, VELOCITY_LIMIT)

    def hold_for_step(self, dt_s: float) -> None:
        """Set the five holding joints' gains for a step of ``dt_s`` (when it changes)."""
        if dt_s == self._hold_dt:
            return
        self._hold_dt = dt_s
        self.client.motor_array(
            self.body,
            self.joints[1:],
            pybullet.POSITION_CONTROL,
            targetPositions=self._hold_targets,
            forces=_HOLD_FORCES,
            positionGains=[step_gain(HOLD_RATE, dt_s)] * 5,
        )

    def _command_pan(self, target: float, max_velocity: float) -> None:
        self._pan_target = target
        self.client.motor(
            self.body,
            self.joints[0],
            pybullet.POSITION_CONTROL,
            targetPosition=target,
            force=EFFORT_LIMITS[0],
            maxVelocity=max_velocity,
            positionGain=PAN_GAIN,
        )

    def start_sweep(self, omega: float, rest_offset: float, t_ns: int | None = None) -> None:
        """Sweep to the other side at up to ``omega`` rad/s; rest there ``rest_offset`` out.

        With ``t_ns`` (the sweep's start) the sweep is *planned*: a trapezoidal velocity
        profile (``SWEEP_ACCEL``, ``SWEEP_DECEL``) that the pan motor tracks, as a joint
        trajectory controller would, through :meth:`track` before every step; it brakes as
        smoothly as it starts.
        Without it the pan motor is commanded to the goal at once (speed-clamped, torque
        limited: it overshoots and rings for ~150 ms when it arrives).
        """
        self.side = -self.side
        self.omega = omega
        self.rest_offset = rest_offset
        goal = self.pan_for_offset(self.side * rest_offset)
        if t_ns is None:
            self._command_pan(goal, omega)
            return
        q0 = self.raw_joint_states()[0][0]  # (often read already for the samples)
        self._pan_target = goal
        self._set_profile((t_ns, q0, goal - q0, omega))

    def _set_profile(self, profile: tuple[int, float, float, float] | None) -> None:
        self._profile = profile
        self._ref = (-1, 0.0)
        if profile is None:
            self._profile_end = None
            self._move = None
        else:
            t0, _, dist, omega = profile
            duration = trapezoid_duration(abs(dist), omega, SWEEP_ACCEL, SWEEP_DECEL)
            self._profile_end = t0 + round(duration * 1e9)
            self._move = Trapezoid(abs(dist), omega, SWEEP_ACCEL, SWEEP_DECEL)

    @property
    def profile(self) -> tuple[int, float, float, float] | None:
        """The planned sweep under way: (start ns, pan at its start, pan distance, top speed)."""
        return self._profile

    def profile_end_ns(self) -> int | None:
        """When the planned sweep's profile reaches its goal (None without one)."""
        return self._profile_end

    def track(self, t_ns: int, t_start_ns: int | None = None) -> None:
        """Command the planned sweep for the step from ``t_start_ns`` to ``t_ns``.

        The velocity a joint trajectory controller commands: the reference's speed at the
        step's end plus ``TRACK_GAIN`` (1/s) times the position error at its start. Both
        terms are continuous-time quantities, so the tracking converges as the step shrinks
        and a shorter step (a contact landing) does not jolt the arm; PyBullet's position
        motor instead corrects a fraction of the error *per step* (a gain that scales with
        1/dt). After the profile's end the same law holds the goal.
        """
        move = self._move
        if self._profile is None or move is None:
            return
        t0, q0, dist, _ = self._profile
        sign = 1.0 if dist >= 0 else -1.0
        if t_start_ns is None:
            t_start_ns = t_ns - round(self.client.time_step_s * 1e9)
        t_ref, q_ref = self._ref
        if t_ref == t_start_ns:  # the last step's end: evaluated already
            q_a = q_ref
        else:
            q_a = move.at((t_start_ns - t0) / 1e9)[0]
        q_b = move.at((t_ns - t0) / 1e9)[0]
        self._ref = (t_ns, q_b)
        dt = (t_ns - t_start_ns) / 1e9
        v_b = (q_b - q_a) / dt
        # once the reference has stopped, the goal is held as stiffly as the joints are
        gain = TRACK_GAIN if q_a < move.distance else ARRIVE_GAIN
        # PyBullet's position motor asks for the velocity v_target + kp (q_target - q) / dt
        # by the step's end: with kp = step_gain(TRACK_GAIN, dt) the error decays as
        # exp(-TRACK_GAIN t) whatever the step's length
        self.client.motor_position(
            self.body,
            self.joints[0],
            q0 + sign * q_a,
            sign * v_b,
            EFFORT_LIMITS[0],
            step_gain(gain, dt),
            1.0,
            VELOCITY_LIMIT,
        )

    def set_joint_state(self, q: tuple[float, ...], qd: tuple[float, ...]) -> None:
        """Set every joint's position and velocity (motor commands unchanged)."""
        self._resets += 1
        self.client.reset_joints(self.body, self.joints, [[a] for a in q], [[v] for v in qd])

    def move_rest(self, rest_offset: float) -> None:
        """Move (really, at joint speed) to a new rest offset on the current side."""
        self.rest_offset = rest_offset
        self._command_pan(self.pan_for_offset(self.side * rest_offset), VELOCITY_LIMIT)

    # -- sensing ----------------------------------------------------------------------
    def pusher_position(self) -> tuple[float, float, float]:
        """The paddle's centre now. (Without ``computeForwardKinematics`` PyBullet returns
        the link pose it computed at the start of the last step: one step stale, which made
        every crossing measured that late.)"""
        key = (self.client.steps, self._resets)
        fk = self._fk
        if fk is None or fk[0] != key:
            fk = self._fk = (key, self.client.link_state(self.body, self.pusher_link, 0, 1)[0])
        return fk[1]

    def raw_joint_states(self) -> tuple:
        """``getJointStates`` of the six joints, read once per state (until a step or a
        joint reset)."""
        key = (self.client.steps, self._resets)
        cached = self._states
        if cached is None or cached[0] != key:
            cached = self._states = (key, self.client.joint_states(self.body, self.joints), None)
        return cached[1]

    def joint_tuple(self) -> _JointTuple:
        """(position, velocity, effort) of the six joints now, as tuples (read once per
        state, like :meth:`raw_joint_states`, and split once: the joint-state samples ask
        for it before and after every step)."""
        key = (self.client.steps, self._resets)
        cached = self._states
        if cached is not None and cached[0] == key:
            if cached[2] is not None:
                return cached[2]
            states = cached[1]
        else:
            states = self.client.joint_states(self.body, self.joints)
        q, qd, _, tau = zip(*states, strict=True)  # (position, velocity, reaction, torque)
        split = (q, qd, tau)
        self._states = (key, states, split)
        return split

    def joint_state(self) -> tuple[tuple[str, ...], list[float], list[float], list[float]]:
        q, qd, tau = self.joint_tuple()
        return (JOINT_NAMES, list(q), list(qd), list(tau))

    def settled(self, tol_rad: float = 1e-3, tol_rad_s: float = 1e-2) -> bool:
        """At rest in the rest pose: every joint within ``tol_rad`` of it (the pan of its
        target) and slower than ``tol_rad_s``."""
        states = self.raw_joint_states()
        if abs(states[0][0] - self._pan_target) > tol_rad:
            return False
        for s, q in zip(states[1:], self._hold_targets, strict=True):
            if abs(s[0] - q) > tol_rad:
                return False
        for s in states:
            if not abs(s[1]) < tol_rad_s:
                return False
        return True

    def contact(self, body: int) -> int:
        """How the pusher pressed on ``body`` in the last step: ``NONE``, ``SIDE`` or ``FACE``.

        A contact presses when it penetrates or carries a normal force. It is a ``FACE``
        contact (the one the paddle's force sensor measures) when its normal lies within 27
        degrees (atan(1/FACE_RATIO)) of the sweep direction (the paddle's y axis) and the
        paddle's *leading* face presses the cube forward; a cube that runs into the paddle's
        narrow side along the belt, or into its trailing face once the paddle has passed, is a
        ``SIDE`` contact.
        """
        points = self.client.contact_points(self.body, body, self.pusher_link)
        if not points:
            return NONE
        kind = NONE
        for c in points:
            if c[8] <= 0.0 or c[9] > 0.0:
                nx, ny = c[7][0], c[7][1]  # the normal on the cube, towards the paddle
                if ny * self.side < 0 and abs(ny) >= FACE_RATIO * abs(nx):
                    return FACE
                kind = SIDE
        return kind
