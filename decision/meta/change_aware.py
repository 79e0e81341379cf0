"""Change-aware arbitration (ours): the habit acts until the world changes, then MB plans.

Definitions (one decision = one step t):

* **Reward prediction error** of the habit, from the MF values the criterion sees::

      δ_t = r_t + γ·max_a Q_MF(s_{t+1}, a) − Q_MF(s_t, a_t)        (γ term dropped at a
                                                                   trial's end)

  with Q_MF(s_t, a_t) read when MF was consulted at s_t (before MF learned from step t) and
  γ the MF expert's own discount (``gamma`` parameter, else ``gamma`` below).
* **Surprise**: two running means of |δ|, a fast one ``u_fast`` (rate ``fast_rate``) and a
  slow one ``u_slow`` (rate ``slow_rate``) that is updated only while the habit controls, so
  it measures how surprised a *reliable* habit is.
* **Change detected** (habit → MB) when ``u_fast > detect_ratio · max(u_slow, floor)``, or
  when the task's belt tracker reports ``|belt_innovation| > innovation_threshold`` (the
  PyBullet backend's normalised innovation, a signal the reference belt does not send).
  The baseline ``b = max(u_slow, floor)`` at that moment is kept.
* **Habit reliable again** (MB → habit) when MB has controlled for at least ``min_hold``
  decisions and ``u_fast ≤ back_ratio · b``: the habit, which keeps learning from every
  transition while MB acts, is no more surprised than before the change. After ``max_hold``
  decisions MB hands back anyway and the baseline restarts (the world may have settled at a
  noisier level).

The run starts under MB (no habit is reliable before it is learned). In that first phase
there is no baseline yet: ``u_slow`` is updated under MB too, and MB hands over once it has
held ``min_hold`` decisions and ``u_fast ≤ back_ratio · max(u_slow, floor)``, i.e. the
habit's surprise has stopped growing.
MF is consulted every decision (its values feed δ); MB only under MB control, so the
decision's latency is MF's, plus MB's while MB controls.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from decision.base import Consult, Decision, MetaController, param
from decision.meta.common import sequential_latency


@dataclass(frozen=True)
class ChangeAwareParams:
    fast_rate: float = param(0.05, 0.0, 1.0, lo_open=True, doc="rate of the fast mean of |δ|")
    slow_rate: float = param(0.005, 0.0, 1.0, lo_open=True, doc="rate of the slow mean of |δ|")
    detect_ratio: float = param(2.0, 1.0, None, doc="change when u_fast > ratio·baseline")
    back_ratio: float = param(
        1.25, 0.0, None, lo_open=True, doc="habit reliable when u_fast ≤ ratio·baseline"
    )
    floor: float = param(0.02, 0.0, None, lo_open=True, doc="smallest baseline surprise |δ|")
    innovation_threshold: float = param(
        3.0, 0.0, None, lo_open=True, doc="|belt_innovation| that signals a change"
    )
    min_hold: int = param(50, 0, None, doc="decisions MB keeps control at least")
    max_hold: int = param(1000, 1, None, doc="decisions after which MB hands back anyway")
    gamma: float = param(0.9999, 0.0, 1.0, doc="γ of δ when the MF expert has none")
    start_with_mb: bool = param(True, doc="MB controls until the habit is first reliable")


class ChangeAware(MetaController):
    """MF by default; MB from a detected change until the habit is reliable again."""

    name = "change-aware"
    Params = ChangeAwareParams
    roles = {"mf": "mf", "mb": "mb"}

    def __init__(self, experts, params, rng, n_actions) -> None:  # type: ignore[no-untyped-def]
        super().__init__(experts, params, rng, n_actions)
        self.gamma = float(getattr(self.experts["mf"].params, "gamma", params.gamma))
        self.u_fast = 0.0
        self.u_slow = 0.0
        self.mode = "mb" if params.start_with_mb else "mf"
        self.baseline = params.floor
        self.held = 0
        self.changes = 0
        self.first_phase = self.mode == "mb"  # learning the habit: no baseline yet
        self._last: tuple[float, float, bool] | None = None  # (Q(s,a), r, terminal)
        self._q_sa = 0.0

    def _surprise(self, values_now: np.ndarray) -> None:
        if self._last is None:
            return
        q_sa, reward, terminal = self._last
        future = 0.0 if terminal else self.gamma * float(np.maximum.reduce(values_now))
        delta = abs(reward + future - q_sa)
        p = self.params
        self.u_fast += p.fast_rate * (delta - self.u_fast)
        if self.mode == "mf" or self.first_phase:
            self.u_slow += p.slow_rate * (delta - self.u_slow)

    def _update_mode(self) -> None:
        p = self.params
        if self.mode == "mf":
            innovation = abs(float(self.signals.get("belt_innovation", 0.0)))
            base = max(self.u_slow, p.floor)
            if self.u_fast > p.detect_ratio * base or innovation > p.innovation_threshold:
                self.mode, self.baseline, self.held = "mb", base, 0
                self.changes += 1
            return
        self.held += 1
        reference = max(self.u_slow, p.floor) if self.first_phase else self.baseline
        if self.held >= p.max_hold:
            self.mode, self.u_slow = "mf", self.u_fast  # settle at the new noise level
        elif self.held >= p.min_hold and self.u_fast <= p.back_ratio * reference:
            self.mode = "mf"
        if self.mode == "mf":
            self.first_phase = False

    def decide(self, state: int, consult: Consult) -> Decision:
        habit = consult("mf")
        self._surprise(habit.values)
        self._update_mode()
        info = {"u_fast": self.u_fast, "u_slow": self.u_slow, "changes": self.changes}
        if self.mode == "mf":
            decision = Decision(habit.action, "mf", habit.latency_s, habit.probs, info)
        else:
            plan = consult("mb")
            decision = Decision(
                plan.action, "mb", sequential_latency(habit, plan), plan.probs, info
            )
        self._q_sa = float(habit.values[decision.action])
        return decision

    def learn(
        self,
        state: int,
        action: int,
        reward: float,
        next_state: int,
        terminal: bool,
        decision: Decision,
    ) -> None:
        self._last = (self._q_sa, float(reward), bool(terminal))
