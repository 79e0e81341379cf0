"""Where the paddle meets the cubes: the steps that land on the first touch, the sub-steps at
the paddle's edge, and when a push's outcome is known.

Apart from the clock (:mod:`bullet_sim.clock`, which takes the step lengths this module
asks for) because it is the one place that reasons about the paddle's and the cubes'
geometry; the cubes' fates are :mod:`bullet_sim.cubes`'.
"""

from __future__ import annotations

import math

from bullet_sim.arm import PusherArm
from bullet_sim.client import PhysicsClient
from bullet_sim.cubes import GROUP_CUBES, GROUP_PUSHER, CubeLedger
from bullet_sim.sweep import DECIDED_CLEARANCE
from tasks.base import NS_PER_S
from urdf import scene
from urdf.ur5 import VELOCITY_LIMIT

#: a step lands when the paddle's face is this deep inside the cubes' strip:
#: :meth:`PaddleContacts.landing_step`
LANDING_DEPTH_M = 3e-4
#: the closing steps end this far from the nearest cube (or nearer); the last lands from there
LANDING_GAP_M = 2e-5
MIN_STEP_NS = 1000  # the shortest landing step
MAX_LANDINGS = 30  # landing steps per sweep, at most
MIN_CLOSING_M_S = 1e-3  # the speed the landing step assumes, at least
#: sub-steps at the edge of the paddle (:meth:`PaddleContacts.at_edge`)
CONTACT_HZ = 3840
EDGE_BAND_M = 0.003
#: spare distance added to the bodies' bounding radii (:func:`reach_margin`)
REACH_SPARE_M = 0.01


def reach_margin(client: PhysicsClient, arm: PusherArm, cube: int) -> float:
    """The paddle's and a cube's bounding radii about the points the world reads for them
    (the paddle link's centre of mass, the cube's base position) plus ``REACH_SPARE_M``: a
    cube farther than this plus a step's reach from the paddle along the belt has no point
    within that reach, so :meth:`PaddleContacts.landing_step` need not ask (inf if the
    paddle's shape is not a box: then it asks about every cube)."""
    b = client.bullet
    shapes = b.getCollisionShapeData(arm.body, arm.pusher_link)
    if len(shapes) != 1 or shapes[0][2] != b.GEOM_BOX:
        return math.inf
    _, _, _, dims, _, frame_pos, _ = shapes[0]
    com = b.getDynamicsInfo(arm.body, arm.pusher_link)[3]
    r_paddle = math.hypot(*dims) / 2 + math.hypot(*frame_pos) + math.hypot(*com)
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


class PaddleContacts:
    """The paddle against the cubes of one world.

    Args:
        client, arm, cubes: the world's.
        space_length_m: metres per belt space.
        dt_ns, contact_dt_ns: the physics step and the edge sub-step.
    """

    def __init__(
        self,
        client: PhysicsClient,
        arm: PusherArm,
        cubes: CubeLedger,
        space_length_m: float,
        dt_ns: int,
        contact_dt_ns: int,
    ) -> None:
        self.client, self.arm, self.cubes = client, arm, cubes
        self.space_length_m = space_length_m
        self.dt_ns, self.contact_dt_ns = dt_ns, contact_dt_ns
        # the geometry's bounds, asked at every step of a sweep (computed once, the same
        # arithmetic): the paddle's centre this far from the centreline has its face past
        # the cubes' strip; one step's travel more from it, it cannot reach the strip in a
        # step; a cube's centre this far along the belt from the paddle's is at its edge
        self._strip_half = (scene.CUBE_SIZE + scene.PUSHER_THICKNESS) / 2
        step_travel = VELOCITY_LIMIT * arm.push_radius * dt_ns / NS_PER_S
        self._strip_reach = self._strip_half + step_travel
        self._decided_y = self._strip_half + DECIDED_CLEARANCE
        self._edge_reach = (scene.CUBE_SIZE + scene.PUSHER_WIDTH) / 2
        #: the bounding radii plus spare (:func:`reach_margin`)
        self.reach_margin = reach_margin(client, arm, cubes.bodies[0])
        self.reset()

    def reset(self) -> None:
        self.paddle_on = True  # the paddle is in the cubes' collision group
        self.landed = True  # this sweep's step has landed on the face's arrival at the cubes
        self.landings = 0

    def start_sweep(self, contact_landing: bool) -> None:
        """A sweep begins: with ``contact_landing`` its steps land on the first touch."""
        self.landed = not contact_landing
        self.landings = 0

    def landing_step(self, t_ns: int, belt_v: float) -> int | None:
        """The length of a step from ``t_ns`` that ends with the paddle's leading face just
        inside the strip of the belt's centreline where riding cubes have their near faces, if
        it can get there within the next step (None otherwise; ``belt_v``: belt speed, m/s).

        Bullet finds contacts between bodies that overlap at a step's start and separates them
        along the axis of least penetration. Stepping across the strip's edge, the face is up
        to one step's travel (7 mm at 240 Hz) inside a cube when the contact is found: a cube
        that overlaps the paddle along the belt by less than that is pushed along the belt, by
        the paddle's narrow side, instead of across it by its face, and the cubes have moved
        by up to one step of belt travel. Landing a step once the face is ``LANDING_DEPTH_M``
        inside the strip makes the contact the one of the first touch (face if the boxes
        overlap by more than that along the belt, side otherwise), whatever the time step.

        The closing steps assume the paddle's largest possible speed (the pan's velocity
        limit, which the solver enforces, plus the belt's), so they do not overshoot, until
        the face is within ``LANDING_GAP_M`` of a cube (three to six steps); the last one
        lands at the paddle's measured speed, so the face is ``LANDING_DEPTH_M`` deep. (When
        one step assumed the largest speed and landed, the depth lay between a third of it and
        all of it, depending on the rate, and with it the edges of the window of cubes the
        face pushes: `docs/bullet.md`, "Convergence with the time step".)
        """
        arm = self.arm
        if self.landings >= MAX_LANDINGS or arm.pusher_position()[1] * arm.side > self._strip_half:
            self.landed = True  # past the cubes' strip: nothing new to meet
            return None
        v_cap = 1.02 * VELOCITY_LIMIT * arm.push_radius + belt_v  # closing speed bound
        reach = v_cap * self.dt_ns / NS_PER_S
        closest = self.client.closest_points
        cubes = self.cubes
        t = t_ns
        cubes.sync(t)
        cubes.pin_carried(t)  # where the lattice puts them now
        # a cube whose centre is farther along the belt from the paddle's than the two boxes'
        # half-diagonals plus ``reach`` has no point within ``reach``: not asked
        x_p = arm.pusher_position()[0]
        far = reach + self.reach_margin
        x0, space = scene.BELT_START_X, self.space_length_m
        body_a, link = arm.body, arm.pusher_link
        gaps = []
        for _, body, position in cubes.riding_positions(t):
            if abs(x0 + position * space - x_p) <= far:
                gaps += [p[8] for p in closest(body_a, body, reach, link, -1)]
        apart = [d for d in gaps if d > 0.0]
        if not apart or min(gaps) <= 0.0:
            return None  # nothing within a step, or a contact already found at this start
        self.landings += 1
        gap = min(apart)
        if gap > LANDING_GAP_M:  # close in without overshooting
            return max(MIN_STEP_NS, int(gap / v_cap * NS_PER_S))
        # land at the paddle's speed now (over a step this short it hardly changes)
        v = abs(self.client.link_state(arm.body, arm.pusher_link, 1, 1)[6][1])
        return max(MIN_STEP_NS, int((gap + LANDING_DEPTH_M) / max(v, MIN_CLOSING_M_S) * NS_PER_S))

    def at_edge(self, t_ns: int) -> bool:
        """A cube meets the paddle's edge or narrow side while its face crosses the cubes'
        strip: a riding cube whose footprint along the belt overlaps the paddle's by less than
        ``EDGE_BAND_M`` or misses it by less than that, or a cube bumped in this push.

        Such corner and side impacts (a cube run into by the paddle's edge, spun, slowed) are
        the one place where the outcome depends on how finely the impact is integrated, so
        these steps are taken at ``contact_hz`` (sub-steps of the physics step).
        """
        if self.contact_dt_ns >= self.dt_ns:
            return False
        cubes = self.cubes
        x_p, y_p, _ = self.arm.pusher_position()
        if abs(y_p) > self._strip_reach:
            return False  # the paddle is not over the cubes' strip, nor one step from it
        if any(f.bumped_in == cubes.push_count for f in cubes.free.values()):
            return True
        reach = self._edge_reach
        x0, space = scene.BELT_START_X, self.space_length_m
        for _, _, position in cubes.riding_positions(t_ns):
            if abs(abs(x0 + position * space - x_p) - reach) < EDGE_BAND_M:
                return True
        return False

    def push_decided(self) -> bool:
        """The paddle is past the cubes' strip and every cube it met in this push has left
        the belt: the push's outcome is known."""
        y = self.arm.pusher_position()[1] * self.arm.side
        if y < self._decided_y:
            return False  # it may still meet a cube riding the centreline
        return not self.cubes.push_pending()

    def paddle_collides(self, on: bool) -> None:
        """Put the paddle in (or out of) the cubes' collision group."""
        if on != self.paddle_on:
            self.paddle_on = on
            self.client.bullet.setCollisionFilterGroupMask(
                self.arm.body,
                self.arm.pusher_link,
                GROUP_PUSHER if on else 0,
                GROUP_CUBES if on else 0,
            )
