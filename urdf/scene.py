"""Dimensions of the conveyor scene, shared by the URDF generator and the PyBullet world.

World frame: z up, the table top at z = 0, the robot's DH base frame at the origin. The belt
is *radial* to the robot: it runs along +x, so a shoulder-pan sweep moves the pusher across
it (tangentially, along y). Belt position ``p`` (in spaces) is at
``x = BELT_START_X + p * SPACE_M``; the belt's top surface is at ``z = BELT_TOP_Z``.

Why the pusher is ``PUSHER_WIDTH`` wide along the belt, and where it crosses: a block is "in"
C_a when its centre is in a one-space interval at the PushArm midpoint. The paddle's face
(normal along the sweep) meets a cube's side when their footprints overlap along the belt,
i.e. when ``|x_cube - x_paddle| < (CUBE_SIZE + PUSHER_WIDTH) / 2`` = half a space at that
instant. The face meets the cube half a crossing time, ``(CUBE_SIZE + PUSHER_THICKNESS) / (2
v_pusher)``, before the paddle's centre crosses the belt's centreline (the midpoint), when the
cube is ``PUSH_LEAD_M`` upstream of its midpoint place; so the paddle crosses the belt that
much upstream of C_a's centre. ``PUSH_LEAD_M`` is computed for a sweep speed proportional to the
belt speed (pi rad/s at ``SWEEP_REFERENCE_SPEED``), which would keep it constant; the push
controller sweeps at full speed instead (a harder push, a shorter crossing) and shifts the
crossing instant by ``T/2 - PUSH_LEAD_M / v_belt`` to compensate
(``bullet_sim.clock.WorldClock.push``). A cube just upstream of the window runs into the
paddle's narrow side instead of being met by its face: it is bumped, not pushed, and the
face-contact sensor does not report it (see ``bullet_sim.arm.PusherArm.face_contact``).
"""

from __future__ import annotations

import math

SPACE_M = 0.05  # metres per belt space the geometry is designed for (ConveyorConfig default)
CUBE_SIZE = 0.025  # cube edge, m
CUBE_MASS = 0.03  # kg (a 25 mm wooden cube is ~10 g; a little heavier for a clear push)
BELT_WIDTH = 0.05
BELT_THICKNESS = 0.01
BELT_UPSTREAM_MARGIN = 0.03  # belt surface before position 0, so a new cube is supported
BELT_TOP_Z = 0.05
BELT_START_X = 0.25
ARM_ZONE_CENTRE = 6.0  # spaces (centre of the default C_a = [5.5, 6.5))
SWEEP_REFERENCE_SPEED = 13.2  # belt speed (spaces/s) at which the pan sweeps at pi rad/s
PUSHER_THICKNESS = 0.004  # along the sweep (y)
_NOMINAL_RADIUS = BELT_START_X + ARM_ZONE_CENTRE * SPACE_M
BELT_TO_PUSHER_SPEED = SWEEP_REFERENCE_SPEED * SPACE_M / (math.pi * _NOMINAL_RADIUS)
#: how far upstream of C_a's centre the paddle crosses the belt: the face meets a cube half a
#: crossing time before the midpoint, when the cube is this much upstream of its midpoint place
PUSH_LEAD_M = BELT_TO_PUSHER_SPEED * (CUBE_SIZE + PUSHER_THICKNESS) / 2
PUSHER_LENGTH = 0.06  # along the tool axis (down in the push pose)
PUSHER_CLEARANCE = 0.003  # gap between the pusher's lower edge and the belt surface
PUSHER_MASS = 0.15
#: face contact iff |x_cube - x_paddle| < one space / 2, plus what discrete contact detection
#: loses at the corners (measured at 240 Hz: 2.2 mm makes the window one space wide)
PUSHER_WIDTH = SPACE_M - CUBE_SIZE + 0.0004
FLANGE_Z = BELT_TOP_Z + PUSHER_CLEARANCE + PUSHER_LENGTH  # flange height in the push pose
BIN_LENGTH = 0.12  # the bin after the belt's end, along x
BIN_DEPTH = 0.04
CAMERA_HEIGHT = 0.25  # above the belt surface, looking straight down at C_c
#: the table under the scene: its top is the world's z = 0 (the robot's base and the
#: conveyor's legs stand on it; pushed cubes fall onto it), from behind the robot to past the
#: bin, and wide enough for a cube pushed off the belt at full sweep speed to land on it
TABLE_THICKNESS = 0.03
TABLE_X = (-0.3, 0.9)
TABLE_HALF_WIDTH = 0.5
