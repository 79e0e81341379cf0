"""``habitbench ros sim``: the task as a ROS 1 node.

Per executed action it publishes, in this order, the executed action, the perception, the
reward, the block counters, the belt speed, the backend's extras (joint states, camera image
and info, belt tracker), ``/clock`` at the action's end, a step marker and the new state
(topics in :mod:`recording.topics`, table in ``docs/ros.md``). It takes actions from
``/habitbench/action_cmd`` (std_msgs/String: exactly DN, LC or PA).

Modes:

* ``lockstep``: the sim waits for each action; the decision time charged before it is the
  latency the controller published for it (0 for an action from a shell). Deterministic.
* ``realtime``: sim time runs at ``rate`` sim seconds per wall second on its own; the time a
  controller takes is charged as it passes, and an action lasts its duration in wall time.

An action that arrives while another executes (or waits to) is queued, up to ``queue``
actions; beyond, it is refused with a log line.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from dataclasses import asdict
from typing import Any

import numpy as np

import habitbench
from decision.layer import PLANNING_ROLE
from habitbench.episode import Episode, Step
from recording import BagRecorder, Messages
from recording import topics as T
from recording.writer import IMAGE_TYPES
from ros1_bridge.protocol import (
    STEP_KIND_RESET,
    STEP_KIND_STEP,
    ActionQueue,
    MonotonicClock,
    encode_step,
)
from ros1_bridge.sim_clock import RealtimeClock
from ros1_bridge.sim_options import SimOptions
from ros1_bridge.sim_wiring import Request, SimWiring

#: a reset waits at most this long for a driving controller's next action
RESET_WAIT_S = 5.0


class SimNode:
    """The task, its perception module and the ROS plumbing around them."""

    def __init__(self, opts: SimOptions, log: Any = None) -> None:
        opts.validate()
        self.opts = opts
        settings = {k.split(".", 1)[1]: v for k, v in opts.sets.items()}
        #: the world half of the one loop (habitbench.episode)
        self.world = Episode(opts.task, opts.backend, opts.case, settings, opts.seed,
                             opts.decisions or None, opts.camera_images)
        self.task = self.world.task
        self.perception = self.world.perception
        self.actions = self.world.actions
        self._log_fn = log
        self.clock = MonotonicClock()
        self.queue = ActionQueue(opts.queue)
        #: publishers, subscribers, services (connected when the node has started)
        self.wiring = SimWiring(self.actions, self.queue, opts.queue, self.log)
        self.episode = 0
        self.total = 0  # decisions in the whole run (--decisions counts these)
        self.paused = opts.start_paused
        self.stop_reason = ""
        self._stop = threading.Event()
        self.rewards: list[float] = []
        self.expert_names: list[str] = []
        self.charged_s: list[float] = []
        self.planning_s = 0.0
        self.round_trip_s: list[float] = []
        self.execute_s: list[float] = []  # wall time the sim spent on each action
        self._ready_wall = time.monotonic()
        self._first_wall: float | None = None  # wall time of the first action taken
        self._last_wall = 0.0  # ... and of the last one published
        self._cost_label = ""
        self._controller_info_written: str | None = None
        self._state = 0
        self.realtime_clock = RealtimeClock(opts.rate, opts.clock_hz, self.clock,
                                            lambda: self.task.sim_time_ns, self._publish_tick)
        self._controllers = 0
        self._reset_request: Request | None = None
        self._reset_deadline = 0.0
        self._dropped_stale = 0
        self.queued_max = 0  # most actions seen waiting behind the one taken

    # -- logging ----------------------------------------------------------------------
    def log(self, text: str) -> None:
        if self._log_fn is not None:
            self._log_fn(text)
        print(f"[habitbench sim] {text}", file=sys.stderr, flush=True)

    # -- the run ----------------------------------------------------------------------
    def run(self) -> dict[str, Any]:
        from ros1_bridge.master_watch import MasterWatch
        from ros1_bridge.ros_env import master_uri, start_node

        rospy, address = start_node("habitbench_sim", False, self.opts.master_timeout_s, self.log)
        self.wiring.connect(rospy, self.world.plugin.topics)
        self.log(f"node {rospy.get_name()} bound to {address or 'all interfaces'}, master "
                 f"{master_uri()}, {self.opts.mode} mode")
        self.watch = MasterWatch(rospy, lambda: self.wiring.services, self.log,
                                 self.opts.master_timeout_s,
                                 lambda: self.request_stop("ROS master gone"))
        self.watch.start()
        bag = BagRecorder(self.opts.record) if self.opts.record else None
        try:
            if bag is not None:
                bag.open()
                bag.write(T.RUN_INFO, 0, Messages.string(json.dumps(self.run_info(),
                                                                    sort_keys=True)))
                bag.write(T.CLOCK, 0, Messages.clock(0))
            self.bag = bag
            self.looping = True
            self._loop()
        finally:
            self.watch.stop()
            if bag is not None:
                bag.close()
                self.log(f"bag closed: {self.opts.record} ({bag.count} messages)")
        summary = self.summary()
        try:
            self._publish_info("finished" if not self.stop_reason else "stopped")
        except Exception:
            pass
        rospy.signal_shutdown("habitbench sim done")
        return summary

    looping = False  # the node's loop runs (signals then stop it cleanly)

    @property
    def stop_requested(self) -> bool:
        return self._stop.is_set()

    def request_stop(self, reason: str) -> None:
        if not self.stop_reason:
            self.stop_reason = reason
        self._stop.set()
        self.queue.post("stop")

    def run_info(self) -> dict[str, Any]:
        spec = asdict(self.opts)
        spec["sets"] = dict(self.opts.sets)
        return {"habitbench": habitbench.__version__, "node": "sim", "spec": spec,
                "mode": self.opts.mode, "rate": self.opts.rate, "actions": list(self.actions),
                "episode": self.episode, "decisions_done": self.total}

    def _publish_info(self, status: str) -> None:
        info = {**self.run_info(), "status": status}
        w = self.wiring
        w.pub[T.RUN_INFO].publish(w.L.String(data=json.dumps(info, sort_keys=True)))

    def _loop(self) -> None:
        realtime = self.opts.mode == "realtime"
        self._publish_info("paused" if self.paused else "running")
        self._begin_episode(publish_state=not self.paused)
        tick_s = self.realtime_clock.tick_s
        next_tick = time.monotonic()
        while not self._stop.is_set():
            if self.opts.decisions and self.total >= self.opts.decisions:
                break
            self._watch_controllers()
            wait = tick_s if realtime else 0.2
            ev = self.queue.take(wait, accept_actions=not self.paused)
            if ev is not None:
                kind, payload = ev
                if kind == "stop":
                    break
                if kind == "action":
                    self.queued_max = max(self.queued_max, len(self.queue))
                    if self._reset_request is not None:
                        self._drop_stale(*payload)
                    else:
                        self._execute(*payload)
                elif kind == "reset":
                    self._request_reset(payload)
                elif kind == "pause":
                    self._pause(payload)
            if self._reset_request is not None and (
                    time.monotonic() > self._reset_deadline or not self._controller_driving()):
                self._reset(self._reset_request)
            if realtime and not self.paused and time.monotonic() >= next_tick:
                self.realtime_clock.tick(self.paused)
                next_tick = time.monotonic() + tick_s

    def _watch_controllers(self) -> None:
        n = self.wiring.action_publishers()
        if n == self._controllers:
            return
        if n == 0:
            if self.opts.mode == "lockstep":
                self.log(f"no controller publishes on {T.ACTION_CMD} any more: lockstep, "
                         f"waiting for the next action (clock held at "
                         f"{self.clock.last_ns * 1e-9:.3f} s)")
            else:
                self.log(f"no controller publishes on {T.ACTION_CMD} any more: realtime, the "
                         "belt and the clock keep running (blocks will be missed)")
        elif self._controllers == 0:
            self.log(f"{n} publisher(s) connected on {T.ACTION_CMD}")
        self._controllers = n

    def _publish_tick(self, t: int) -> None:
        """A realtime ``/clock`` tick, recorded too."""
        w = self.wiring
        w.pub[T.CLOCK].publish(w.L.Clock(clock=w.L.stamp(t)))
        if self.bag is not None:
            self.bag.write(T.CLOCK, t, Messages.clock(t))

    # -- episode control --------------------------------------------------------------
    def _begin_episode(self, publish_state: bool) -> None:
        self._state = self.perception.reset(self.task.sim_time_ns)
        self.realtime_clock.set_anchor(self.task.sim_time_ns)
        self._marker_pending = True
        if publish_state:
            self._publish_start()

    def _publish_start(self) -> None:
        data, label = encode_step(STEP_KIND_RESET, self.episode, self.world.index, False, {})
        self.wiring.pub[T.STEP].publish(self.wiring.L.float64_array(data, label))
        self._publish_state()
        self._marker_pending = False
        self._ready_wall = time.monotonic()

    def _publish_state(self) -> None:
        w = self.wiring
        w.pub[T.STATE].publish(w.L.uint8_array(self.perception.state_array(),
                                               self.perception.dims))

    def _controller_driving(self) -> bool:
        """A controller node (one that publishes latencies) is connected and acting."""
        return (self.wiring.action_publishers() > 0 and self.wiring.knows_controller()
                and not self.paused and not self._marker_pending)

    def _request_reset(self, reply: Request) -> None:
        """Reset at once, or, while a controller drives, at its next action (dropped: it was
        chosen for the old episode). A controller thus always has one action in flight."""
        if self._reset_request is not None:  # one already waits: answer this one with it
            reply.ok, reply.message = True, "a reset is already pending"
            reply.done.set()
            return
        self._reset_request = reply
        self._reset_deadline = time.monotonic() + RESET_WAIT_S

    def _drop_stale(self, action: int, caller: str, arrived: float) -> None:
        self.wiring.paired(caller)  # keep the per-controller pairing aligned
        self._dropped_stale += 1
        self._reset(self._reset_request)

    def _reset(self, reply: Request) -> None:
        self._reset_request = None
        before = self.task.sim_time_ns
        if self.opts.mode == "realtime":
            before = max(before, self.realtime_clock.task_now_ns(self.paused))
        cleared = self.queue.clear()
        for _, caller, _ in cleared:
            self.wiring.paired(caller)  # consume what its sender published with it
        dropped = len(cleared)
        self.world.begin()  # the world as configured: a case's changes are undone
        self.clock.on_reset(before, self.task.sim_time_ns)
        self.episode += 1
        t = self.clock.at(self.task.sim_time_ns)
        w = self.wiring
        w.pub[T.CLOCK].publish(w.L.Clock(clock=w.L.stamp(t)))
        self._publish_info("paused" if self.paused else "running")
        self._begin_episode(publish_state=not self.paused)
        reply.ok = True
        stale = self._dropped_stale
        self._dropped_stale = 0
        reply.message = (f"episode {self.episode} started at sim time {t * 1e-9:.6f} s"
                         + (f"; {dropped} queued action(s) dropped" if dropped else "")
                         + ("; the controller's action for the old episode was dropped"
                            if stale else ""))
        self.log(reply.message)
        reply.done.set()

    def _pause(self, reply: Request) -> None:
        want = bool(reply.arg)
        if want and not self.paused:
            self.realtime_clock.hold()
            self.paused = True
            reply.message = "paused"
        elif not want and self.paused:
            self.paused = False
            self.realtime_clock.release()
            if self._marker_pending:
                self._publish_start()
            reply.message = "resumed"
        else:
            reply.message = "already " + ("paused" if want else "running")
        reply.ok = True
        self._publish_info("paused" if self.paused else "running")
        self.log(reply.message)
        reply.done.set()

    # -- one action -------------------------------------------------------------------
    def _execute(self, action: int, caller: str, arrived: float) -> None:
        t_start = time.monotonic()
        self._step(action, caller, arrived)
        self.execute_s.append(time.monotonic() - t_start)

    def _step(self, action: int, caller: str, arrived: float) -> None:
        opts, task = self.opts, self.task
        L, pub = self.wiring.L, self.wiring.pub
        self.round_trip_s.append(arrived - self._ready_wall)
        if self._first_wall is None:
            self._first_wall = time.monotonic()
        latency, expert, cost = self.wiring.paired(caller)
        t0_task = task.sim_time_ns
        if opts.mode == "lockstep":
            decision_s = latency or 0.0
        else:
            decision_s = max(0, self.realtime_clock.task_now_ns(self.paused) - t0_task) * 1e-9
        step = self.world.step(action, decision_s)  # the case's change, if due, first
        result = step.result
        if opts.mode == "realtime":
            self.realtime_clock.wait_until(result.end_ns, self.paused, self._stop)
        t0, t1 = self.clock.peek(t0_task), self.clock.peek(result.end_ns)
        roles = cost.layout.dim[0].label if cost is not None and cost.layout.dim else ""
        self._cost_label = roles or self._cost_label
        cost_data = list(cost.data) if cost is not None else \
            [-1.0] * (len(self._cost_label.split(",")) if self._cost_label else 0)
        if cost is not None and PLANNING_ROLE in roles.split(","):
            planned = cost_data[roles.split(",").index(PLANNING_ROLE)]
            self.planning_s += max(planned, 0.0)
        task_data = self.world.task_data(step)
        if self.bag is not None:
            info_text = self.wiring.controller_info
            if info_text is not None and info_text != self._controller_info_written:
                self.bag.write(T.CONTROLLER_INFO, t0, Messages.string(info_text))
                self._controller_info_written = info_text
            # the runner's per-decision record, stamped in published time
            self.bag.write_decision(self.world.record(step, expert, decision_s, cost_data,
                                                      self._cost_label, self.clock.peek,
                                                      task_data))
        # publish: outcome first, then clock, then marker and state (what a controller waits
        # for)
        pub[T.ACTION].publish(L.String(data=self.actions[action]))
        pub[T.PERCEPTION].publish(L.uint8_array(np.asarray(result.perceptions, np.uint8),
                                                [("perception", len(result.perceptions))]))
        pub[T.REWARD].publish(L.Float64(data=float(result.reward)))
        self._publish_task_data(step, task_data, t1)
        pub[T.CLOCK].publish(L.Clock(clock=L.stamp(self.clock.at(result.end_ns))))
        self.rewards.append(float(result.reward))
        self.expert_names.append(expert)
        self.charged_s.append(decision_s)
        self.total += 1
        self._state = step.next_state
        data, label = encode_step(STEP_KIND_STEP, self.episode, self.world.index,
                                  result.terminal, dict(result.info.get("signals", {})))
        pub[T.STEP].publish(L.float64_array(data, label))
        self._publish_state()
        if result.terminal:  # a trial ended: the controller learns it, then a fresh start
            self._state = self.world.next_trial()
            self._publish_start()
        self.realtime_clock.set_anchor(result.end_ns)
        self._ready_wall = self._last_wall = time.monotonic()

    def _publish_task_data(self, step: Step, task_data: Any, t1: int) -> None:
        """The task's own topics, stamped as in the bag (camera data when it looked)."""
        sensed = step.result.sense_time_ns
        t_sensed = self.clock.peek(sensed) if sensed else t1
        w = self.wiring
        for datum in task_data:
            if datum.msgtype in IMAGE_TYPES and not self.opts.camera_images:
                continue
            t = t_sensed if datum.stamp == "sensed" else t1
            w.pub[datum.topic].publish(w.L.build(datum.msgtype, datum.value, t))

    # -- result -----------------------------------------------------------------------
    def summary(self) -> dict[str, Any]:
        n = len(self.rewards)
        stats = self.task.stats()
        rt = np.asarray(self.round_trip_s[1:] or [0.0]) * 1e3  # first waits for start-up
        wall = self._last_wall - self._first_wall if self._first_wall is not None else 0.0
        extra = {"status": "stopped: " + self.stop_reason if self.stop_reason else "ok",
                 "mode": self.opts.mode, "episodes": self.episode + 1,
                 "queued_max": self.queued_max,
                 "task_stats": stats,
                 "wall_s": wall,
                 # the first action waits for the controller to start: not counted
                 "decisions_per_s": (n - 1) / wall if n > 1 and wall > 0 else 0.0,
                 "execute_ms": {"mean": float(np.mean(self.execute_s or [0.0])) * 1e3,
                                "median": float(np.median(self.execute_s or [0.0])) * 1e3},
                 "round_trip_ms": {"mean": float(np.mean(rt)), "median": float(np.median(rt)),
                                   "p99": float(np.percentile(rt, 99)),
                                   "max": float(rt.max())}}
        sim_s = self.clock.last_ns * 1e-9
        if not n:
            return {"decisions": 0, **extra}
        return self.world.summary(self.rewards, self.expert_names, self.charged_s,
                                  self.planning_s, sim_s, extra)

    def close(self) -> None:
        self.world.close()
