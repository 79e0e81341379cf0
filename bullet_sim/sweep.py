"""Sweep planning and calibration: how fast the paddle sweeps, where it rests, when it starts.

Apart from the task because none of it depends on the cubes or on a run: a plan depends only
on the belt speed, the arm's push radius and the time step, so it is computed once per belt
speed, and its approach (integrated in a private client holding only the arm) once per
process. ``BulletConveyor`` asks a :class:`SweepPlanner` for the plan of the current belt
speed and times each PushArm from it. See ``docs/bullet.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from bullet_sim.arm import (
    SETTLE_TOL_RAD,
    SETTLE_TOL_RAD_S,
    PusherArm,
)
from bullet_sim.client import PhysicsClient
from bullet_sim.errors import WorldError
from tasks.base import NS_PER_S
from urdf import scene
from urdf.ur5 import VELOCITY_LIMIT

REST_CLEARANCE = 0.003  # paddle face to cube face at rest, m
REST_ACCEL_ALLOWANCE = 0.032  # extra rest offset at full sweep speed (to reach it), m
#: the same for a planned sweep: omega^2 R / (2 SWEEP_ACCEL) = 30 mm to reach pi rad/s, plus
#: 4 mm at full speed before the face can meet a cube
PLANNED_ACCEL_ALLOWANCE = 0.032
#: legacy only (``Fidelity(contact_landing=False)``): the paddle crosses the centreline this
#: much after the midpoint, measured at 240 Hz to centre the window on C_a there; a
#: discretization lag of the step, wrong at other steps. With the contact landing there is
#: no lag to compensate and no delay.
CROSSING_DELAY_NS = 3_950_000
#: a replayed approach stops one step of paddle travel plus this (m) before the paddle's face
#: could meet a riding cube
REPLAY_CLEARANCE = 0.002
#: a push is decided once the paddle's centre is this much past the cubes' strip
DECIDED_CLEARANCE = 0.002


@dataclass(frozen=True)
class Approach:
    """A sweep from rest, integrated once in a private client holding only the arm."""

    lead_ns: int  # sweep start to the paddle crossing the belt centreline
    replay_steps: int  # steps before the paddle can come near any riding cube
    q: tuple[float, ...]  # joint positions after ``replay_steps`` steps
    qd: tuple[float, ...]  # joint velocities then
    #: joint states (position, velocity, effort) after 0 .. replay_steps steps, for the
    #: joint-state samples of a replayed approach
    states: tuple[tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]], ...] = ()
    #: sweep start to the paddle's face reaching the strip of the riding cubes' near faces
    arrival_ns: int = 0
    arrival_x: float = 0.0  # world x of the paddle's centre then, m
    #: the step after which a free sweep's push is decided (the paddle past the cubes), and
    #: the joint states (position, velocity, effort) from then until it is settled at rest:
    #: a sweep that met nothing, in that exact state then, brakes along them
    brake_k: int = 0
    brake: tuple[tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]], ...] = ()
    #: the instants of ``brake``'s states after the sweep's start, ns (steps of the time step,
    #: except the one that lands on the profile's end)
    brake_t: tuple[int, ...] = ()


@dataclass
class SweepPlan:
    """How the arm pushes at one belt speed: pan speed, rest offset, approach by side."""

    omega: float
    rest_offset: float
    approach: dict[int, Approach] = field(default_factory=dict)  # by the side it starts on


_APPROACH_CACHE: dict[tuple[float, float, float, int, int, bool, bool], Approach] = {}


def sweep_speed(belt_speed: float) -> float:
    """Pan speed (rad/s) at a belt speed: the joint's limit (pi rad/s) at every belt speed,
    a harder push and a shorter crossing than a sweep proportional to the belt speed, which
    ``PUSH_LEAD_M`` assumes (see :mod:`urdf.scene`; :func:`lead_correction_ns` shifts the
    crossing for the difference)."""
    return VELOCITY_LIMIT


def rest_offset(omega: float, planned: bool = True) -> float:
    """Lateral rest offset of the paddle: clear of the cubes, with room to reach ``omega``.

    The room costs time after the push: from the face reaching the cubes at the PushArm's
    midpoint the arm needs ~57 ms to stop on the other side, so under 0.1 s actions it is
    still braking for ~7-11 ms into the next action (docs/bullet.md, "A real stop"). A nearer
    rest would stop in time but push slower, and glancing cubes would not leave the belt
    within the PushArm (measured there)."""
    allowance = PLANNED_ACCEL_ALLOWANCE if planned else REST_ACCEL_ALLOWANCE
    return (
        scene.CUBE_SIZE / 2
        + scene.PUSHER_THICKNESS / 2
        + REST_CLEARANCE
        + allowance * (omega / VELOCITY_LIMIT) ** 2
    )


def _joint_tuple(states) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
    return (tuple(s[0] for s in states), tuple(s[1] for s in states), tuple(s[3] for s in states))


def calibrate(
    arm_urdf: str,
    push_radius: float,
    omega: float,
    offset: float,
    side: int,
    dt_ns: int,
    velocity_limit: bool = True,
    planned: bool = True,
) -> Approach:
    """Integrate a sweep from rest on ``side`` in a private client holding only the arm
    (identical dynamics, nothing to disturb it); cached per process.

    It gives the time from the sweep's start to the paddle crossing the belt centreline,
    and the arm's state at the last step before the paddle comes within one step's
    travel plus ``REPLAY_CLEARANCE`` of a riding cube's side: a sweep that starts from rest in a
    quiescent world resumes from that state (the same integration, not repeated).
    """
    key = (omega, offset, push_radius, side, dt_ns, velocity_limit, planned)
    if key in _APPROACH_CACHE:
        return _APPROACH_CACHE[key]
    probe = PhysicsClient(dt_ns / NS_PER_S)
    step_travel = omega * push_radius * dt_ns / NS_PER_S
    clear = (scene.CUBE_SIZE + scene.PUSHER_THICKNESS) / 2 + step_travel + REPLAY_CLEARANCE
    try:
        arm = PusherArm(probe, arm_urdf, push_radius, enforce_velocity_limit=velocity_limit)
        arm.place_at_rest(side, offset)
        arm.start_sweep(omega, offset, 0 if planned else None)
        x_prev, y_prev = arm.pusher_position()[:2]
        vx_prev = vy_prev = 0.0
        half = (scene.CUBE_SIZE + scene.PUSHER_THICKNESS) / 2
        arrival: tuple[int, float] | None = None
        states = probe.joint_states(arm.body, arm.joints)
        trajectory = [_joint_tuple(states)]
        replay = (0, tuple(s[0] for s in states), tuple(s[1] for s in states))
        for k in range(1, 200):
            arm.track(k * dt_ns, (k - 1) * dt_ns)
            probe.step()
            x, y = arm.pusher_position()[:2]
            vx, vy = probe.link_state(arm.body, arm.pusher_link, 1, 1)[6][:2]
            states = probe.joint_states(arm.body, arm.joints)
            trajectory.append(_joint_tuple(states))
            if arrival is None and y * side <= half:  # the face reached the strip in step k
                dt = dt_ns / NS_PER_S
                f = _crossing_fraction(
                    y_prev * side - half, y * side - half, vy_prev * side, vy * side, dt
                )
                # where the paddle is then, on the same interpolant (the arc moves it along
                # the belt within the step: the step's end is up to 0.5 mm off at 240 Hz)
                arrival = (round((k - 1 + f) * dt_ns), _hermite(x_prev, x, vx_prev, vx, dt, f))
            x_prev, vx_prev, vy_prev = x, vx, vy
            if y * side >= clear:
                replay = (k, tuple(s[0] for s in states), tuple(s[1] for s in states))
            if y * side <= 0:  # crossed y = 0 during step k
                frac = y_prev / (y_prev - y)
                lead = round((k - 1 + frac) * dt_ns)
                break
            y_prev = y
        else:
            raise WorldError(f"the paddle never crossed the belt at {omega:.2f} rad/s")
        # the rest of the free sweep, by the world's rules: the push is decided once the
        # paddle is 2 mm past the cubes' strip, then the arm brakes until it is settled
        brake_k = brake_end = 0
        t = k * dt_ns
        times = [i * dt_ns for i in range(k + 1)]
        for k in range(k + 1, 400):  # noqa: B020 (it continues the count)
            h = step_length(t, dt_ns, arm.profile_end_ns())
            arm.track(t + h, t)
            arm.hold_for_step(h / NS_PER_S)
            if h == dt_ns:
                probe.step()
            else:
                probe.step_for(h / NS_PER_S)
            t += h
            times.append(t)
            states = probe.joint_states(arm.body, arm.joints)
            trajectory.append(_joint_tuple(states))
            if not brake_k:
                if -side * arm.pusher_position()[1] >= half + DECIDED_CLEARANCE:
                    brake_k = k
            elif arm.settled(SETTLE_TOL_RAD, SETTLE_TOL_RAD_S):
                brake_end = k
                break
    finally:
        probe.close()
    assert arrival is not None
    approach = Approach(
        lead,
        *replay,
        states=tuple(trajectory[: replay[0] + 1]),
        brake_k=brake_k,
        brake=tuple(trajectory[brake_k : brake_end + 1]),
        brake_t=tuple(times[brake_k : brake_end + 1]),
        arrival_ns=arrival[0],
        arrival_x=arrival[1],
    )
    _APPROACH_CACHE[key] = approach
    return approach


def step_length(t_ns: int, dt_ns: int, profile_end_ns: int | None) -> int:
    """The next step from ``t_ns``: the time step, or shorter so that it ends on the planned
    sweep's profile end. The joint tracks the profile exactly, so it is on its goal then, and
    the next step brings its velocity to zero: the arm is at rest one step after its profile
    ends, at any step size, instead of up to two steps later."""
    if profile_end_ns is not None and 1000 <= profile_end_ns - t_ns < dt_ns:
        return profile_end_ns - t_ns
    return dt_ns


def _hermite(p0: float, p1: float, v0: float, v1: float, dt: float, f: float) -> float:
    """The cubic Hermite interpolant of a step's end values ``p0``, ``p1`` and their rates
    ``v0``, ``v1`` at the fraction ``f`` of the step (of ``dt`` seconds)."""
    h00, h10 = 2 * f**3 - 3 * f**2 + 1, f**3 - 2 * f**2 + f
    h01, h11 = -2 * f**3 + 3 * f**2, f**3 - f**2
    return h00 * p0 + h10 * dt * v0 + h01 * p1 + h11 * dt * v1


def _crossing_fraction(g0: float, g1: float, v0: float, v1: float, dt: float) -> float:
    """Where in a step a gap goes from ``g0`` > 0 to ``g1`` <= 0, as a fraction of it: the
    root of the cubic Hermite interpolant of the gap and its rate (``v0``, ``v1``), found by
    bisection. (Linear interpolation is off by a*dt^2/8 while the paddle still accelerates.)"""
    lo, hi = 0.0, 1.0
    for _ in range(40):
        mid = (lo + hi) / 2
        if _hermite(g0, g1, v0, v1, dt, mid) > 0:
            lo = mid
        else:
            hi = mid
    return (lo + hi) / 2


def crossing_delay_ns(landing: bool = True) -> int:
    """The crossing's delay after the midpoint: none when a step lands on the face's arrival
    at the cubes (``Fidelity.contact_landing``), else the 240 Hz figure ``CROSSING_DELAY_NS``."""
    return 0 if landing else CROSSING_DELAY_NS


def lead_correction_ns(omega: float, push_radius: float, belt_v: float) -> int:
    """Shift of the crossing when the sweep is faster than the belt-scaled one: the face
    then meets a cube less than ``PUSH_LEAD_M`` upstream of its midpoint place, so the
    paddle must cross earlier (a negative shift). ``belt_v`` is the belt speed in m/s."""
    half_crossing = (scene.CUBE_SIZE + scene.PUSHER_THICKNESS) / (2 * omega * push_radius)
    return round((half_crossing - scene.PUSH_LEAD_M / belt_v) * NS_PER_S)


class SweepPlanner:
    """The sweep plans of one arm at one time step, by belt speed (kept for the world's
    life: a plan does not change between runs).

    Args:
        arm_urdf: the arm's URDF file (loaded into the private calibration client).
        push_radius: the arm's push radius, m (:attr:`PusherArm.push_radius`).
        dt_ns: the physics time step.
        velocity_limit: the arm's joints are clamped to their velocity limit (as in the world).
        planned: sweeps follow a planned trapezoidal profile (:meth:`PusherArm.start_sweep`).
    """

    def __init__(
        self,
        arm_urdf: str,
        push_radius: float,
        dt_ns: int,
        velocity_limit: bool = True,
        planned: bool = True,
    ) -> None:
        self.arm_urdf = arm_urdf
        self.velocity_limit = velocity_limit
        self.planned = planned
        self.push_radius = push_radius
        self.dt_ns = dt_ns
        self._plans: dict[float, SweepPlan] = {}

    def plan(self, belt_speed: float, push_duration_ns: int) -> SweepPlan:
        """The plan for ``belt_speed``; refuses one whose approach takes more than half of a
        PushArm of ``push_duration_ns`` (the paddle could not reach the belt in time)."""
        plan = self._plans.get(belt_speed)
        if plan is None:
            omega = sweep_speed(belt_speed)
            plan = SweepPlan(omega, rest_offset(omega, self.planned))
            for side in (1, -1):
                plan.approach[side] = calibrate(
                    self.arm_urdf,
                    self.push_radius,
                    plan.omega,
                    plan.rest_offset,
                    side,
                    self.dt_ns,
                    self.velocity_limit,
                    self.planned,
                )
            half = push_duration_ns // 2
            lead = max(a.lead_ns for a in plan.approach.values())
            if lead > half:
                raise WorldError(
                    f"the arm needs {lead / 1e6:.1f} ms from rest to the "
                    f"belt centre at {omega:.2f} rad/s, more than half the PushArm duration "
                    f"({half / 1e6:.1f} ms)"
                )
            self._plans[belt_speed] = plan
        return plan
