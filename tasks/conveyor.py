"""The conveyor-belt cube-pushing task of Renaudo et al. (2014), as an executable specification.

Geometry (all lengths in belt *spaces*; one space is ``space_length_m`` metres in PyBullet):

* Blocks are points on a continuous belt moving downstream (+x) at ``belt_speed`` spaces/s.
  Block ``j`` appears at position 0 when the belt has moved ``j * inter_block_distance``
  spaces since t = 0, so at t = 0 block 0 enters the belt.
* The camera looks at ``C_c = [camera_zone)``; the arm reaches ``C_a = [arm_zone)``.
  A block is *in* a zone when its centre lies in the half-open interval.
* A block that reaches ``belt_length`` without being pushed falls into the bin: missed.

Actions (index: name, effect, reward):

* 0 ``DN`` (Do Nothing): nothing is perceived; reward 0.
* 1 ``LC`` (Look Cam): at its midpoint, ``p_bs`` = a block is in C_c; −0.03.
* 2 ``PA`` (Push Arm): at its midpoint (the pusher crosses the belt) every block in C_a is
  pushed off; ``p_bt`` = a block was pushed; −0.03 + 1 per pushed block.

Timing (``docs/paper.md``, "Reading of time"). The paper states State Max Duration (0.1 s)
and that the system ran on ROS, not how long an action lasts. By default (preset ``paper``)
every action lasts State Max Duration, and a ROS system's timing jitter is drawn, seeded
(:class:`TimingJitter`): a transport delay before each action (mean 2 ms) and a late end
after it (mean 1 ms). The stated optimal cycles are then near-optimal closed-loop policies,
not exact phase-locked ones. Preset ``phase-locked`` keeps the earlier reading: δ = 98.484848
ms for DN and LC and π = 106.060608 ms for PA, solved from ``4·δ + π = 4/8`` and
``2·δ + π = 4/13.2`` so that both cycles lock exactly to the block period, without jitter.
That reading made a PA-heavy habit near-optimal at both speeds; it is kept so that the earlier
results stay reproducible.

Why these zones: C_a = [5.5, 6.5) is one space, as in the paper ("its arm can reach the space
C_a"); C_c = [1.5, 2.5) is one space, four spaces (one IBD) upstream. Under the phase-locked
durations both optimal cycles sense the block at position 6.0, the middle of C_a.

``tests/test_conveyor_task.py`` checks the optimal-policy claims of the phase-locked reading
exhaustively, and the timing of both presets.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

import numpy as np

from habitbench_errors import ConfigError
from tasks.base import (
    NS_PER_S,
    Case,
    Change,
    Column,
    ObservationSpec,
    Perception,
    StepResult,
    Task,
    TaskPlugin,
    TopicDatum,
    seconds_to_ns,
)

ACTIONS: tuple[str, ...] = ("DN", "LC", "PA")
DN, LC, PA = 0, 1, 2
MODALITIES: tuple[str, ...] = ("bs", "bt")  # block seen (camera), block touched (contact)
BS_MODALITY, BT_MODALITY = 0, 1

#: State Max Duration, the one time the paper states: every action lasts it by default.
STATE_MAX_DURATION_NS = 100_000_000
#: The phase-locked reading (preset ``phase-locked``): DN and LC last δ, in ns ...
SHORT_ACTION_NS = 98_484_848
#: ... and PA lasts π, in ns: 4·δ + π = 0.5 s exactly (see the module docstring).
PUSH_ACTION_NS = 500_000_000 - 4 * SHORT_ACTION_NS
#: The ``paper`` reading's ROS timing jitter (means, ns; :class:`TimingJitter`): the round trip
#: of a state through the deciding nodes and of the command back, and an action's late end.
PAPER_LATENCY_JITTER_NS = 2_000_000
PAPER_ACTION_JITTER_NS = 1_000_000


#: Upper bounds of a world's settings (``ConveyorConfig.validate``): blocks passing per sim
#: second, blocks on the belt at once, and the longest action or jitter (ns).
MAX_BLOCKS_PER_S = 10_000
MAX_BLOCKS_ON_BELT = 10_000
MAX_ACTION_NS = 60_000_000_000


@dataclass(frozen=True)
class ConveyorConfig:
    """Parameters of the conveyor task. Every backend builds the same world from it.

    Attributes:
        belt_speed: BS, spaces per second (> 0).
        inter_block_distance: IBD, spaces between consecutive blocks (> 0).
        belt_length: spaces from the spawn point to the bin.
        camera_zone: C_c as ``(start, end)`` in spaces.
        arm_zone: C_a as ``(start, end)`` in spaces; must lie downstream of C_c.
        action_durations_ns: duration of DN, LC, PA.
        action_jitter_ns: mean delay of an action's end past its duration (ROS execution and
            reporting; :class:`TimingJitter`), 0 for none.
        latency_jitter_ns: mean transport delay before each action (the ROS round trip of
            state and command), 0 for none.
        action_cost: cost of LC and PA (the paper's 0.03).
        push_reward: reward per pushed block (the paper's 1, net 0.97 with the cost).
        space_length_m: metres per space in the physical world.
        shift_decision: the decision at which a change case's change happens (``speed-shift``,
            ``devaluation``, ``camera-shift``).
        shift_speed: the ``speed-shift`` case's belt speed from that decision on (the paper's
            13.2).
        devalued_reward: the ``devaluation`` case's reward per pushed block from that decision
            on (−1: pushing now costs; the cubes look the same, so the camera cannot tell).
        shifted_camera_zone: the ``camera-shift`` case's C_c from that decision on (one space
            downstream, [2.5, 3.5)): a block is seen 0.125 s later on its way to the arm.
        push_surcharge: what a PA costs beyond ``action_cost`` (0: the paper's task).
        shifted_push_surcharge: the ``push-cost`` case's surcharge from that decision on
            (0.47: a push costs 0.5, so pushing blindly at a rhythm loses reward).
    """

    belt_speed: float = 8.0
    inter_block_distance: float = 4.0
    belt_length: float = 8.0
    camera_zone: tuple[float, float] = (1.5, 2.5)
    arm_zone: tuple[float, float] = (5.5, 6.5)
    action_durations_ns: tuple[int, int, int] = (
        STATE_MAX_DURATION_NS,
        STATE_MAX_DURATION_NS,
        STATE_MAX_DURATION_NS,
    )
    action_jitter_ns: int = PAPER_ACTION_JITTER_NS
    latency_jitter_ns: int = PAPER_LATENCY_JITTER_NS
    action_cost: float = 0.03
    push_reward: float = 1.0
    space_length_m: float = 0.05
    shift_decision: int = 1250
    shift_speed: float = 13.2
    devalued_reward: float = -1.0
    shifted_camera_zone: tuple[float, float] = (2.5, 3.5)
    push_surcharge: float = 0.0
    shifted_push_surcharge: float = 0.47

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Refuse impossible worlds with a message that names the parameter, and worlds whose
        cost per decision would be unbounded (the task steps block by block: the bounds
        :data:`MAX_BLOCKS_PER_S`, :data:`MAX_BLOCKS_ON_BELT` and :data:`MAX_ACTION_NS` keep a
        decision's work below ~10^6 block updates)."""
        for f in fields(self):
            value = getattr(self, f.name)
            for v in value if isinstance(value, tuple) else (value,):
                if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                    raise ConfigError(f"{f.name} must be finite, got {value!r}")
        if not (isinstance(self.belt_speed, int | float) and math.isfinite(self.belt_speed)):
            raise ConfigError(f"belt_speed must be a finite number, got {self.belt_speed!r}")
        if self.belt_speed <= 0:
            raise ConfigError(f"belt_speed (BS) must be > 0 spaces/s, got {self.belt_speed}")
        if not math.isfinite(self.inter_block_distance) or self.inter_block_distance <= 0:
            raise ConfigError(
                f"inter_block_distance (IBD) must be > 0 spaces, got {self.inter_block_distance}"
            )
        if self.belt_length <= 0:
            raise ConfigError(f"belt_length must be > 0 spaces, got {self.belt_length}")
        for name in ("camera_zone", "arm_zone", "shifted_camera_zone"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise ConfigError(f"{name} must be (start, end) with start < end, got {(lo, hi)}")
            if lo < 0 or hi > self.belt_length:
                raise ConfigError(f"{name} {(lo, hi)} must lie on the belt [0, {self.belt_length}]")
        for name in ("camera_zone", "shifted_camera_zone"):
            if getattr(self, name)[1] > self.arm_zone[0]:
                raise ConfigError(
                    f"{name} {getattr(self, name)} must lie upstream of arm_zone "
                    f"{self.arm_zone}: a block is first seen, then touched"
                )
        for name in (
            "push_reward",
            "devalued_reward",
            "action_cost",
            "push_surcharge",
            "shifted_push_surcharge",
        ):
            if not math.isfinite(getattr(self, name)):
                raise ConfigError(f"{name} must be a finite number, got {getattr(self, name)}")
        if len(self.action_durations_ns) != len(ACTIONS) or min(self.action_durations_ns) <= 0:
            raise ConfigError(
                f"action_durations_ns must be {len(ACTIONS)} positive integers, "
                f"got {self.action_durations_ns}"
            )
        for name in ("action_jitter_ns", "latency_jitter_ns"):
            if getattr(self, name) < 0:
                raise ConfigError(f"{name} must be >= 0 ns, got {getattr(self, name)}")
        if self.space_length_m <= 0:
            raise ConfigError(f"space_length_m must be > 0, got {self.space_length_m}")
        if not (math.isfinite(self.shift_speed) and self.shift_speed > 0):
            raise ConfigError(f"shift_speed must be > 0 spaces/s, got {self.shift_speed}")
        for name in ("belt_speed", "shift_speed"):
            rate = getattr(self, name) / self.inter_block_distance
            if rate > MAX_BLOCKS_PER_S:
                raise ConfigError(
                    f"{name} / inter_block_distance must be at most {MAX_BLOCKS_PER_S} blocks "
                    f"per second (the task steps block by block), got {rate:g}"
                )
        if self.belt_length / self.inter_block_distance > MAX_BLOCKS_ON_BELT:
            raise ConfigError(
                f"belt_length / inter_block_distance must be at most {MAX_BLOCKS_ON_BELT} "
                f"blocks on the belt, got {self.belt_length / self.inter_block_distance:g}"
            )
        for name in ("action_durations_ns", "action_jitter_ns", "latency_jitter_ns"):
            value = getattr(self, name)
            if max(value if isinstance(value, tuple) else (value,)) > MAX_ACTION_NS:
                raise ConfigError(f"{name} must be at most {MAX_ACTION_NS} ns (60 s), got {value}")

    def with_updates(self, **changes: Any) -> ConveyorConfig:
        """A copy with some fields changed (validated)."""
        known = {f.name for f in fields(self)}
        unknown = set(changes) - known
        if unknown:
            raise ConfigError(
                f"unknown conveyor parameter(s) {sorted(unknown)}; known: {sorted(known)}"
            )
        return replace(self, **changes)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    @property
    def block_period_s(self) -> float:
        """Seconds between two blocks at the current belt speed."""
        return self.inter_block_distance / self.belt_speed


@dataclass(slots=True)
class ActionTiming:
    """When one conveyor step's parts happen (integer ns): shared by every backend (a value,
    not frozen: made every step, see :class:`tasks.base.StepResult`)."""

    start: int  # the decision begins
    action_start: int  # after the decision latency
    sense: int  # the action's midpoint, where LC and PA perceive
    end: int


class TimingJitter:
    """The seeded timing noise of a ROS-based system (docs/paper.md, "Reading of time").

    Two delays, each Gamma-distributed (shape 2: never negative, rarely near 0, a tail to
    several times its mean), drawn from their own random stream so that every backend draws
    the same sequence for a seed:

    * before each action, ``latency_jitter_ns`` on average: the round trip of the state to
      the deciding node and of its command back (message transport, scheduling);
    * after each action's nominal duration, ``action_jitter_ns`` on average: the execution and
      the report of its completion running late. The action's effect (its perception, the
      push) stays at the nominal midpoint from its start.

    With both means 0 nothing is drawn and the timing is exactly the nominal one.
    """

    SHAPE = 2.0
    STREAM = 0x7113  # the timing stream of a seed, apart from any other noise of a backend

    #: standard Gamma draws taken from the stream at a time
    BLOCK = 256

    def __init__(self, cfg: ConveyorConfig, seed: int | None) -> None:
        self.latency_ns = cfg.latency_jitter_ns
        self.action_ns = cfg.action_jitter_ns
        self.rng = np.random.default_rng([int(seed or 0), self.STREAM])
        self._ahead: list[float] = []  # the stream's next standard Gamma draws, last first

    def _draw(self, mean_ns: int) -> int:
        """``round(rng.gamma(SHAPE, mean / SHAPE))``, the draws taken ``BLOCK`` at a time:
        numpy's gamma(k, θ) is θ · standard_gamma(k), and an array of draws is the stream of
        single ones (the very numbers; a single draw's call cost more than the task's step)."""
        if mean_ns <= 0:
            return 0
        if not self._ahead:
            self._ahead = self.rng.standard_gamma(self.SHAPE, self.BLOCK).tolist()[::-1]
        return int(round((mean_ns / self.SHAPE) * self._ahead.pop()))

    def before_action(self) -> int:
        return self._draw(self.latency_ns)

    def after_action(self) -> int:
        return self._draw(self.action_ns)

    def delays(self) -> tuple[int, int]:
        """A step's two delays, ``(before_action(), after_action())``, drawn in that order."""
        return self._draw(self.latency_ns), self._draw(self.action_ns)


def action_timing(
    cfg: ConveyorConfig,
    start_ns: int,
    action: int,
    decision_time_s: float,
    jitter: TimingJitter | None = None,
) -> ActionTiming:
    """Validate a step's inputs and place its instants: latency first (the decision's, then
    the transport's), then the action, whose perception is at its nominal midpoint and whose
    end may run late (``jitter``)."""
    if action not in (DN, LC, PA):
        raise ValueError(f"invalid conveyor action {action!r}; expected 0 (DN), 1 (LC), 2 (PA)")
    if not decision_time_s >= 0.0:
        raise ValueError(f"decision time must be >= 0 s, got {decision_time_s!r}")
    late_start, late_end = jitter.delays() if jitter is not None else (0, 0)
    action_start = start_ns + seconds_to_ns(decision_time_s) + late_start
    duration = cfg.action_durations_ns[action]
    return ActionTiming(
        start_ns, action_start, action_start + duration // 2, action_start + duration + late_end
    )


@dataclass
class BeltKinematics:
    """Exact belt displacement under piecewise-constant speed; blocks form a moving lattice.

    The PyBullet backend uses the same object to know where cubes must be spawned, so both
    backends agree on the lattice by construction.
    """

    speed: float
    inter_block_distance: float
    segment_start_ns: int = 0
    segment_start_displacement: float = 0.0

    def displacement(self, t_ns: int) -> float:
        """Belt displacement (spaces) at sim time ``t_ns``."""
        dt = (t_ns - self.segment_start_ns) / NS_PER_S
        return self.segment_start_displacement + self.speed * dt

    def set_speed(self, t_ns: int, speed: float) -> None:
        """Change the speed from ``t_ns`` on, keeping the displacement continuous."""
        self.segment_start_displacement = self.displacement(t_ns)
        self.segment_start_ns = t_ns
        self.speed = speed

    def block_position(self, j: int, t_ns: int) -> float:
        """Centre of block ``j`` (spaces from the spawn point) at ``t_ns``."""
        return self.displacement(t_ns) - j * self.inter_block_distance

    def blocks_between(self, lo: float, hi: float, t_ns: int) -> range:
        """Indices of blocks (spawned or not yet) whose centre is in ``[lo, hi)`` at ``t_ns``."""
        d = self.displacement(t_ns)
        ibd = self.inter_block_distance
        # x_j = d - j*ibd in [lo, hi)  <=>  (d - hi)/ibd < j <= (d - lo)/ibd
        j_max = math.floor((d - lo) / ibd)
        j_min = math.floor((d - hi) / ibd) + 1
        return range(max(j_min, 0), j_max + 1)

    def spawned_count(self, t_ns: int) -> int:
        """Number of blocks that have entered the belt by ``t_ns``."""
        return math.floor(self.displacement(t_ns) / self.inter_block_distance) + 1


@dataclass
class ActionCounts:
    """The action counts of a run, and the task's reward rule: one for every backend, which
    each feeds with what its world decided (how many blocks a PushArm pushed)."""

    looks: int = 0
    pushes: int = 0
    empty_pushes: int = 0

    def settle(self, cfg: ConveyorConfig, action: int, hits: int = 0) -> float:
        """Count ``action`` and return its reward: a LookCam costs ``action_cost``; a PushArm
        costs it and ``push_surcharge`` and earns ``push_reward`` per pushed block (``hits``;
        none: an empty push); a DoNothing is free."""
        if action == LC:
            self.looks += 1
            return -cfg.action_cost
        if action == PA:
            self.pushes += 1
            if hits == 0:
                self.empty_pushes += 1
            return -cfg.action_cost - cfg.push_surcharge + cfg.push_reward * hits
        return 0.0

    def stats(self, blocks_pushed: int, blocks_missed: int) -> dict[str, Any]:
        """The task's ``stats()``: the block counts (the backend's own) and these."""
        return {
            "blocks_pushed": blocks_pushed,
            "blocks_missed": blocks_missed,
            "looks": self.looks,
            "pushes": self.pushes,
            "empty_pushes": self.empty_pushes,
        }


@dataclass
class ConveyorCounters(ActionCounts):
    """The reference's counts: the actions' and the blocks' (which it decides itself)."""

    blocks_pushed: int = 0
    blocks_missed: int = 0
    pushed_ids: list[int] = field(default_factory=list)


#: the parameters a case may change mid-run, on every backend
MID_RUN_PARAMETERS = ("belt_speed", "push_reward", "camera_zone", "push_surcharge")


def changed_config(cfg: ConveyorConfig, name: str, value: Any) -> ConveyorConfig:
    """``cfg`` with one of :data:`MID_RUN_PARAMETERS` changed (validated), as every backend
    applies a case's change."""
    if name not in MID_RUN_PARAMETERS:
        raise KeyError(
            f"the conveyor can change only {', '.join(MID_RUN_PARAMETERS)} mid-run, not {name!r}"
        )
    if name == "camera_zone":
        lo, hi = value
        return cfg.with_updates(camera_zone=(float(lo), float(hi)))
    return cfg.with_updates(**{name: float(value)})


class ReferenceConveyor(Task):
    """The paper's discrete conveyor in plain Python: fast, exact, deterministic.

    Its only randomness is the timing jitter (:class:`TimingJitter`, seeded by
    :meth:`reset`; none unless configured), drawn exactly as the PyBullet backend draws it.
    """

    actions = ACTIONS
    modalities = MODALITIES

    def __init__(self, config: ConveyorConfig | None = None, seed: int = 0) -> None:
        self.initial_config = self.config = config or ConveyorConfig()
        self.seed = seed
        self.reset()

    # -- Task interface ---------------------------------------------------------------
    def reset(self, seed: int | None = None) -> None:
        """Back to t = 0 with the world as configured (a speed shift is undone)."""
        cfg = self.config = self.initial_config
        self.seed = self.seed if seed is None else seed
        self._jitter = TimingJitter(cfg, self.seed)
        self._t = 0
        self.belt = BeltKinematics(cfg.belt_speed, cfg.inter_block_distance)
        self.counters = ConveyorCounters()
        self._pending_pushed: deque[int] = deque()  # pushed blocks not yet past the belt end
        self._passed = 0  # blocks whose centre reached the belt end or was pushed before it

    @property
    def sim_time_ns(self) -> int:
        return self._t

    def step(self, action: int, decision_time_s: float = 0.0) -> StepResult:
        cfg = self.config
        timing = action_timing(cfg, self._t, action, decision_time_s, self._jitter)
        start, action_start, end = timing.start, timing.action_start, timing.end
        p_bs = p_bt = hits = 0
        perceived: int | None = None
        sense: int | None = None
        if action == LC:
            sense = timing.sense
            perceived = BS_MODALITY
            p_bs = int(self.block_in_zone(cfg.camera_zone, sense))
        elif action == PA:
            sense = timing.sense
            perceived = BT_MODALITY
            hits = self._push(sense)
            p_bt = int(hits > 0)
        reward = self.counters.settle(cfg, action, hits)
        self._t = end
        self._update_missed(end)
        return StepResult(
            perceptions=(p_bs, p_bt),
            perceived=perceived,
            sense_time_ns=sense,
            reward=reward,
            start_ns=start,
            action_start_ns=action_start,
            end_ns=end,
            info={"belt_speed": self.belt.speed},
        )

    def stats(self) -> dict[str, Any]:
        c = self.counters
        return c.stats(c.blocks_pushed, c.blocks_missed)

    def set_parameter(self, name: str, value: Any) -> None:
        """A case's change: ``belt_speed`` (the lattice stays continuous), ``push_reward``
        (devaluation: later pushes are worth ``value``) or ``camera_zone`` (C_c moves)."""
        self.config = changed_config(self.config, name, value)
        if name == "belt_speed":
            self.belt.set_speed(self._t, float(value))

    # -- queries used by tests and by the PyBullet backend ----------------------------
    def block_in_zone(self, zone: tuple[float, float], t_ns: int) -> bool:
        """Is an unpushed, spawned block's centre inside ``zone`` at ``t_ns``?"""
        return any(self._on_belt(j) for j in self.belt.blocks_between(zone[0], zone[1], t_ns))

    def blocks_on_belt(self, t_ns: int | None = None) -> list[tuple[int, float]]:
        """``(block id, position)`` of every block on the belt at ``t_ns`` (default: now)."""
        t = self._t if t_ns is None else t_ns
        out = []
        for j in self.belt.blocks_between(0.0, self.config.belt_length, t):
            if self._on_belt(j):
                out.append((j, self.belt.block_position(j, t)))
        return out

    # -- internals --------------------------------------------------------------------
    def _on_belt(self, j: int) -> bool:
        return j >= self._passed and j not in self._pending_pushed

    def _push(self, t_ns: int) -> int:
        hits = 0
        lo, hi = self.config.arm_zone
        for j in self.belt.blocks_between(lo, hi, t_ns):
            if self._on_belt(j):
                self._pending_pushed.append(j)
                self.counters.pushed_ids.append(j)
                self.counters.blocks_pushed += 1
                hits += 1
        return hits

    def _update_missed(self, t_ns: int) -> None:
        # blocks j with x_j >= belt_length have left the belt (pushed or missed)
        d = self.belt.displacement(t_ns)
        ibd = self.config.inter_block_distance
        reached_end = math.floor((d - self.config.belt_length) / ibd) + 1
        while self._passed < reached_end:
            if self._pending_pushed and self._pending_pushed[0] == self._passed:
                self._pending_pushed.popleft()
            else:
                self.counters.blocks_missed += 1
            self._passed += 1


# -- the task plugin -----------------------------------------------------------------------

#: the conveyor's per-decision topics (beyond the generic ones every task records)
BLOCKS_TOPIC = "/habitbench/blocks"  # std_msgs/UInt32MultiArray: cumulative (pushed, missed)
BELT_SPEED_TOPIC = "/habitbench/belt_speed"  # std_msgs/Float64: true belt speed, spaces/s
JOINT_STATES_TOPIC = "/joint_states"  # sensor_msgs/JointState (PyBullet backend)
IMAGE_TOPIC = "/habitbench/camera/image_raw"  # sensor_msgs/Image, when the camera looks
CAMERA_INFO_TOPIC = "/habitbench/camera/camera_info"  # sensor_msgs/CameraInfo, with it
BELT_ESTIMATE_TOPIC = "/habitbench/belt_tracker"  # std_msgs/Float64MultiArray: (speed, var)

_UINT32S = "std_msgs/msg/UInt32MultiArray"
_FLOAT64 = "std_msgs/msg/Float64"
_FLOAT64S = "std_msgs/msg/Float64MultiArray"
_JOINTS = "sensor_msgs/msg/JointState"
_IMAGE = "sensor_msgs/msg/Image"
_CAMERA_INFO = "sensor_msgs/msg/CameraInfo"


#: Readings of the timing the paper leaves unstated (docs/paper.md, "Reading of time"), each a
#: bundle of task settings: ``--timing NAME`` (``--set task.timing=NAME``) applies one.
TIMING_PRESETS: dict[str, dict[str, Any]] = {
    # the default: every action lasts State Max Duration, with a ROS system's timing jitter
    "paper": {
        "action_durations_ns": (STATE_MAX_DURATION_NS,) * 3,
        "action_jitter_ns": PAPER_ACTION_JITTER_NS,
        "latency_jitter_ns": PAPER_LATENCY_JITTER_NS,
    },
    # the earlier reading: durations solved so that both optimal cycles phase-lock; no jitter
    "phase-locked": {
        "action_durations_ns": (SHORT_ACTION_NS, SHORT_ACTION_NS, PUSH_ACTION_NS),
        "action_jitter_ns": 0,
        "latency_jitter_ns": 0,
    },
}


def _speed_shift(cfg: ConveyorConfig) -> tuple[Change, ...]:
    return (Change(cfg.shift_decision, "belt_speed", cfg.shift_speed),)


def _devaluation(cfg: ConveyorConfig) -> tuple[Change, ...]:
    return (Change(cfg.shift_decision, "push_reward", cfg.devalued_reward),)


def _camera_shift(cfg: ConveyorConfig) -> tuple[Change, ...]:
    return (Change(cfg.shift_decision, "camera_zone", tuple(cfg.shifted_camera_zone)),)


def _push_cost(cfg: ConveyorConfig) -> tuple[Change, ...]:
    return (Change(cfg.shift_decision, "push_surcharge", cfg.shifted_push_surcharge),)


class ConveyorTask(TaskPlugin):
    """The paper's task: push the cubes a belt carries past the arm (SPEC §5)."""

    name = "conveyor"
    description = "the paper's conveyor belt: look at, and push off, the cubes it carries"
    Config = ConveyorConfig
    cases = {
        "regular": Case("regular", "the belt keeps its speed"),
        "speed-shift": Case(
            "speed-shift",
            "the belt speed changes to task.shift_speed "
            "(13.2) at decision task.shift_decision (1250)",
            schedule=_speed_shift,
        ),
        "devaluation": Case(
            "devaluation",
            "from decision task.shift_decision (1250) a pushed block is worth "
            "task.devalued_reward (-1) instead of +1; the cubes look the same",
            schedule=_devaluation,
        ),
        "camera-shift": Case(
            "camera-shift",
            "the camera zone moves one space downstream to task.shifted_camera_zone "
            "([2.5, 3.5)) at decision task.shift_decision (1250)",
            schedule=_camera_shift,
        ),
        "push-cost": Case(
            "push-cost",
            "from decision task.shift_decision (1250) a push costs 0.5 instead of 0.03 "
            "(task.shifted_push_surcharge 0.47 on top of task.action_cost)",
            schedule=_push_cost,
        ),
    }
    topics = {
        BLOCKS_TOPIC: _UINT32S,
        BELT_SPEED_TOPIC: _FLOAT64,
        JOINT_STATES_TOPIC: _JOINTS,
        IMAGE_TOPIC: _IMAGE,
        CAMERA_INFO_TOPIC: _CAMERA_INFO,
        BELT_ESTIMATE_TOPIC: _FLOAT64S,
    }
    #: the blocks pushed and missed so far (cumulative) and the true belt speed
    columns = (Column("blocks", BLOCKS_TOPIC, width=2), Column("belt_speed", BELT_SPEED_TOPIC))

    def make_reference(self, config: ConveyorConfig, seed: int) -> Task:
        return ReferenceConveyor(config, seed)

    def expand_settings(self, values: Mapping[str, Any]) -> dict[str, Any]:
        """``timing=NAME`` stands for the settings of a timing preset; explicit settings win."""
        values = dict(values)
        name = values.pop("timing", None)
        if name is None:
            return values
        try:
            preset = TIMING_PRESETS[str(name)]
        except KeyError:
            raise ConfigError(
                f"unknown timing {name!r}; choose {', '.join(TIMING_PRESETS)}"
            ) from None
        return {**preset, **values}

    def make_perception(self, task: Task) -> Perception:
        from tasks.perception import MemoryStates

        return MemoryStates(task.modalities)

    def observation(self, config: ConveyorConfig) -> ObservationSpec:
        from tasks.perception import MEMORY_LENGTH

        return ObservationSpec((len(MODALITIES) * MEMORY_LENGTH,), 1)

    def reward_rate_bound(self, config: ConveyorConfig, after_change: bool) -> float:
        """Every block pushed by one PA, free DNs in between: with blocks at ``f = BS/IBD``
        per second, ``f·(R − c) / (f + (1 − f·π)/δ)`` per decision (δ the DN duration, π the
        PA's; no decision latency). 0.194 at BS 8 and 0.320 at BS 13.2 with 0.1 s actions.
        ``config`` is the world as it stands (after a case's changes when ``after_change``,
        see :meth:`TaskPlugin.config_after`); a push worth no more than its cost: 0 (never
        push)."""
        net = config.push_reward - config.action_cost - config.push_surcharge
        if net <= 0:
            return 0.0
        f = config.belt_speed / config.inter_block_distance
        dn, _, pa = (d * 1e-9 for d in config.action_durations_ns)
        pushes = min(f, 1.0 / pa)  # a PA at most every π seconds
        return pushes * net / (pushes + max(0.0, 1.0 - pushes * pa) / dn)

    def summary_extras(self, task: Task) -> dict[str, Any]:
        stats = task.stats()
        return {
            "blocks_pushed": int(stats["blocks_pushed"]),
            "blocks_missed": int(stats["blocks_missed"]),
        }

    def record(self, result: StepResult, task: Task) -> tuple[TopicDatum, ...]:
        stats = task.stats()
        info = result.info
        out = [
            TopicDatum(
                BLOCKS_TOPIC,
                _UINT32S,
                ((int(stats["blocks_pushed"]), int(stats["blocks_missed"])), "pushed,missed"),
            ),
            TopicDatum(BELT_SPEED_TOPIC, _FLOAT64, float(info.get("belt_speed", 0.0))),
        ]
        samples = info.get("joint_states")  # (t_ns, names, position, velocity, effort) each
        if samples:  # every sample at the driver's rate, stamped at its own instant
            out.extend(
                TopicDatum(
                    JOINT_STATES_TOPIC, _JOINTS, tuple(sample[1:]), int(sample[0]) - result.end_ns
                )
                for sample in samples
            )
        else:
            joints = info.get("joint_state")  # (names, position, velocity, effort)
            if joints is not None:
                out.append(TopicDatum(JOINT_STATES_TOPIC, _JOINTS, joints))
        image = info.get("image")  # RGB uint8 (H, W, 3), when the camera looked
        if image is not None:
            out.append(TopicDatum(IMAGE_TOPIC, _IMAGE, image, "sensed"))
            intrinsics = info.get("camera_intrinsics")  # (fx, fy, cx, cy)
            if intrinsics is not None:
                h, w = image.shape[:2]
                out.append(
                    TopicDatum(CAMERA_INFO_TOPIC, _CAMERA_INFO, (w, h, tuple(intrinsics)), "sensed")
                )
        estimate = info.get("belt_estimate")  # (speed, variance) of the belt tracker
        if estimate is not None:
            out.append(
                TopicDatum(
                    BELT_ESTIMATE_TOPIC,
                    _FLOAT64S,
                    ((float(estimate[0]), float(estimate[1])), "speed,variance"),
                )
            )
        return tuple(out)
