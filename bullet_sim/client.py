"""The facade that owns one PyBullet physics client.

Every world holds its own ``PhysicsClient`` in DIRECT mode (headless), so several worlds in
one process never share state: bodies, time step and snapshots belong to one client. The
arm, camera and belt receive the facade and use its ``bullet`` handle (a
``pybullet_utils.bullet_client.BulletClient``, which binds every call to this client).
"""

from __future__ import annotations

import contextlib
import os
import sys
import xml.etree.ElementTree as ET
from collections.abc import Iterator, Sequence
from functools import partial
from pathlib import Path

import pybullet
from pybullet_utils.bullet_client import BulletClient

from bullet_sim.errors import UrdfError, WorldError

GRAVITY = -9.81
_POSITION_CONTROL = pybullet.POSITION_CONTROL


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    """Silence what PyBullet's C code prints on stdout (``argv[0]=``, importer warnings), so
    that programs printing JSON keep a clean stdout."""
    sys.stdout.flush()
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # no real stdout (e.g. captured)
        yield
        return
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), fd)
            yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)


def check_urdf_file(path: str | Path) -> Path:
    """Refuse a missing or malformed URDF with an error naming the file."""
    path = Path(path)
    if not path.is_file():
        raise UrdfError(f"URDF file {path} does not exist")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise UrdfError(f"URDF file {path} is malformed XML: {exc}") from None
    if root.tag != "robot" or root.find("link") is None:
        raise UrdfError(f"URDF file {path} has no <robot> with at least one <link>")
    return path


class PhysicsClient:
    """One PyBullet client with the project's deterministic settings: headless (DIRECT) by
    default, or PyBullet's own window (``gui``, for people: the physics is the same)."""

    def __init__(self, time_step_s: float, solver_iterations: int = 10, gui: bool = False) -> None:
        if gui and not os.environ.get("DISPLAY"):
            raise WorldError(
                "the PyBullet window needs a display (DISPLAY is not set); "
                "run under xvfb-run, or use render_mode='rgb_array'"
            )
        with _quiet_stdout():
            self.bullet = BulletClient(connection_mode=pybullet.GUI if gui else pybullet.DIRECT)
        if gui:  # the scene only: no side panels over it
            self.bullet.configureDebugVisualizer(pybullet.COV_ENABLE_GUI, 0)
        self.time_step_s = time_step_s
        self.bullet.setPhysicsEngineParameter(
            fixedTimeStep=time_step_s,
            numSubSteps=0,
            numSolverIterations=solver_iterations,
            deterministicOverlappingPairs=1,
        )
        self.bullet.setGravity(0.0, 0.0, GRAVITY)
        self.steps = 0  # stepSimulation calls, for benchmarks
        #: changes of the bodies' state made through this facade (a step, a pose, velocity,
        #: joint or dynamics reset, a body loaded or removed, a snapshot restored): a cache of
        #: anything read from, or written to, the physics is valid while this is unchanged
        self.writes = 0
        # hot-path calls bound to this client once (BulletClient re-binds on every access).
        # The world's frequent reads and writes (the methods below) pass the client id
        # positionally: as a keyword it costs a dict per call (~0.2 us), and a sweep makes
        # ~90 of them a decision. (The step's own calls keep theirs.)
        cid = self.bullet._client
        self.id = cid
        self._step = partial(pybullet.stepSimulation, physicsClientId=cid)
        self._set_pose = pybullet.resetBasePositionAndOrientation
        self._set_velocity = pybullet.resetBaseVelocity
        self._get_pose = pybullet.getBasePositionAndOrientation
        self._reset_joints = pybullet.resetJointStatesMultiDof
        self.motor = partial(pybullet.setJointMotorControl2, physicsClientId=cid)
        self._motor = pybullet.setJointMotorControl2
        self._reset_joint = pybullet.resetJointState
        self._get_velocity = pybullet.getBaseVelocity
        self._contact_points = pybullet.getContactPoints
        self._joint_states = pybullet.getJointStates
        self._link_state = pybullet.getLinkState
        self._change_dynamics = partial(pybullet.changeDynamics, physicsClientId=cid)
        self.closest_points = partial(pybullet.getClosestPoints, physicsClientId=cid)
        self.motor_array = partial(pybullet.setJointMotorControlArray, physicsClientId=cid)
        self._engine = partial(pybullet.setPhysicsEngineParameter, physicsClientId=cid)

    # -- reads ----------------------------------------------------------------------
    def get_pose(self, body: int) -> tuple:
        """A body's base position and orientation (``getBasePositionAndOrientation``)."""
        return self._get_pose(body, self.id)

    def get_velocity(self, body: int) -> tuple:
        """A body's base linear and angular velocity (``getBaseVelocity``)."""
        return self._get_velocity(body, self.id)

    def joint_states(self, body: int, joints: Sequence[int]) -> tuple:
        """(position, velocity, reaction, motor torque) of each joint (``getJointStates``)."""
        return self._joint_states(body, joints, self.id)

    def link_state(self, body: int, link: int, velocity: int = 0, kinematics: int = 0) -> tuple:
        """A link's state (``getLinkState`` with ``computeLinkVelocity=velocity``,
        ``computeForwardKinematics=kinematics``)."""
        return self._link_state(body, link, velocity, kinematics, self.id)

    def contact_points(self, body_a: int, body_b: int, link_a: int = -2, link_b: int = -2) -> tuple:
        """The contact points of the last step between two bodies (``getContactPoints``; a
        link of -2, PyBullet's default, is any link of its body)."""
        return self._contact_points(body_a, body_b, link_a, link_b, self.id)

    # -- writes (each counted in ``writes``) -------------------------------------------
    def set_pose(self, body: int, position: Sequence[float], orientation: Sequence[float]) -> None:
        """Place a body's base (``resetBasePositionAndOrientation``)."""
        self.writes += 1
        self._set_pose(body, position, orientation, self.id)

    def set_velocity(self, body: int, linear: Sequence[float], angular: Sequence[float]) -> None:
        """Set a body's base velocity (``resetBaseVelocity``)."""
        self.writes += 1
        self._set_velocity(body, linear, angular, self.id)

    def place(
        self,
        body: int,
        position: Sequence[float],
        orientation: Sequence[float],
        linear: Sequence[float],
        angular: Sequence[float],
    ) -> None:
        """Place a body's base and set its velocity (:meth:`set_pose` then
        :meth:`set_velocity` in one call: the riding cubes are placed so every step)."""
        self.writes += 1
        cid = self.id
        self._set_pose(body, position, orientation, cid)
        self._set_velocity(body, linear, angular, cid)

    def reset_joints(
        self, body: int, joints: Sequence[int], positions: Sequence, velocities: Sequence
    ) -> None:
        """Set several joints' positions and velocities (``resetJointStatesMultiDof``)."""
        self.writes += 1
        self._reset_joints(body, joints, positions, velocities, self.id)

    def reset_joint(self, body: int, joint: int, position: float, velocity: float = 0.0) -> None:
        """Set one joint's position and velocity (``resetJointState``)."""
        self.writes += 1
        self._reset_joint(body, joint, position, velocity, self.id)

    def motor_position(
        self,
        body: int,
        joint: int,
        target: float,
        velocity: float,
        force: float,
        position_gain: float,
        velocity_gain: float,
        max_velocity: float,
    ) -> None:
        """A position-control command with every term given (``setJointMotorControl2``,
        ``POSITION_CONTROL``): what a planned sweep's tracking sends before every step. (A
        motor command is no change of the bodies' state: not counted in ``writes``.)"""
        self._motor(
            body,
            joint,
            _POSITION_CONTROL,
            target,
            velocity,
            force,
            position_gain,
            velocity_gain,
            max_velocity,
            self.id,
        )

    def change_dynamics(self, body: int, link: int, **dynamics: float) -> None:
        """Change a link's dynamics, its mass for instance (``changeDynamics``)."""
        self.writes += 1
        self._change_dynamics(body, link, **dynamics)

    def remove_body(self, body: int) -> None:
        self.writes += 1
        self.bullet.removeBody(body)

    def load_urdf(
        self,
        path: str | Path,
        position: Sequence[float] = (0.0, 0.0, 0.0),
        orientation: Sequence[float] = (0.0, 0.0, 0.0, 1.0),
        *,
        fixed: bool = False,
        maximal: bool = False,
    ) -> int:
        """Load a URDF (checked first) and return its body id."""
        path = check_urdf_file(path)
        flags = pybullet.URDF_USE_INERTIA_FROM_FILE
        try:
            with _quiet_stdout():
                return self.bullet.loadURDF(
                    str(path),
                    list(position),
                    list(orientation),
                    useFixedBase=fixed,
                    useMaximalCoordinates=maximal,
                    flags=flags,
                )
        except pybullet.error as exc:
            raise UrdfError(f"PyBullet cannot load URDF file {path}: {exc}") from None
        finally:
            self.writes += 1

    def step(self) -> None:
        self._step()
        self.steps += 1
        self.writes += 1

    def step_for(self, seconds: float) -> None:
        """One step of a different length (to land exactly on an instant), then back."""
        self._engine(fixedTimeStep=seconds)
        self._step()
        self._engine(fixedTimeStep=self.time_step_s)
        self.steps += 1
        self.writes += 1

    def save_state(self) -> int:
        return self.bullet.saveState()

    def restore_state(self, state_id: int) -> None:
        self.writes += 1
        self.bullet.restoreState(stateId=state_id)

    def close(self) -> None:
        if self.bullet is not None:
            try:
                self.bullet.disconnect()
            except pybullet.error:
                pass
            self.bullet = None  # type: ignore[assignment]
