"""Episode control of the sim node: episode starts, reset and pause requests.

Apart from stepping because a reset or a pause changes what the next action means: a reset
asked for while a controller drives waits for that controller's next action and drops it (it
was chosen for the old episode), so a controller always has exactly one action in flight. All
of it runs on the main loop (requests arrive from the services through the action queue).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Hashable

from habitbench.loop.episode import Episode
from recording import topics as T
from ros1_bridge.protocol import STEP_KIND_RESET, ActionQueue, MonotonicClock, encode_step
from ros1_bridge.sim_clock import RealtimeClock
from ros1_bridge.sim_wiring import Request, SimWiring

#: a reset waits at most this long for a driving controller's next action
RESET_WAIT_S = 5.0


class EpisodeControl:
    """Which episode runs, whether it is paused, and a reset that waits to be applied.

    Args:
        world: the task, its perception and its schedule.
        mode: ``lockstep`` or ``realtime``.
        paused: start paused.
        clock: the published clock (monotonic across resets).
        realtime_clock: realtime mode's sim time (its anchor moves with each start).
        wiring: the node's publishers and subscribers.
        queue: the main loop's queue (a reset clears it).
        publish_info: publishes the run info with a status (``running``, ``paused``).
        log: writes a log line.
    """

    def __init__(
        self,
        world: Episode,
        mode: str,
        paused: bool,
        clock: MonotonicClock,
        realtime_clock: RealtimeClock,
        wiring: SimWiring,
        queue: ActionQueue,
        publish_info: Callable[[str], None],
        log: Callable[[str], None],
    ) -> None:
        self.world = world
        self.mode = mode
        self.paused = paused
        self.clock = clock
        self.realtime_clock = realtime_clock
        self.wiring = wiring
        self.queue = queue
        self.publish_info = publish_info
        self.log = log
        self.episode = 0
        #: the perception's state the controller was last given
        self.state: Hashable = 0
        #: wall time the controller was last given a state (round trips run from it)
        self.ready_wall = time.monotonic()
        self.marker_pending = False  # a start is to be published (held while paused)
        self.reset_request: Request | None = None
        self._reset_deadline = 0.0
        self._dropped_stale = 0
        self._controllers = 0

    @property
    def status(self) -> str:
        """``paused`` or ``running``, as published in the run info."""
        return "paused" if self.paused else "running"

    def watch_controllers(self) -> None:
        """Log when the first publisher of actions connects and when the last one leaves."""
        n = self.wiring.action_publishers()
        if n == self._controllers:
            return
        if n == 0:
            if self.mode == "lockstep":
                self.log(
                    f"no controller publishes on {T.ACTION_CMD} any more: lockstep, "
                    f"waiting for the next action (clock held at "
                    f"{self.clock.last_ns * 1e-9:.3f} s)"
                )
            else:
                self.log(
                    f"no controller publishes on {T.ACTION_CMD} any more: realtime, the "
                    "belt and the clock keep running (blocks will be missed)"
                )
        elif self._controllers == 0:
            self.log(f"{n} publisher(s) connected on {T.ACTION_CMD}")
        self._controllers = n

    def begin_episode(self, publish_state: bool) -> None:
        """Start the perception and the realtime anchor on the world as it is now.

        Args:
            publish_state: publish the start (marker and state) now; else when resumed.
        """
        task = self.world.task
        self.state = self.world.perception.reset(task.sim_time_ns)
        self.realtime_clock.set_anchor(task.sim_time_ns)
        self.marker_pending = True
        if publish_state:
            self.publish_start()

    def publish_start(self) -> None:
        """Publish a start marker and the state: what a controller waits for to act."""
        data, label = encode_step(STEP_KIND_RESET, self.episode, self.world.index, False, {})
        self.wiring.pub[T.STEP].publish(self.wiring.L.float64_array(data, label))
        self.publish_state()
        self.marker_pending = False
        self.ready_wall = time.monotonic()

    def publish_state(self) -> None:
        """Publish the perception's state."""
        perception, w = self.world.perception, self.wiring
        w.pub[T.STATE].publish(w.L.uint8_array(perception.state_array(), perception.dims))

    def controller_driving(self) -> bool:
        """A controller node (one that publishes latencies) is connected and acting."""
        return (
            self.wiring.action_publishers() > 0
            and self.wiring.knows_controller()
            and not self.paused
            and not self.marker_pending
        )

    def request_reset(self, reply: Request) -> None:
        """Reset at once, or, while a controller drives, at its next action (dropped: it was
        chosen for the old episode). A controller thus always has one action in flight.

        Args:
            reply: the service's request, answered when the reset is applied.
        """
        if self.reset_request is not None:  # one already waits: answer this one with it
            reply.ok, reply.message = True, "a reset is already pending"
            reply.done.set()
            return
        self.reset_request = reply
        self._reset_deadline = time.monotonic() + RESET_WAIT_S

    def reset_due(self) -> bool:
        """A reset waits and should not wait any longer (too long, or no controller drives)."""
        return self.reset_request is not None and (
            time.monotonic() > self._reset_deadline or not self.controller_driving()
        )

    def drop_stale(self, action: int, caller: str, arrived: float) -> None:
        """The action a reset waited for: drop it (it was for the old episode) and reset.

        Args:
            action: the action (unused: dropped).
            caller: the node that sent it (its latency and expert are consumed).
            arrived: wall time it arrived (unused).
        """
        self.wiring.paired(caller)  # keep the per-controller pairing aligned
        self._dropped_stale += 1
        self.apply_reset()

    def apply_reset(self) -> None:
        """Start a new episode on the world as configured and answer the pending request."""
        reply = self.reset_request
        if reply is None:
            return
        self.reset_request = None
        task = self.world.task
        before = task.sim_time_ns
        if self.mode == "realtime":
            before = max(before, self.realtime_clock.task_now_ns(self.paused))
        cleared = self.queue.clear()
        for _, caller, _ in cleared:
            self.wiring.paired(caller)  # consume what its sender published with it
        dropped = len(cleared)
        self.world.begin()  # the world as configured: a case's changes are undone
        self.clock.on_reset(before, task.sim_time_ns)
        self.episode += 1
        t = self.clock.at(task.sim_time_ns)
        w = self.wiring
        w.pub[T.CLOCK].publish(w.L.Clock(clock=w.L.stamp(t)))
        self.publish_info(self.status)
        self.begin_episode(publish_state=not self.paused)
        reply.ok = True
        stale = self._dropped_stale
        self._dropped_stale = 0
        reply.message = (
            f"episode {self.episode} started at sim time {t * 1e-9:.6f} s"
            + (f"; {dropped} queued action(s) dropped" if dropped else "")
            + ("; the controller's action for the old episode was dropped" if stale else "")
        )
        self.log(reply.message)
        reply.done.set()

    def pause(self, reply: Request) -> None:
        """Pause or resume (sim time stands still while paused) and answer the request.

        Args:
            reply: the service's request; its ``arg`` is True to pause, False to resume.
        """
        want = bool(reply.arg)
        if want and not self.paused:
            self.realtime_clock.hold()
            self.paused = True
            reply.message = "paused"
        elif not want and self.paused:
            self.paused = False
            self.realtime_clock.release()
            if self.marker_pending:
                self.publish_start()
            reply.message = "resumed"
        else:
            reply.message = "already " + ("paused" if want else "running")
        reply.ok = True
        self.publish_info(self.status)
        self.log(reply.message)
        reply.done.set()
