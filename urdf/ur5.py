"""UR5 kinematics (standard Denavit-Hartenberg) and the scene dimensions the URDFs are built from.

The DH base frame is the frame of the robot's mounting flange: z up along the shoulder-pan
axis, x such that at q = 0 the arm stretches along -x (the DH convention of Universal Robots).
The URDF ``base_link`` *is* this frame, so PyBullet poses of ``tool0`` compare directly with
:func:`forward_kinematics`.
"""

from __future__ import annotations

import math

import numpy as np

JOINT_NAMES: tuple[str, ...] = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
#: standard DH parameters of the UR5 (metres, radians)
DH_D = (0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823)
DH_A = (0.0, -0.425, -0.39225, 0.0, 0.0, 0.0)
DH_ALPHA = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)
SHOULDER_OFFSET = 0.13585  # lateral offset of the upper arm (visual geometry only)
ELBOW_OFFSET = 0.0165  # lateral offset of the forearm (visual geometry only)
VELOCITY_LIMIT = math.pi  # rad/s, every joint
EFFORT_LIMITS = (150.0, 150.0, 150.0, 28.0, 28.0, 28.0)  # N·m
#: masses of base, shoulder, upper arm, forearm, wrist 1, wrist 2, wrist 3 (kg)
LINK_MASSES = (4.0, 3.7, 8.393, 2.275, 1.219, 1.219, 0.1879)


def dh_transform(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    """Homogeneous transform Rz(theta)·Tz(d)·Tx(a)·Rx(alpha) of standard DH."""
    ct, st = math.cos(theta), math.sin(theta)
    ca, sa = math.cos(alpha), math.sin(alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0.0, sa, ca, d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def forward_kinematics(q: np.ndarray | tuple[float, ...]) -> np.ndarray:
    """Pose (4x4) of the flange (``tool0``) in the DH base frame for joint angles ``q``."""
    pose = np.eye(4)
    for theta, d, a, alpha in zip(q, DH_D, DH_A, DH_ALPHA, strict=True):
        pose = pose @ dh_transform(float(theta), d, a, alpha)
    return pose
