"""The scene's URDFs: accepted by check_urdf, generated files current, UR5 kinematics."""

from __future__ import annotations

import math
import shutil
import subprocess
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from urdf import URDF_DIR, generate, urdf_path
from urdf.ur5 import EFFORT_LIMITS, JOINT_NAMES, LINK_MASSES, forward_kinematics

URDFS = sorted(p.name for p in URDF_DIR.glob("*.urdf"))


def test_all_scene_urdfs_exist():
    assert set(URDFS) == set(generate.all_urdfs())


@pytest.mark.skipif(
    shutil.which("check_urdf") is None,
    reason="check_urdf (Debian liburdfdom-tools) is not installed",
)
@pytest.mark.parametrize("name", URDFS)
def test_check_urdf_accepts(name):
    out = subprocess.run(["check_urdf", str(urdf_path(name))], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "Successfully Parsed XML" in out.stdout


@pytest.mark.parametrize("name", URDFS)
def test_committed_files_are_what_the_generator_writes(name):
    assert urdf_path(name).read_text() == generate.all_urdfs()[name]


def test_ur5_joints_limits_and_masses():
    root = ET.parse(urdf_path("ur5_pusher.urdf")).getroot()
    joints = {j.get("name"): j for j in root.findall("joint") if j.get("type") == "revolute"}
    assert list(joints) == list(JOINT_NAMES)
    for name, effort in zip(JOINT_NAMES, EFFORT_LIMITS, strict=True):
        limit = joints[name].find("limit")
        assert float(limit.get("effort")) == effort
        assert float(limit.get("velocity")) == pytest.approx(math.pi)
    masses = {
        link.get("name"): float(link.find("inertial/mass").get("value"))
        for link in root.findall("link")
    }
    arm = [
        "base_link",
        "shoulder_link",
        "upper_arm_link",
        "forearm_link",
        "wrist_1_link",
        "wrist_2_link",
        "wrist_3_link",
    ]
    assert [masses[n] for n in arm] == list(LINK_MASSES)


def test_inertias_are_physical():
    """Positive principal moments satisfying the triangle inequality, for every massive link."""
    for name in URDFS:
        for link in ET.parse(urdf_path(name)).getroot().findall("link"):
            inertial = link.find("inertial")
            if inertial is None or float(inertial.find("mass").get("value")) == 0:
                continue
            i = inertial.find("inertia")
            ixx, iyy, izz = (float(i.get(k)) for k in ("ixx", "iyy", "izz"))
            assert min(ixx, iyy, izz) > 0
            assert ixx + iyy >= izz and iyy + izz >= ixx and ixx + izz >= iyy


def test_solid_cylinder_inertia_by_hand():
    # m = 2, r = 0.1, l = 0.3: side = 2 (3·0.01 + 0.09) / 12 = 0.02, axis = 2·0.01/2 = 0.01
    assert generate.cylinder_inertia(2.0, 0.1, 0.3) == pytest.approx((0.02, 0.02, 0.01))


def test_dh_fk_known_poses():
    assert forward_kinematics([0] * 6)[:3, 3] == pytest.approx(
        [-0.81725, -0.19145, -0.00549], abs=1e-5
    )
    q = (0, -math.pi / 2, 0, -math.pi / 2, 0, 0)
    assert forward_kinematics(q)[:3, 3] == pytest.approx([0, -0.19145, 1.00106], abs=1e-5)


@pytest.mark.bullet
def test_pybullet_flange_matches_dh():
    import pybullet
    from pybullet_utils.bullet_client import BulletClient

    c = BulletClient(connection_mode=pybullet.DIRECT)
    try:
        arm = c.loadURDF(str(urdf_path("ur5_pusher.urdf")), useFixedBase=True)
        tool = [c.getJointInfo(arm, j)[12].decode() for j in range(c.getNumJoints(arm))].index(
            "tool0"
        )

        def flange(q):
            for j, v in enumerate(q):
                c.resetJointState(arm, j, v)
            return np.array(c.getLinkState(arm, tool, computeForwardKinematics=True)[4])

        assert flange([0] * 6) == pytest.approx([-0.81725, -0.19145, -0.00549], abs=1e-5)
        assert flange([0, -math.pi / 2, 0, -math.pi / 2, 0, 0]) == pytest.approx(
            [0, -0.19145, 1.00106], abs=1e-5
        )
        rng = np.random.default_rng(3)
        for _ in range(20):
            q = rng.uniform(-math.pi, math.pi, 6)
            assert np.abs(flange(q) - forward_kinematics(q)[:3, 3]).max() < 1e-3
    finally:
        c.disconnect()
