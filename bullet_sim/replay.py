"""Sweeps replayed from their one-time integration instead of integrated again.

A sweep that starts in a quiescent world moves the arm alone until the paddle nears the
cubes, and one that met nothing brakes alone: the same dynamics every time, integrated once
by :func:`bullet_sim.sweep.calibrate`. The approach is resumed from its recorded end state;
the braking is followed state by state (the arm takes each recorded state only when something
needs it: :meth:`SweepReplay.materialize`). Apart from the clock (:mod:`bullet_sim.clock`)
because it is the one place where the physics is skipped rather than stepped.
"""

from __future__ import annotations

import bisect
from typing import Any

from bullet_sim.arm import PusherArm
from bullet_sim.client import PhysicsClient
from bullet_sim.joints import JointSampler
from urdf.ur5 import JOINT_NAMES

#: a free sweep brakes along its one-time integration if its state when its push is decided
#: is within this of the integration's (rad; 10x in rad/s). Bit for bit they differ by up to
#: 1.5e-4 rad: PyBullet solves the arm in one batch with the belt's and cubes' contacts, so
#: their presence perturbs the arm's last digits (``tests/test_bullet_physics.py`` compares
#: replayed and integrated braking)
BRAKE_MATCH_RAD = 2e-4


class SweepReplay:
    """The free sweep under way (a candidate for its braking's replay) and the braking
    replay under way, of one world."""

    def __init__(self, client: PhysicsClient, arm: PusherArm, sampler: JointSampler) -> None:
        self.client, self.arm, self.sampler = client, arm, sampler
        self.reset()

    def reset(self) -> None:
        self.free_sweep: tuple[int, Any] | None = None  # (start, approach) of a free sweep
        self.brake: tuple[int, Any] | None = None  # (start, approach) of a braking replay

    def resume_approach(self, start_ns: int, approach: Any, dt_ns: int) -> int:
        """Resume the pre-integrated approach of a sweep started at ``start_ns`` (nothing is
        near the paddle yet); returns the instant the arm is at now."""
        self.sampler.along_steps(start_ns, dt_ns, approach.states)
        self.arm.set_joint_state(approach.q, approach.qd)
        return start_ns + approach.replay_steps * dt_ns

    def start_brake(self, t_ns: int) -> None:
        """A sweep that met nothing and is (within ``BRAKE_MATCH_RAD``) in the state its
        one-time integration had when its push was decided brakes along that integration
        (the arm alone moves, touching nothing: the same dynamics); else it is integrated."""
        if self.free_sweep is None:
            return
        start, approach = self.free_sweep
        self.free_sweep = None
        if not approach.brake or t_ns != start + approach.brake_t[0]:
            return
        states = self.arm.raw_joint_states()  # (often read already for the samples)
        q0, qd0, _ = approach.brake[0]
        if (
            max(abs(s[0] - q) for s, q in zip(states, q0, strict=True)) <= BRAKE_MATCH_RAD
            and max(abs(s[1] - v) for s, v in zip(states, qd0, strict=True)) <= 10 * BRAKE_MATCH_RAD
        ):
            self.brake = (start, approach)

    def follow_brake(self, t_target: int) -> tuple[int, bool]:
        """Follow the recorded braking up to ``t_target`` (samples included); returns the
        instant of the recorded state reached and whether the braking has ended (the arm is
        then at rest, in its rest pose)."""
        start, approach = self.brake  # type: ignore[misc]
        states, times = approach.brake, approach.brake_t
        end = start + times[-1]
        self.sampler.along_times(start, times, states, min(t_target, end))
        if t_target >= end:
            self.arm.set_joint_state(*states[-1][:2])
            self.brake = None
            self.arm.place_at_rest(self.arm.side, self.arm.rest_offset, command_hold=False)
            return end, True
        return start + times[bisect.bisect_right(times, t_target - start) - 1], False

    def _brake_state(self, t_ns: int) -> tuple:
        """The recorded braking's state at ``t_ns`` (position, velocity, effort)."""
        start, approach = self.brake  # type: ignore[misc]
        return approach.brake[approach.brake_t.index(t_ns - start)]

    def materialize(self, t_ns: int) -> None:
        """Leave a braking replay where it is: the arm takes its recorded state at ``t_ns``."""
        if self.brake is None:
            return
        q, qd, _ = self._brake_state(t_ns)
        self.arm.set_joint_state(q, qd)
        self.brake = None

    def arm_state(self, t_ns: int) -> tuple:
        """(names, position, velocity, effort) of the arm at ``t_ns`` (a braking replay's
        included)."""
        if self.brake is None:
            return self.arm.joint_state()
        q, qd, tau = self._brake_state(t_ns)
        return (JOINT_NAMES, list(q), list(qd), list(tau))
