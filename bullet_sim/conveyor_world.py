"""The conveyor task in PyBullet: a UR5 pushes cubes off a belt that a camera watches.

It implements :class:`tasks.base.Task` exactly like the reference
(:class:`tasks.conveyor.ReferenceConveyor`, the executable specification): same
actions, modalities, durations, sensing instants, counters and reward rule
(:meth:`tasks.conveyor.ActionCounts.settle`). The block *lattice* (where cube ``j`` is at
time ``t``) comes from the reference's :class:`BeltKinematics`; what the robot perceives and
earns is physical:

* **LookCam**: at the action midpoint the camera renders C_c (TinyRenderer) and blocks are
  detected from the segmentation mask (:mod:`bullet_sim.camera`); ``p_bs`` = a detected
  cube centre lies in C_c.
* **PushArm**: the pan joint sweeps the paddle across the belt at full speed, timed so that
  its face meets a cube that is at C_a's centre at the action midpoint
  (:mod:`bullet_sim.arm`, :mod:`urdf.scene`). A cube is *touched* when
  ``getContactPoints`` reports the paddle pressing on it; ``p_bt`` = a cube was touched; the
  reward is ``-cost + push_reward`` per touched cube that has physically left the belt by the
  end of the action.

Physics: cubes on the belt ride it kinematically (pose and velocity set from the lattice
before every step, so they move at exactly BS x space length); a cube the paddle touches is
released to full dynamics (the belt body's velocity is set, so friction still drags it along).
A cube that reaches the belt's end drops into the bin: it is counted missed and collected.
Pushed cubes are collected once they have left the belt. See ``docs/bullet.md``.

This module is the :class:`tasks.base.Task` contract only. The rooms of the world, one job
each: the scene and its lifecycle :mod:`bullet_sim.world`; the clock, its quiescent jumps and
the sweep :mod:`bullet_sim.clock`; when a sweep starts and how fast :mod:`bullet_sim.sweep`;
joint-state sampling :mod:`bullet_sim.joints`; the replayed approach and braking
:mod:`bullet_sim.replay`; the contact landing and the paddle's edge :mod:`bullet_sim.contacts`;
which body is which block and what became of it :mod:`bullet_sim.cubes`; detection labels
and the belt tracker :mod:`bullet_sim.tracker`.
"""

from __future__ import annotations

import math
from functools import partial
from typing import Any

import numpy as np

from bullet_sim.clock import WorldClock
from bullet_sim.contacts import CONTACT_HZ
from bullet_sim.errors import WorldError
from bullet_sim.joints import JointSampler
from bullet_sim.tracker import BeltTracker, CubeLabeller
from bullet_sim.world import ConveyorScene, Fidelity
from tasks.base import NS_PER_S, StepResult, Task
from tasks.conveyor import (
    ACTIONS,
    BS_MODALITY,
    BT_MODALITY,
    LC,
    MODALITIES,
    PA,
    ActionCounts,
    BeltKinematics,
    ConveyorConfig,
    TimingJitter,
    action_timing,
    changed_config,
)
from urdf import scene

PHYSICS_HZ = 240


class BulletConveyor(Task):
    """The conveyor task in a PyBullet world (DIRECT mode, one client per instance).

    Args:
        cfg: the task parameters (the same object the reference takes).
        seed: seeds the detection noise (the physics itself is deterministic).
        physics_hz: simulation rate while something moves.
        contact_hz: rate of the sub-steps at the paddle's edge (:mod:`bullet_sim.contacts`).
        image_size: camera (width, height) in pixels.
        edge_noise_px: standard deviation of the silhouette-edge detection noise, pixels.
        miss_probability: probability that a visible cube is not detected.
        replay_approach: resume a sweep that starts in a quiescent world from its
            pre-integrated approach (see :func:`bullet_sim.sweep.calibrate`); False
            integrates every step.
        paint_belt: paint the (unchanging) belt into camera frames from a reference frame
            instead of rasterizing it (see :meth:`ZoneCamera.paint_static_background`).
        urdf_dir: directory holding the scene's URDFs (default: the ``urdf`` package).
        fidelity: which physics fixes are on (default: all; see :class:`Fidelity`).
        gui: show the world in PyBullet's window (needs a display; the physics is the same).
    """

    actions = ACTIONS
    modalities = MODALITIES

    def __init__(
        self,
        cfg: ConveyorConfig | None = None,
        seed: int = 0,
        *,
        physics_hz: int = PHYSICS_HZ,
        contact_hz: int = CONTACT_HZ,
        image_size: tuple[int, int] = (128, 24),
        edge_noise_px: float = 0.0,
        miss_probability: float = 0.0,
        replay_approach: bool = True,
        paint_belt: bool = True,
        urdf_dir: str | None = None,
        fidelity: Fidelity | None = None,
        gui: bool = False,
    ) -> None:
        cfg = cfg or ConveyorConfig()
        self.gui = gui
        self.fidelity = fidelity = fidelity or Fidelity()
        if not fidelity.joint_state_hz >= 0:
            raise WorldError(f"joint_state_hz must be >= 0, got {fidelity.joint_state_hz}")
        self.joints = JointSampler(fidelity.joint_state_hz)
        cfg.validate()  # refuse BS <= 0, IBD <= 0, a camera zone downstream of the arm zone
        if not physics_hz > 0:
            raise WorldError(f"physics_hz must be > 0, got {physics_hz}")
        if edge_noise_px < 0 or not 0 <= miss_probability <= 1:
            raise WorldError("edge_noise_px must be >= 0 and miss_probability in [0, 1]")
        self.initial_config = cfg
        self.config = cfg
        self.seed = seed
        self.edge_noise_px = edge_noise_px
        self.miss_probability = miss_probability
        self.replay_approach = replay_approach
        self.dt_ns = round(NS_PER_S / physics_hz)
        self.contact_hz = contact_hz
        self.physics_hz = physics_hz
        self._scene = partial(
            ConveyorScene,
            dt_ns=self.dt_ns,
            contact_dt_ns=round(NS_PER_S / contact_hz),
            image_size=image_size,
            paint_belt=paint_belt,
            urdf_dir=urdf_dir,
            gui=gui,
        )
        self._new_scene()
        self.reset(seed)

    def record_per_step(self, enabled: bool) -> None:
        """Sample the joints at the driver's rate only when the samples are recorded: the
        sampling only reads the joints, so the physics is the same either way."""
        self.joints.set_rate(self.fidelity.joint_state_hz if enabled else 0.0)

    def _new_scene(self) -> None:
        """Build the world in a new client (it is pristine until the next step)."""
        s = self._scene(self.config, self.fidelity)
        self.scene = s
        self.client, self.arm, self.camera, self.cubes = s.client, s.arm, s.camera, s.cubes
        self.belt_body, self.stand_body, self.table_body = s.belt_body, s.stand_body, s.table_body
        self.clock = WorldClock(s, self.fidelity, self.joints, self.replay_approach)
        self._pristine = True

    def belt_x(self, position: float) -> float:
        """World x of belt position ``position`` (spaces)."""
        return self.scene.x(position)

    # -- Task interface -------------------------------------------------------------
    def reset(self, seed: int | None = None) -> None:
        """Start again from t = 0 with the initial config; reseed detection noise.

        The world is rebuilt in a new client (20 ms) unless it has not moved since it was
        built. (It was restored from a ``saveState`` snapshot: PyBullet does not restore all
        of its solver's state, and after a run a replayed approach diverged from the same
        replay in a fresh world, so the same seed did not give the same run.)
        """
        if seed is not None:
            self.seed = seed
        self.config = self.initial_config
        if not self._pristine:
            logging = self.cubes.events is not None
            self.scene.close()
            self._new_scene()
            self.cubes.events = [] if logging else None  # the ledger's event log, kept on

        self.rng = np.random.default_rng(self.seed)
        self._jitter = TimingJitter(self.config, self.seed)  # the reference's very draws
        self.belt = BeltKinematics(self.config.belt_speed, self.config.inter_block_distance)
        self.scene.drive_belt(self.belt.speed * self.config.space_length_m)
        plan = self.scene.plan_for(self.config.belt_speed)
        self.arm.place_at_rest(1, plan.rest_offset)
        self._t = 0
        self.clock.reset(self.belt)
        self.cubes.reset(self.config, self.belt)
        self.counters = ActionCounts()  # the block counts are the ledger's
        self.tracker = BeltTracker()
        self.labeller = CubeLabeller()
        self.last_detections: list[tuple[int, float]] = []  # (label, belt position)
        self.joints.reset()

    @property
    def sim_time_ns(self) -> int:
        return self._t

    def step(self, action: int, decision_time_s: float = 0.0) -> StepResult:
        self._pristine = False
        cfg, clock = self.config, self.clock
        timing = action_timing(cfg, self._t, action, decision_time_s, self._jitter)
        p_bs = p_bt = hits = 0
        perceived: int | None = None
        sense: int | None = None
        info: dict[str, Any] = {}
        signals: dict[str, float] = {"belt_innovation": 0.0, "belt_updated": 0.0}
        self.joints.start_step()
        clock.advance(timing.action_start)
        if action == LC:
            sense, perceived = timing.sense, BS_MODALITY
            clock.advance(sense)
            p_bs, info["image"] = self._look(sense, signals)
            info["camera_intrinsics"] = self.camera.intrinsics
        elif action == PA:
            sense, perceived = timing.sense, BT_MODALITY
            plan = self.scene.plan_for(self.belt.speed)
            hits = clock.push(plan, timing.action_start, sense, timing.end)
            p_bt = int(bool(self.cubes.touched))
        else:
            clock.advance(timing.end)
        reward = self.counters.settle(cfg, action, hits)
        self._t = end = timing.end
        clock.sample_joints(end)
        self.cubes.sync(end)
        speed, variance = self.tracker.estimate
        signals["belt_speed_estimate"] = speed
        signals["belt_speed_std"] = math.sqrt(variance)
        info.update(
            {
                "belt_speed": self.belt.speed,
                "joint_state": clock.arm_state(),
                "joint_states": self.joints.samples,
                "belt_estimate": (speed, variance),
                "signals": signals,
            }
        )
        return StepResult(
            perceptions=(p_bs, p_bt),
            perceived=perceived,
            sense_time_ns=sense,
            reward=reward,
            start_ns=timing.start,
            action_start_ns=timing.action_start,
            end_ns=end,
            info=info,
        )

    def stats(self) -> dict[str, Any]:
        return self.counters.stats(self.cubes.blocks_pushed, self.cubes.blocks_missed)

    def set_parameter(self, name: str, value: Any) -> None:
        """A case's change, as the reference applies it (:func:`changed_config`): the belt
        speed, the value of a pushed cube (devaluation: nothing in the scene changes), a
        push's cost, or the camera zone (the camera moves with it)."""
        config = changed_config(self.config, name, value)
        self._pristine = False
        self.config = config
        if name == "camera_zone":
            lo, hi = config.camera_zone
            self.camera.move_to(self.belt_x((lo + hi) / 2))
        if name != "belt_speed":
            return
        self.clock.advance(self._t)
        self.clock.materialize()
        self.belt.set_speed(self._t, float(value))
        self.scene.drive_belt(self.belt.speed * self.config.space_length_m)
        plan = self.scene.plan_for(float(value))
        if abs(plan.rest_offset - self.arm.rest_offset) > 1e-9:
            self.arm.move_rest(plan.rest_offset)  # a real move to the new rest pose
            self.clock.arm_moving = True

    def close(self) -> None:
        self.scene.close()

    # -- perception ---------------------------------------------------------------------
    def _look(self, sense_ns: int, signals: dict[str, float]) -> tuple[int, np.ndarray]:
        """The LookCam at ``sense_ns``: a frame of C_c, its cubes detected and labelled, the
        tracker told; returns (a cube is seen in C_c, the frame)."""
        self.cubes.sync(sense_ns)
        self.cubes.pin_carried(sense_ns)
        rgb, _ = self.camera.capture()  # the mask is not used: detection reads the image
        xs = self.camera.detect_rgb(rgb, self.rng, self.edge_noise_px, self.miss_probability)
        space = self.config.space_length_m
        positions = self.labeller.label(sense_ns, [(x - scene.BELT_START_X) / space for x in xs])
        self.last_detections = positions
        lo, hi = self.config.camera_zone
        seen = int(any(lo <= x < hi for _, x in positions))
        innovation = self.tracker.observe(sense_ns / NS_PER_S, positions)
        if innovation is not None:
            signals["belt_innovation"] = innovation
            signals["belt_updated"] = 1.0
        return seen, rgb
