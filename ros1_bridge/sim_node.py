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
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import habitbench
from decision.layer import PLANNING_ROLE
from habitbench.episode import Episode, Step
from habitbench.errors import ConfigError
from recording import BagRecorder, Messages
from recording import topics as T
from recording.writer import IMAGE_TYPES
from ros1_bridge.protocol import (
    STEP_KIND_RESET,
    STEP_KIND_STEP,
    ActionQueue,
    MonotonicClock,
    PerCallerFifo,
    encode_step,
    parse_action,
    quote,
)
from tasks.registry import check_backend, get_case, get_task

MODES = ("lockstep", "realtime")
#: seconds the sim waits for the latency a controller published with its action
PAIR_TIMEOUT_S = 5.0
#: first action of a node never seen: how long to wait for a latency it may have sent
FIRST_PAIR_TIMEOUT_S = 0.5
#: a reset waits at most this long for a driving controller's next action
RESET_WAIT_S = 5.0


@dataclass(frozen=True)
class SimOptions:
    task: str = "conveyor"
    backend: str = "reference"
    case: str = "regular"
    seed: int = 0
    sets: Mapping[str, str] = field(default_factory=dict)
    mode: str = "lockstep"
    rate: float = 1.0
    decisions: int = 0  # 0: until stopped
    record: str | None = None
    queue: int = 16
    start_paused: bool = False
    master_timeout_s: float = 30.0
    clock_hz: float = 50.0
    camera_images: bool = True

    def validate(self) -> None:
        check_backend(self.task, self.backend)
        get_case(get_task(self.task), self.case)
        if self.mode not in MODES:
            raise ConfigError(f"unknown mode {self.mode!r}; choose {', '.join(MODES)}")
        if not self.rate > 0:
            raise ConfigError(f"--rate must be > 0, got {self.rate}")
        if self.decisions < 0:
            raise ConfigError(f"--decisions must be >= 0, got {self.decisions}")
        if self.queue < 1:
            raise ConfigError(f"--queue must be >= 1, got {self.queue}")
        bad = sorted(k for k in self.sets if not k.startswith("task."))
        if bad:
            raise ConfigError(f"the sim node takes only task.* settings, not {bad[0]!r} "
                              "(controller settings go to `habitbench ros decide`)")
        if self.record:
            path = Path(self.record)
            if path.exists():
                raise ConfigError(f"--record {path} exists; choose a new file "
                                  "(nothing overwritten)")
            if not path.parent.is_dir():
                raise ConfigError(f"--record {path}: no directory {path.parent}")


@dataclass
class _Reply:
    """A service request handed to the main loop, answered when it has been applied."""

    arg: Any = None
    done: threading.Event = field(default_factory=threading.Event)
    ok: bool = False
    message: str = ""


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
        self.latencies = PerCallerFifo()
        self.experts = PerCallerFifo()
        self.costs = PerCallerFifo()
        self._callers: dict[str, bool] = {}  # caller -> publishes latencies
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
        self._controller_info: str | None = None  # latest from a decide node
        self._controller_info_written: str | None = None
        self._state = 0
        # realtime: sim time runs from an anchor (wall, task ns) at `rate`
        self._anchor_wall = 0.0
        self._anchor_task_ns = 0
        self._controllers = 0
        self._reset_request: _Reply | None = None
        self._reset_deadline = 0.0
        self._dropped_stale = 0
        self.queued_max = 0  # most actions seen waiting behind the one taken

    # -- logging ----------------------------------------------------------------------
    def log(self, text: str) -> None:
        if self._log_fn is not None:
            self._log_fn(text)
        print(f"[habitbench sim] {text}", file=sys.stderr, flush=True)

    # -- ROS setup --------------------------------------------------------------------
    def _setup_ros(self, rospy: Any) -> None:
        from std_srvs.srv import SetBool, SetBoolResponse, Trigger, TriggerResponse

        from ros1_bridge import live_msgs as L

        self.L = L
        self.rospy = rospy
        self.pub = {t: L.publisher(t) for t in (T.CLOCK, T.ACTION, T.PERCEPTION, T.REWARD)}
        for topic, msgtype in self.world.plugin.topics.items():  # the task's own
            self.pub[topic] = L.publisher(topic, msgtype=msgtype)
        for t in (T.STATE, T.STEP, T.RUN_INFO):
            self.pub[t] = L.publisher(t, latch=True)
        self.sub_action = rospy.Subscriber(T.ACTION_CMD, rospy.AnyMsg, self._on_action,
                                           tcp_nodelay=True)
        self.sub_latency = rospy.Subscriber(T.LATENCY, L.msg_class(T.LATENCY),
                                            self._fifo_cb(self.latencies), tcp_nodelay=True)
        rospy.Subscriber(T.EXPERT, L.msg_class(T.EXPERT), self._fifo_cb(self.experts),
                         tcp_nodelay=True)
        rospy.Subscriber(T.EXPERT_COST, L.msg_class(T.EXPERT_COST), self._fifo_cb(self.costs),
                         tcp_nodelay=True)
        rospy.Subscriber(T.CONTROLLER_INFO, L.String, self._on_controller_info)

        def reset(_req: Any) -> Any:
            r = self._ask("reset")
            return TriggerResponse(success=r.ok, message=r.message)

        def pause(req: Any) -> Any:
            r = self._ask("pause", bool(req.data))
            return SetBoolResponse(success=r.ok, message=r.message)

        self.services = [rospy.Service(T.RESET_SERVICE, Trigger, reset),
                         rospy.Service(T.PAUSE_SERVICE, SetBool, pause)]

    def _ask(self, kind: str, arg: Any = None) -> _Reply:
        reply = _Reply(arg)
        self.queue.post(kind, reply)
        if not reply.done.wait(10.0):
            reply.message = f"{kind}: the sim did not answer within 10 s"
        return reply

    def _on_controller_info(self, msg: Any) -> None:
        """Kept for the bag (written by the main loop: the bag writer is not thread-safe)."""
        self._controller_info = msg.data

    def _fifo_cb(self, fifo: PerCallerFifo) -> Any:
        def cb(msg: Any) -> None:
            fifo.put(self.L.caller_of(msg), msg)
        return cb

    def _on_action(self, msg: Any) -> None:
        """Accept exactly one of the action names in a std_msgs/String; refuse the rest."""
        caller = self.L.caller_of(msg)
        msgtype = (getattr(msg, "_connection_header", None) or {}).get("type", "?")
        if msgtype != "std_msgs/String":
            self.log(f"refused a {quote(msgtype)} message on {T.ACTION_CMD} from {caller}: "
                     f"expected std_msgs/String with {' or '.join(self.actions)}")
            return
        try:
            from std_msgs.msg import String

            text = String().deserialize(msg._buff).data
        except Exception as exc:
            self.log(f"refused a malformed std_msgs/String on {T.ACTION_CMD} from {caller} "
                     f"({type(exc).__name__})")
            return
        action = parse_action(text, self.actions)
        if action is None:
            self.log(f"refused action {quote(text)} from {caller}: expected one of "
                     f"{', '.join(self.actions)}")
            return
        if not self.queue.offer(action, caller):
            self.log(f"refused action {text} from {caller}: {self.opts.queue} actions already "
                     "queued")

    # -- the run ----------------------------------------------------------------------
    def run(self) -> dict[str, Any]:
        from ros1_bridge.master_watch import MasterWatch
        from ros1_bridge.ros_env import master_uri, start_node

        rospy, address = start_node("habitbench_sim", False, self.opts.master_timeout_s, self.log)
        self._setup_ros(rospy)
        self.log(f"node {rospy.get_name()} bound to {address or 'all interfaces'}, master "
                 f"{master_uri()}, {self.opts.mode} mode")
        self.watch = MasterWatch(rospy, lambda: self.services, self.log,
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
        self.pub[T.RUN_INFO].publish(self.L.String(data=json.dumps(info, sort_keys=True)))

    def _loop(self) -> None:
        realtime = self.opts.mode == "realtime"
        self._publish_info("paused" if self.paused else "running")
        self._begin_episode(publish_state=not self.paused)
        tick_s = 1.0 / self.opts.clock_hz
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
                self._tick()
                next_tick = time.monotonic() + tick_s

    def _watch_controllers(self) -> None:
        n = self.sub_action.get_num_connections()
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

    # -- realtime clock ---------------------------------------------------------------
    def _virtual_task_ns(self) -> int:
        """Realtime: where the task's clock would be now, had it moved on its own."""
        if self.paused:
            return self._anchor_task_ns
        elapsed = time.monotonic() - self._anchor_wall
        return self._anchor_task_ns + int(elapsed * self.opts.rate * 1e9)

    def _set_anchor(self, task_ns: int) -> None:
        self._anchor_wall = time.monotonic()
        self._anchor_task_ns = task_ns

    def _tick(self) -> None:
        t = self.clock.at(max(self._virtual_task_ns(), self.task.sim_time_ns))
        self.pub[T.CLOCK].publish(self.L.Clock(clock=self.L.stamp(t)))
        if self.bag is not None:
            self.bag.write(T.CLOCK, t, Messages.clock(t))

    # -- episode control --------------------------------------------------------------
    def _begin_episode(self, publish_state: bool) -> None:
        self._state = self.perception.reset(self.task.sim_time_ns)
        self._set_anchor(self.task.sim_time_ns)
        self._marker_pending = True
        if publish_state:
            self._publish_start()

    def _publish_start(self) -> None:
        data, label = encode_step(STEP_KIND_RESET, self.episode, self.world.index, False, {})
        self.pub[T.STEP].publish(self.L.float64_array(data, label))
        self._publish_state()
        self._marker_pending = False
        self._ready_wall = time.monotonic()

    def _publish_state(self) -> None:
        self.pub[T.STATE].publish(self.L.uint8_array(self.perception.state_array(),
                                                     self.perception.dims))

    def _controller_driving(self) -> bool:
        """A controller node (one that publishes latencies) is connected and acting."""
        return (self.sub_action.get_num_connections() > 0 and any(self._callers.values())
                and not self.paused and not self._marker_pending)

    def _request_reset(self, reply: _Reply) -> None:
        """Reset at once, or, while a controller drives, at its next action (dropped: it was
        chosen for the old episode). A controller thus always has one action in flight."""
        if self._reset_request is not None:  # one already waits: answer this one with it
            reply.ok, reply.message = True, "a reset is already pending"
            reply.done.set()
            return
        self._reset_request = reply
        self._reset_deadline = time.monotonic() + RESET_WAIT_S

    def _drop_stale(self, action: int, caller: str, arrived: float) -> None:
        self._paired(caller)  # keep the per-controller pairing aligned
        self._dropped_stale += 1
        self._reset(self._reset_request)

    def _reset(self, reply: _Reply) -> None:
        self._reset_request = None
        before = self.task.sim_time_ns
        if self.opts.mode == "realtime":
            before = max(before, self._virtual_task_ns())
        cleared = self.queue.clear()
        for _, caller, _ in cleared:
            self._paired(caller)  # consume what its sender published with it
        dropped = len(cleared)
        self.world.begin()  # the world as configured: a case's changes are undone
        self.clock.on_reset(before, self.task.sim_time_ns)
        self.episode += 1
        t = self.clock.at(self.task.sim_time_ns)
        self.pub[T.CLOCK].publish(self.L.Clock(clock=self.L.stamp(t)))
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

    def _pause(self, reply: _Reply) -> None:
        want = bool(reply.arg)
        if want and not self.paused:
            self._anchor_task_ns = self._virtual_task_ns()
            self.paused = True
            reply.message = "paused"
        elif not want and self.paused:
            self.paused = False
            self._anchor_wall = time.monotonic()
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
    def _paired(self, caller: str) -> tuple[float | None, str, Any]:
        """The latency, expert and cost the controller ``caller`` published for this action."""
        known = self._callers.get(caller)
        if known is False:
            return None, "external", None
        latency = self.latencies.take(caller, PAIR_TIMEOUT_S if known else FIRST_PAIR_TIMEOUT_S)
        if latency is None:
            if known:
                self.log(f"no latency from {caller} for its action within {PAIR_TIMEOUT_S} s; "
                         "charging 0")
            else:
                self._callers[caller] = False
            return None, "external", None
        self._callers[caller] = True
        expert = self.experts.take(caller, 1.0)
        cost = self.costs.take(caller, 1.0)
        return float(latency.data), (expert.data if expert else "unknown"), cost

    def _execute(self, action: int, caller: str, arrived: float) -> None:
        t_start = time.monotonic()
        self._step(action, caller, arrived)
        self.execute_s.append(time.monotonic() - t_start)

    def _step(self, action: int, caller: str, arrived: float) -> None:
        opts, task, L, pub = self.opts, self.task, self.L, self.pub
        self.round_trip_s.append(arrived - self._ready_wall)
        if self._first_wall is None:
            self._first_wall = time.monotonic()
        latency, expert, cost = self._paired(caller)
        t0_task = task.sim_time_ns
        if opts.mode == "lockstep":
            decision_s = latency or 0.0
        else:
            decision_s = max(0, self._virtual_task_ns() - t0_task) * 1e-9
        step = self.world.step(action, decision_s)  # the case's change, if due, first
        result = step.result
        if opts.mode == "realtime":
            self._wait_until(result.end_ns)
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
            info_text = self._controller_info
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
        self._set_anchor(result.end_ns)
        self._ready_wall = self._last_wall = time.monotonic()

    def _wait_until(self, end_task_ns: int) -> None:
        """Realtime: let the action take its duration in wall time, /clock ticking."""
        tick_s = 1.0 / self.opts.clock_hz
        while not self._stop.is_set():
            now = self._virtual_task_ns()
            if now >= end_task_ns:
                return
            left_s = (end_task_ns - now) * 1e-9 / self.opts.rate
            time.sleep(min(tick_s, left_s))
            if self._virtual_task_ns() < end_task_ns:
                self._tick()

    def _publish_task_data(self, step: Step, task_data: Any, t1: int) -> None:
        """The task's own topics, stamped as in the bag (camera data when it looked)."""
        sensed = step.result.sense_time_ns
        t_sensed = self.clock.peek(sensed) if sensed else t1
        for datum in task_data:
            if datum.msgtype in IMAGE_TYPES and not self.opts.camera_images:
                continue
            t = t_sensed if datum.stamp == "sensed" else t1
            self.pub[datum.topic].publish(self.L.build(datum.msgtype, datum.value, t))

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
