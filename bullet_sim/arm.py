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

TOOL_DOWN = (1.0, 0.0, 0.0, 0.0)  # flange z down, flange x along the belt (+x)
#: elbow-up seed for the push pose's inverse kinematics
IK_SEED = (0.2, -2.3, -1.3, 2.1, -math.pi / 2, 1.77)
PAN_GAIN = 1.0  # position gain of the pan motor: speed-clamped until ~omega*dt from target
HOLD_GAIN = 0.3
NONE, SIDE, FACE = 0, 1, 2  # kinds of pusher contact
FACE_RATIO = 2.0  # a face contact: normal within atan(1/2) = 27 degrees of the sweep direction
#: accelerations of a planned sweep, rad/s^2. The pan joint's 150 N·m accelerate the
#: stretched arm (about 1.7 kg m^2 about the pan axis: measured, 88 rad/s^2 at full torque), so
#: the start is at the torque limit, as fast as the old step command; the braking, which has
#: only to stop the arm before its rest pose once the paddle has cleared the cubes, is gentler
#: (75 rad/s^2, 128 N·m), so the motor tracks it without saturating and it does not ring.
SWEEP_ACCEL = 80.0
SWEEP_DECEL = 75.0
TRACK_POSITION_GAIN = 0.5  # the tracking motor's gains (PyBullet's motor constraint)
TRACK_VELOCITY_GAIN = 1.0


def trapezoid(distance: float, v_max: float, accel: float, decel: float,
              t: float) -> tuple[float, float]:
    """Position and velocity at ``t`` s of a rest-to-rest move over ``distance`` >= 0 at speed
    ``v_max``, accelerating at ``accel`` and braking at ``decel`` (a triangle when too short
    to reach ``v_max``)."""
    reach = v_max * v_max * (1 / accel + 1 / decel) / 2
    if distance < reach:
        v_max = math.sqrt(2 * distance / (1 / accel + 1 / decel))
    ta, td = v_max / accel, v_max / decel
    tc = (distance - v_max * (ta + td) / 2) / v_max
    total = ta + tc + td
    if t <= 0:
        return 0.0, 0.0
    if t < ta:
        return 0.5 * accel * t * t, accel * t
    if t < ta + tc:
        return 0.5 * accel * ta * ta + v_max * (t - ta), v_max
    if t < total:
        r = total - t
        return distance - 0.5 * decel * r * r, decel * r
    return distance, 0.0


class PusherArm:
    """Joint control and sensing of the arm; it never decides when to push."""

    def __init__(self, client: PhysicsClient, urdf_file: str, push_x: float, *,
                 enforce_velocity_limit: bool = True) -> None:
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
        self.side = 1  # +1: paddle rests at +y; each sweep flips it
        self.rest_offset = 0.05
        self.omega = VELOCITY_LIMIT
        self._pan_target = 0.0
        #: a planned sweep under way: (start ns, start angle, signed distance, speed)
        self._profile: tuple[int, float, float, float] | None = None

    # -- geometry -------------------------------------------------------------------
    def _solve_push_pose(self, push_x: float) -> np.ndarray:
        b = self.client.bullet
        for j, q in zip(self.joints, IK_SEED, strict=True):
            b.resetJointState(self.body, j, q)
        target = (push_x, 0.0, scene.FLANGE_Z)
        q = b.calculateInverseKinematics(self.body, self.flange_link, target, TOOL_DOWN,
                                         restPoses=list(IK_SEED), maxNumIterations=1000,
                                         residualThreshold=1e-10)
        q = np.array([(v + math.pi) % (2 * math.pi) - math.pi for v in q[:6]])
        err = np.abs(forward_kinematics(q)[:3, 3] - np.array(target)).max()
        if err > 1e-4:
            raise WorldError(f"the arm cannot reach the push point {target} (IK error {err:.2g} m)")
        return q

    def pan_for_offset(self, y: float) -> float:
        """Pan angle that puts the paddle at lateral offset ``y`` (m) on the push circle."""
        return float(self.centre_pose[0] + math.atan2(y, self.push_radius))

    # -- commands -------------------------------------------------------------------
    def place_at_rest(self, side: int, rest_offset: float, command_hold: bool = True) -> None:
        """Put the arm in the rest pose on ``side`` at zero velocity, motors holding it.

        ``command_hold=False`` skips re-commanding the five joints that only ever hold the
        push pose (their commands persist; they must be issued after a snapshot restore).
        """
        b = self.client.bullet
        self.side = side
        self.rest_offset = rest_offset
        q = self.centre_pose.copy()
        q[0] = self.pan_for_offset(side * rest_offset)
        self.set_joint_state(tuple(float(v) for v in q), (0.0,) * 6)
        self._pan_target = float(q[0])
        self._profile = None
        if command_hold:
            b.setJointMotorControlArray(self.body, self.joints, b.POSITION_CONTROL,
                                        targetPositions=list(q), forces=list(EFFORT_LIMITS),
                                        positionGains=[HOLD_GAIN] * 6)
        self._command_pan(q[0], VELOCITY_LIMIT)

    def _command_pan(self, target: float, max_velocity: float) -> None:
        self._pan_target = target
        self.client.motor(self.body, self.joints[0], pybullet.POSITION_CONTROL,
                          targetPosition=target, force=EFFORT_LIMITS[0],
                          maxVelocity=max_velocity, positionGain=PAN_GAIN)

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
        q0 = self.client.joint_states(self.body, self.joints[:1])[0][0]
        self._pan_target = goal
        self._profile = (t_ns, q0, goal - q0, omega)

    def track(self, t_ns: int) -> None:
        """Command the planned sweep's reference at ``t_ns`` (the end of the next step)."""
        if self._profile is None:
            return
        t0, q0, dist, omega = self._profile
        q, qd = trapezoid(abs(dist), omega, SWEEP_ACCEL, SWEEP_DECEL, (t_ns - t0) / 1e9)
        sign = 1.0 if dist >= 0 else -1.0
        if q >= abs(dist):
            self._profile = None
        self.client.motor(self.body, self.joints[0], pybullet.POSITION_CONTROL,
                          targetPosition=q0 + sign * q, targetVelocity=sign * qd,
                          force=EFFORT_LIMITS[0], maxVelocity=VELOCITY_LIMIT,
                          positionGain=TRACK_POSITION_GAIN, velocityGain=TRACK_VELOCITY_GAIN)

    def set_joint_state(self, q: tuple[float, ...], qd: tuple[float, ...]) -> None:
        """Set every joint's position and velocity (motor commands unchanged)."""
        self.client.reset_joints(self.body, self.joints, [[a] for a in q], [[v] for v in qd])

    def move_rest(self, rest_offset: float) -> None:
        """Move (really, at joint speed) to a new rest offset on the current side."""
        self.rest_offset = rest_offset
        self._command_pan(self.pan_for_offset(self.side * rest_offset), VELOCITY_LIMIT)

    # -- sensing ----------------------------------------------------------------------
    def pusher_position(self) -> tuple[float, float, float]:
        return self.client.link_state(self.body, self.pusher_link)[0]

    def joint_state(self) -> tuple[tuple[str, ...], list[float], list[float], list[float]]:
        states = self.client.joint_states(self.body, self.joints)
        return (JOINT_NAMES, [s[0] for s in states], [s[1] for s in states],
                [s[3] for s in states])

    def settled(self, tol_rad: float = 1e-3, tol_rad_s: float = 1e-2) -> bool:
        """At rest on the pan target (every joint slower than ``tol_rad_s``)."""
        states = self.client.joint_states(self.body, self.joints)
        if abs(states[0][0] - self._pan_target) > tol_rad:
            return False
        return all(abs(s[1]) < tol_rad_s for s in states)

    def contact(self, body: int) -> int:
        """How the pusher pressed on ``body`` in the last step: ``NONE``, ``SIDE`` or ``FACE``.

        A contact presses when it penetrates or carries a normal force. It is a ``FACE``
        contact (the one the paddle's force sensor measures) when its normal lies within 27
        degrees (atan(1/FACE_RATIO)) of the sweep direction (the paddle's y axis); a cube
        that runs into the paddle's narrow side along the belt is a ``SIDE`` contact.
        """
        points = self.client.contact_points(self.body, body, self.pusher_link)
        if not points:
            return NONE
        kind = NONE
        for c in points:
            if c[8] <= 0.0 or c[9] > 0.0:
                nx, ny = c[7][0], c[7][1]
                if abs(ny) >= FACE_RATIO * abs(nx):
                    return FACE
                kind = SIDE
        return kind
