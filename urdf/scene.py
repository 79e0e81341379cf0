"""Dimensions of the conveyor scene, shared by the URDF generator and the PyBullet world.

World frame: z up, the table top at z = 0, the robot's DH base frame at the origin. The belt
is *radial* to the robot: it runs along +x, so a shoulder-pan sweep moves the pusher across
it (tangentially, along y). Belt position ``p`` (in spaces) is at
``x = BELT_START_X + p * SPACE_M``; the belt's top surface is at ``z = BELT_TOP_Z``.

Why the pusher is ``PUSHER_WIDTH`` wide along the belt: a block is "in" C_a when its centre is
in a one-space interval at the PushArm midpoint, when the pusher crosses the belt centreline.
While the pusher crosses the cube's width (for ``(CUBE_SIZE + PUSHER_THICKNESS) / v_pusher``
seconds) the cube moves on by ``v_belt`` times that time, so the contact window measured at
the midpoint is ``CUBE_SIZE + PUSHER_WIDTH + (v_belt / v_pusher) * (CUBE_SIZE +
PUSHER_THICKNESS)``. The push controller scales the sweep speed with the belt speed (full joint
speed, pi rad/s, at ``SWEEP_REFERENCE_SPEED``), so ``v_belt / v_pusher`` is the constant
``BELT_TO_PUSHER_SPEED`` and the window is exactly one space.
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
PUSH_RADIUS = BELT_START_X + ARM_ZONE_CENTRE * SPACE_M  # pusher distance from the pan axis, m
SWEEP_REFERENCE_SPEED = 13.2  # belt speed (spaces/s) at which the pan sweeps at pi rad/s
BELT_TO_PUSHER_SPEED = SWEEP_REFERENCE_SPEED * SPACE_M / (math.pi * PUSH_RADIUS)
PUSHER_THICKNESS = 0.004  # along the sweep (y)
PUSHER_LENGTH = 0.06  # along the tool axis (down in the push pose)
PUSHER_CLEARANCE = 0.003  # gap between the pusher's lower edge and the belt surface
PUSHER_MASS = 0.15
PUSHER_WIDTH = SPACE_M - CUBE_SIZE - BELT_TO_PUSHER_SPEED * (CUBE_SIZE + PUSHER_THICKNESS)
FLANGE_Z = BELT_TOP_Z + PUSHER_CLEARANCE + PUSHER_LENGTH  # flange height in the push pose
BIN_LENGTH = 0.12  # the bin after the belt's end, along x
BIN_DEPTH = 0.04
CAMERA_HEIGHT = 0.25  # above the belt surface, looking straight down at C_c
