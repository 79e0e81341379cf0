"""Realtime mode's sim time: the anchor it runs from, ``/clock`` ticks, waiting out an action.

The task's clock moves only while an action executes; in realtime mode sim time also passes
between actions (a controller is charged the time it takes). So it is extrapolated from the
last instant where wall time and task time were tied together (the anchor) at ``rate`` sim
seconds per wall second, and ``/clock`` is ticked while nothing executes.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from ros1_bridge.protocol import MonotonicClock


class RealtimeClock:
    """Sim time between and during actions in realtime mode.

    Args:
        rate: sim seconds per wall second.
        clock_hz: how often ``/clock`` ticks while time runs on its own.
        clock: the published clock (monotonic across resets).
        task_time_ns: the task's own clock now.
        publish: publishes (and records) a tick at a published instant in ns.
    """

    def __init__(
        self,
        rate: float,
        clock_hz: float,
        clock: MonotonicClock,
        task_time_ns: Callable[[], int],
        publish: Callable[[int], None],
    ) -> None:
        self.rate = rate
        self.tick_s = 1.0 / clock_hz
        self.clock = clock
        self._task_time_ns = task_time_ns
        self._publish = publish
        # sim time runs from an anchor (wall, task ns) at `rate`
        self.anchor_wall = 0.0
        self.anchor_task_ns = 0

    def set_anchor(self, task_ns: int) -> None:
        """Tie task time ``task_ns`` to the wall time now (the task's clock just got there)."""
        self.anchor_wall = time.monotonic()
        self.anchor_task_ns = task_ns

    def task_now_ns(self, paused: bool) -> int:
        """Where the task's clock would be now, had it moved on its own (held while paused).

        Args:
            paused: the sim is paused: time stands at the anchor.

        Returns:
            Task time in ns.
        """
        if paused:
            return self.anchor_task_ns
        elapsed = time.monotonic() - self.anchor_wall
        return self.anchor_task_ns + int(elapsed * self.rate * 1e9)

    def hold(self) -> None:
        """On pause: the anchor moves to now, so that time stands still from here."""
        self.anchor_task_ns = self.task_now_ns(False)

    def release(self) -> None:
        """On resume: time runs on from where it was held, not from when it was held."""
        self.anchor_wall = time.monotonic()

    def tick(self, paused: bool) -> None:
        """Publish ``/clock`` at the time now (never behind the task's own clock).

        Args:
            paused: the sim is paused (the tick then repeats the held time).
        """
        self._publish(self.clock.at(max(self.task_now_ns(paused), self._task_time_ns())))

    def wait_until(self, end_task_ns: int, paused: bool, stop: threading.Event) -> None:
        """Let an action take its duration in wall time, ``/clock`` ticking.

        Args:
            end_task_ns: task time at which the action ends.
            paused: the sim is paused.
            stop: set when the node stops: the wait ends at once.
        """
        while not stop.is_set():
            now = self.task_now_ns(paused)
            if now >= end_task_ns:
                return
            left_s = (end_task_ns - now) * 1e-9 / self.rate
            time.sleep(min(self.tick_s, left_s))
            if self.task_now_ns(paused) < end_task_ns:
                self.tick(paused)
