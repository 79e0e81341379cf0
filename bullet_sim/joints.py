"""Joint states at a driver's rate: what ``/joint_states`` would carry from a real UR5.

Apart from the world because sampling only reads the arm: it never changes the physics, so
it can be switched off (:meth:`JointSampler.set_rate`) when nothing records the samples. A
sample stamped between two physics states is interpolated between them (a driver reads the
joints at its own instants, not at the simulator's), whether the states were integrated or
replayed from a recording (:mod:`bullet_sim.replay`).
"""

from __future__ import annotations

import bisect
from collections.abc import Callable, Sequence

from tasks.base import NS_PER_S
from urdf.ur5 import JOINT_NAMES

#: joint-state sampling rate: the UR CB-series driver's 125 Hz (the e-series publishes 500)
JOINT_STATE_HZ = 125.0

#: a joint-state sample: (stamp ns, names, position, velocity, effort)
JointSample = tuple[int, tuple[str, ...], tuple[float, ...], tuple[float, ...], tuple[float, ...]]
#: a physics state of the arm: (position, velocity, effort)
ArmState = tuple[Sequence[float], Sequence[float], Sequence[float]]


def period_ns(hz: float) -> int:
    """The sampling period of ``hz`` samples per second (0: no sampling)."""
    return round(NS_PER_S / hz) if hz > 0 else 0


class JointSampler:
    """The joint-state samples of one step, stamped at the driver's instants.

    Args:
        hz: samples per sim second (0: none).
    """

    def __init__(self, hz: float) -> None:
        self.period_ns = period_ns(hz)
        self.reset()

    def set_rate(self, hz: float) -> None:
        self.period_ns = period_ns(hz)

    def reset(self) -> None:
        """Start a run: the first sample is stamped at t = 0."""
        self.next_ns = 0  # the next sample's stamp
        self.samples: list[JointSample] = []

    def start_step(self) -> None:
        """A new step's samples (the last step's are the caller's now)."""
        self.samples = []

    def due_before(self, t_ns: int) -> bool:
        """A sample is stamped before ``t_ns``."""
        return bool(self.period_ns) and self.next_ns < t_ns

    def hold(self, upto_ns: int, arm_state: Callable[[], tuple]) -> None:
        """Sample every driver instant before ``upto_ns`` not sampled yet, all from the state
        now (``arm_state()``: names, position, velocity, effort). The physics state holds until
        the next step (zero-order hold), so this is called before every step and before the
        clock jumps."""
        period = self.period_ns
        if not period or self.next_ns >= upto_ns:
            return
        names, q, qd, tau = arm_state()
        sample = (names, tuple(q), tuple(qd), tuple(tau))
        while self.next_ns < upto_ns:
            self.samples.append((self.next_ns, *sample))
            self.next_ns += period

    def between(self, t_a: int, t_b: int, a: ArmState, b: ArmState) -> None:
        """The samples stamped in [t_a, t_b), one step from state ``a`` to state ``b``:
        positions and velocities interpolated linearly to the stamp, the effort that of the
        step (the torque the motors applied during it)."""
        names = JOINT_NAMES
        qa, va, _ = a
        qb, vb, tau = b
        span = t_b - t_a
        tau = tuple(tau)
        append, period, stamp = self.samples.append, self.period_ns, self.next_ns
        while stamp < t_b:  # (one sample a step at the default rates)
            f = (stamp - t_a) / span
            append(
                (
                    stamp,
                    names,
                    tuple([x + f * (y - x) for x, y in zip(qa, qb, strict=True)]),
                    tuple([x + f * (y - x) for x, y in zip(va, vb, strict=True)]),
                    tau,
                )
            )
            stamp += period
        self.next_ns = stamp

    def along_steps(self, start_ns: int, dt_ns: int, states: Sequence[ArmState]) -> None:
        """The samples of recorded states one step ``dt_ns`` apart from ``start_ns`` on."""
        if not self.period_ns:
            return
        end = start_ns + (len(states) - 1) * dt_ns
        while self.next_ns < end:
            i = (self.next_ns - start_ns) // dt_ns
            self.between(start_ns + i * dt_ns, start_ns + (i + 1) * dt_ns, states[i], states[i + 1])

    def along_times(
        self, start_ns: int, times: Sequence[int], states: Sequence[ArmState], upto_ns: int
    ) -> None:
        """The samples before ``upto_ns`` of recorded states at ``start_ns + times[i]``."""
        if not self.period_ns:
            return
        while self.next_ns < upto_ns:
            i = bisect.bisect_right(times, self.next_ns - start_ns) - 1
            self.between(start_ns + times[i], start_ns + times[i + 1], states[i], states[i + 1])
