"""Cube bookkeeping: which body is which lattice block, and where each one is in its life.

Apart from the task because it is the one place that maps the reference's block lattice
(:class:`tasks.conveyor.BeltKinematics`) onto PyBullet bodies, and it decides every block's
fate (pushed or missed) once. A cube is in one of four states:

* **parked**: in the pool, static, far below the scene;
* **riding**: carried kinematically by the belt at its lattice place (plus an offset if a bump
  displaced it), static unless it is near the arm while the arm moves (*dynamic*);
* **free**: released to full dynamics after the paddle pressed on it (touched with its face,
  or bumped by its side);
* **falling**: off the belt over a side (resolved: pushed or missed), under full dynamics
  until it lands on the table under the scene (or ``FALL_TIMEOUT_NS`` has passed);
* **resolved**: off the belt, then parked again for reuse (a cube that drops off the belt's
  end into the bin is parked at once).

One rule decides a block's fate (``one_push_rule``, the default): a block is **pushed** (counted
and paid +1 in that PushArm) if and only if the paddle's face met it during a PushArm and it
left the belt *over a side* (centre beyond the belt's edge by half a cube, or below the belt's
surface) before that PushArm ended. Every other way off the belt is a **miss**: over the
belt's end (into the bin), or over a side after the PushArm that touched it has ended (the push
is closed at the action's end, :meth:`CubeLedger.close_push`), or never touched. The reference
pays a push at the PushArm too, so the two backends count the same things.
(Before this rule, a touched cube over the belt's end during its PushArm counted as pushed, and
one still on the belt when its PushArm ended was pushed or missed depending on the next action.)

``BulletConveyor`` drives the ledger each physics step and reads the counts for ``stats()``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from bullet_sim.arm import FACE
from bullet_sim.client import PhysicsClient
from tasks.conveyor import BeltKinematics, ConveyorConfig
from urdf import scene

PARK_Z = -2.0  # where collected cubes wait, far below everything
#: a cube's friction coefficient (PyBullet multiplies it with the other body's: see
#: ``BELT_FRICTION`` in :mod:`bullet_sim.world`)
CUBE_FRICTION = 0.6
#: collision filter groups: in this scene everything collides only with cubes
GROUP_CUBES, GROUP_BELT, GROUP_STAND, GROUP_PUSHER = 1, 2, 4, 8
#: a cube that left the belt over a side is collected once it touches the table, or this long
#: after it left (it fell off the table)
FALL_TIMEOUT_NS = 500_000_000
_UPRIGHT = (0.0, 0.0, 0.0, 1.0)
_ZERO = (0.0, 0.0, 0.0)
RECAPTURE_SPEED_TOL = 2e-3  # m/s: a bumped cube this close to belt speed rides it again


@dataclass
class FreeCube:
    """A cube under full dynamics after the paddle met it."""

    block: int  # lattice index
    touched_in: int = -1  # push number in which the paddle's face met it
    bumped_in: int = -1  # push number in which it first met the paddle's side instead


class CubeLedger:
    """The cube bodies of one world and the state of every block on the belt.

    Args:
        client: the world's physics client.
        cube_file: the cube's URDF file.
    """

    def __init__(self, client: PhysicsClient, cube_file: str, one_push_rule: bool = True) -> None:
        self.client = client
        self.one_push_rule = one_push_rule
        self.events: list[tuple[int, int, str, float]] | None = None  # see reset()
        self.cube_file = cube_file
        self.bodies: list[int] = []  # every cube body, in creation order
        #: the inputs of the last placement of every riding cube, and the client's write count
        #: just after it (:meth:`pin_carried`)
        self._placed: tuple[tuple, int] | None = None
        self.table: int | None = None  # the table cubes fall onto (None: parked at once)
        #: (body, link) of the belt's moving surface: a static cube is out of its contacts
        self.belt_surface: tuple[int, int] | None = None

    # -- bodies -----------------------------------------------------------------------
    def new_body(self) -> int:
        """Load one more cube, parked and static."""
        i = len(self.bodies)
        body = self.client.load_urdf(self.cube_file, (-1.0 - 0.1 * i, 0.0, PARK_Z), maximal=True)
        b = self.client.bullet
        b.changeDynamics(
            body, -1, lateralFriction=CUBE_FRICTION, mass=0.0, linearDamping=0.0, angularDamping=0.0
        )  # parked: static
        b.setCollisionFilterGroupMask(
            body, -1, GROUP_CUBES, GROUP_CUBES | GROUP_BELT | GROUP_STAND | GROUP_PUSHER
        )
        if self.belt_surface is not None:
            b.setCollisionFilterPair(body, self.belt_surface[0], -1, self.belt_surface[1], 0)
        self.bodies.append(body)
        return body

    def set_mass(self, body: int, mass: float) -> None:
        """Make a cube static (mass 0) or simulated. A static cube rides the lattice, placed
        every step, so its contact pair with the belt's surface is filtered out (each such
        pair cost ~7 µs of solver work a step, docs/bullet.md "Speed"); it is switched back
        on while the cube is simulated."""
        self.client.change_dynamics(body, -1, mass=mass)
        if self.belt_surface is not None:
            belt, link = self.belt_surface
            self.client.bullet.setCollisionFilterPair(body, belt, -1, link, int(mass > 0.0))

    def remove_after(self, n: int) -> None:
        """Remove the bodies beyond the first ``n`` (a snapshot cannot restore them)."""
        while len(self.bodies) > n:
            self.client.remove_body(self.bodies.pop())

    def make_static(self) -> None:
        """Make every cube static (mass 0), as restoring a snapshot does not."""
        for body in self.bodies:
            self.set_mass(body, 0.0)

    def reset(self, cfg: ConveyorConfig, belt: BeltKinematics) -> None:
        """Start a run: every cube parked, no block entered yet.

        Only the geometry of ``cfg`` is kept (it does not change mid-run); the belt speed is
        read from ``belt`` whenever it is needed.
        """
        self.belt = belt
        self.belt_length = cfg.belt_length
        self.inter_block_distance = cfg.inter_block_distance
        self.space_length_m = cfg.space_length_m
        self.arm_zone = cfg.arm_zone
        self.pool = list(reversed(self.bodies))  # pop() gives the first cube first
        self.generation = {body: 0 for body in self.bodies}
        self.carried: dict[int, int] = {}  # lattice index -> body
        #: riding cubes that a bump displaced: lattice index -> (offset in spaces, orientation)
        self.offsets: dict[int, tuple[float, tuple[float, ...]]] = {}
        self._sync_until = -math.inf  # belt displacement of the next spawn or arrival
        self.dynamic: set[int] = set()  # riding cubes simulated (near the arm, while it moves)
        self.free: dict[int, FreeCube] = {}  # body -> state
        self.falling: dict[int, int] = {}  # body -> when it left the belt over a side, ns
        self._next_block = 0
        self._resolved: set[int] = set()
        self.push_count = 0
        self.push_open = False  # a PushArm is under way: its face contacts can push
        self.touched: set[int] = set()  # bodies the paddle's face met in this push
        self.blocks_pushed = 0
        self.blocks_missed = 0
        self._placed = None
        self.push_sense_ns = 0  # the midpoint of the PushArm under way (or the last)
        #: what happened to each block, if ``events`` was set to a list (None: not kept):
        #: (push number, block, event, its lattice place at that push's midpoint, spaces),
        #: the events ``face``, ``side`` (the paddle's first contact), ``face again`` (a free
        #: cube met by the face later), ``recaptured``, ``pushed``, ``missed``, ``off a side``,
        #: ``off the end``; what the convergence benchmark reads to explain a block whose fate
        #: depends on the rate
        self.events = None if self.events is None else []

    # -- riding cubes -------------------------------------------------------------------
    def riding_position(self, j: int, t_ns: int) -> float:
        """Belt position (spaces) of riding block ``j`` at ``t_ns``."""
        offset = self.offsets.get(j)
        return self.belt.block_position(j, t_ns) + (offset[0] if offset else 0.0)

    def riding_positions(self, t_ns: int) -> list[tuple[int, int, float]]:
        """(block, body, belt position in spaces) of every riding cube at ``t_ns``: what
        :meth:`riding_position` gives each, in one pass (the world asks every step)."""
        belt, offsets = self.belt, self.offsets
        d, ibd = belt.displacement(t_ns), belt.inter_block_distance
        out = []
        for j, body in self.carried.items():
            offset = offsets.get(j)
            out.append((j, body, d - j * ibd + (offset[0] if offset else 0.0)))
        return out

    def sync(self, t_ns: int) -> None:
        """Spawn the cubes the lattice says have entered; drop those at the belt's end."""
        belt = self.belt
        d = belt.displacement(t_ns)
        if d < self._sync_until:
            return  # no cube enters or reaches the end before the belt has moved that far
        while belt.block_position(self._next_block, t_ns) >= 0.0:
            j = self._next_block
            self._next_block += 1
            if belt.block_position(j, t_ns) >= self.belt_length:
                self._resolve(j, pushed=False)  # entered and left while no step looked
                continue
            body = self.pool.pop() if self.pool else self.new_body()
            self.generation[body] = self.generation.get(body, 0) + 1
            self.carried[j] = body  # static until it comes near the moving arm
        for j in [j for j in self.carried if self.riding_position(j, t_ns) >= self.belt_length]:
            body = self.carried.pop(j)
            self.offsets.pop(j, None)
            self.dynamic.discard(body)
            self._park(body)
            self._resolve(j, pushed=False)  # into the bin
        ibd = self.inter_block_distance
        ends = [j * ibd + self.belt_length - self.offsets.get(j, (0.0,))[0] for j in self.carried]
        self._sync_until = min([self._next_block * ibd, *ends])

    def pin_carried(self, t_ns: int, bodies: set[int] | None = None) -> None:
        """Place riding cubes (all, or those in ``bodies``) where the lattice puts them."""
        belt, speed = self.belt, self.belt.speed
        # the placement's every input: placing again with the same inputs, the physics untouched
        # since (the client's write count), would set the same poses (a no-op): only then it
        # is skipped
        placing = (
            t_ns,
            speed,
            belt.segment_start_ns,
            belt.segment_start_displacement,
            tuple(self.carried.items()),
            tuple(self.offsets.items()),
        )
        if bodies is None and self._placed == (placing, self.client.writes):
            return
        place = self.client.place
        velocity = (speed * self.space_length_m, 0.0, 0.0)
        z = scene.BELT_TOP_Z + scene.CUBE_SIZE / 2
        x0, space = scene.BELT_START_X, self.space_length_m
        offsets = self.offsets
        for j, body, position in self.riding_positions(t_ns):
            if bodies is None or body in bodies:
                orn = offsets[j][1] if j in offsets else _UPRIGHT
                place(body, (x0 + position * space, 0.0, z), orn, velocity, _ZERO)
        self._placed = (placing, self.client.writes) if bodies is None else None

    def update_dynamic(self, t_ns: int, sweeping: bool) -> None:
        """Riding cubes near C_a are simulated while the arm sweeps; the others are static
        bodies (mass 0) placed by the lattice: nothing can touch them, so nothing to solve."""
        if not sweeping and not self.dynamic:
            return
        lo, hi = self.arm_zone
        want = set()
        if sweeping:
            for _, body, position in self.riding_positions(t_ns):
                if lo - 1.5 <= position < hi + 1.0:
                    want.add(body)
        if want != self.dynamic:
            for body in want - self.dynamic:
                self.set_mass(body, scene.CUBE_MASS)
            for body in self.dynamic - want:
                if body in self.carried.values():
                    self.set_mass(body, 0.0)
            self.dynamic = want

    def dynamic_to_static(self) -> None:
        """Make the simulated riding cubes static again (the push is decided)."""
        for body in self.dynamic:
            self.set_mass(body, 0.0)
        self.dynamic = set()

    # -- pushes -------------------------------------------------------------------------
    def start_push(self, sense_ns: int = 0) -> None:
        """Number a new push (whose midpoint is ``sense_ns``); nothing touched in it yet."""
        self.push_sense_ns = sense_ns
        self.push_count += 1
        self.push_open = True
        self.touched = set()

    def close_push(self) -> None:
        """The PushArm has ended: its touched cubes still on the belt are not pushed (they
        stay free cubes: missed when they leave the belt, carried again if they ride it), and
        the paddle's face, still moving, can no longer push anything until the next one."""
        self.push_open = False
        for cube in self.free.values():
            if cube.touched_in == self.push_count:
                cube.touched_in = -1

    def push_pending(self) -> bool:
        """A cube the paddle's face met in this push is still on the belt."""
        return self._open() and any(f.touched_in == self.push_count for f in self.free.values())

    def check_contacts(self, contact: Callable[[int], int]) -> None:
        """Release every cube the paddle pressed on in the last step to full dynamics.

        ``contact(body)`` is the kind of paddle contact (:meth:`PusherArm.contact`).
        """
        for j, body in list(self.carried.items()):
            if body in self.dynamic:
                kind = contact(body)
                if kind:
                    del self.carried[j]
                    self.offsets.pop(j, None)
                    self._sync_until = -math.inf
                    self.dynamic.discard(body)
                    if kind == FACE and self._open():
                        self.free[body] = FreeCube(j, touched_in=self.push_count)
                        self.touched.add(body)
                        self._event(j, "face")
                    else:  # it ran into the paddle's side: bumped, and not pushed this time
                        self.free[body] = FreeCube(j, bumped_in=self.push_count)
                        self._event(j, "side")
        for body, cube in self.free.items():
            if (
                body not in self.touched
                and cube.bumped_in != self.push_count
                and self._open()
                and contact(body) == FACE
            ):
                cube.touched_in = self.push_count
                self.touched.add(body)
                self._event(cube.block, "face again")

    def collect_pushed(self) -> int:
        """Cubes touched in this push that have left the belt: pushed, counted, collected;
        returns how many."""
        hits = 0
        if not self._open():
            return 0
        for body in [b for b, f in self.free.items() if f.touched_in == self.push_count]:
            pose = self.client.get_pose(body)
            if self._off_belt(pose):
                over_side = not self.one_push_rule or not self._beyond_end(pose)
                j = self.free.pop(body).block
                self._resolve(j, pushed=over_side)
                self._leave(body, over_side, j)
                hits += over_side
        return hits

    def check_falling(self, t_ns: int) -> None:
        """Collect the cubes that fell off the belt once they lie on the table."""
        contact, table = self.client.contact_points, self.table
        assert table is not None  # a cube falls only where there is a table (:meth:`_leave`)
        for body, since in list(self.falling.items()):
            if since < 0:
                self.falling[body] = t_ns  # the instant it left, now known
            elif contact(body, table) or t_ns - since >= FALL_TIMEOUT_NS:
                del self.falling[body]
                self._park(body)

    def check_free(self, t_ns: int, sweeping: bool) -> None:
        """Free cubes that left the belt without earning a reward are collected as missed;
        a bumped cube that rides the belt again is carried from where it is (at ``t_ns``).
        (Each cube's pose is read once: nothing moves it in between.)"""
        for body in [
            b
            for b, f in self.free.items()
            if f.touched_in != self.push_count or not sweeping or not self._open()
        ]:
            pose = self.client.get_pose(body)
            if self._off_belt(pose):
                j = self.free.pop(body).block
                self._resolve(j, pushed=False)
                self._leave(body, not self._beyond_end(pose), j)
            elif self._riding_again(body, pose):
                self._recapture(body, t_ns, pose)

    # -- internals ----------------------------------------------------------------------
    def _resolve(self, j: int, pushed: bool) -> None:
        if j in self._resolved:
            return
        self._resolved.add(j)
        self._event(j, "pushed" if pushed else "missed")
        if pushed:
            self.blocks_pushed += 1
        else:
            self.blocks_missed += 1

    def _leave(self, body: int, over_side: bool, j: int) -> None:
        """A resolved cube (block ``j``) off the belt: over a side it falls onto the table
        (collected when it lands); over the end, into the bin, it is collected at once."""
        self._event(j, "off a side" if over_side else "off the end")
        if over_side and self.table is not None:
            self.falling[body] = -1
        else:
            self._park(body)

    def _park(self, body: int) -> None:
        c = self.client
        self.set_mass(body, 0.0)
        i = self.bodies.index(body)
        c.set_pose(body, (-1.0 - 0.1 * i, 0.0, PARK_Z), (0, 0, 0, 1))
        c.set_velocity(body, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        self.pool.append(body)

    def _event(self, j: int, what: str) -> None:
        if self.events is not None:
            position = self.belt.block_position(j, self.push_sense_ns)
            self.events.append((self.push_count, j, what, position))

    def _open(self) -> bool:
        return self.push_open or not self.one_push_rule

    def _beyond_end(self, pose: tuple) -> bool:
        """A cube at ``pose`` (position, orientation) is past the belt's end."""
        x = pose[0][0]
        return x >= scene.BELT_START_X + self.belt_length * self.space_length_m

    def _off_belt(self, pose: tuple) -> bool:
        """A cube at ``pose`` (position, orientation) has left the belt."""
        (x, y, z), _ = pose
        beyond_end = x >= scene.BELT_START_X + self.belt_length * self.space_length_m
        beside = abs(y) > (scene.BELT_WIDTH + scene.CUBE_SIZE) / 2
        return beyond_end or beside or z < scene.BELT_TOP_Z - scene.CUBE_SIZE / 2

    def _riding_again(self, body: int, pose: tuple) -> bool:
        """A bumped cube (at ``pose``) that sits upright on the centre of the belt at belt
        speed rides it."""
        (x, y, z), orn = pose
        (vx, vy, vz), w = self.client.get_velocity(body)
        v = self.belt.speed * self.space_length_m
        rest_z = scene.BELT_TOP_Z + scene.CUBE_SIZE / 2
        return (
            abs(vx - v) < RECAPTURE_SPEED_TOL
            and abs(vy) < RECAPTURE_SPEED_TOL
            and abs(vz) < RECAPTURE_SPEED_TOL
            and max(map(abs, w)) < 0.05
            and abs(z - rest_z) < 5e-4
            and abs(y) < 1e-3
        )

    def _recapture(self, body: int, t_ns: int, pose: tuple) -> None:
        """Carry the cube kinematically again, from where it is (``pose``: offset from its
        lattice place) and as it is oriented."""
        cube = self.free.pop(body)
        self._event(cube.block, "recaptured")
        (x, _, _), orn = pose
        lattice = self.belt.block_position(cube.block, t_ns)
        self.offsets[cube.block] = (
            (x - scene.BELT_START_X) / self.space_length_m - lattice,
            tuple(orn),
        )
        self.carried[cube.block] = body
        self._sync_until = -math.inf
        self.set_mass(body, 0.0)
