"""``habitbench ros sim``: the task as a ROS 1 node.

Per executed action it publishes, in this order, the executed action, the perception, the
reward, the block counters, the belt speed, the backend's extras (joint states, camera image
and info, belt tracker), ``/clock`` at the action's end, a step marker and the new state
(topics in :mod:`recording.topics`, table in ``docs/ros.md``). It takes actions from
``/habitbench/action_cmd`` (std_msgs/String: exactly one of the task's action names, e.g. DN, LC
or PA).

Modes:

* ``lockstep``: the sim waits for each action; the decision time charged before it is the
  latency the controller published for it (0 for an action from a shell). Deterministic.
* ``realtime``: sim time runs at ``rate`` sim seconds per wall second on its own; the time a
  controller takes is charged as it passes, and an action lasts its duration in wall time.

An action that arrives while another executes (or waits to) is queued, up to ``queue``
actions; beyond, it is refused with a log line.

This module steps: it runs the main loop and executes one action at a time. Its parts are
apart, one job each: the options (:mod:`ros1_bridge.sim_options`), the ROS side
(:mod:`ros1_bridge.sim_wiring`), episodes, reset and pause (:mod:`ros1_bridge.sim_control`)
and realtime sim time (:mod:`ros1_bridge.sim_clock`).
"""

from __future__ import annotations

import dataclasses
import json
import sys
import threading
import time
from dataclasses import asdict
from typing import Any

import numpy as np

import habitbench
from decision.layer import PLANNING_ROLE
from habitbench.loop.episode import Episode, Step
from recording import BagRecorder, Messages
from recording import topics as T
from recording.run_log import RunLog
from recording.writer import IMAGE_TYPES
from ros1_bridge.protocol import STEP_KIND_STEP, ActionQueue, MonotonicClock, encode_step
from ros1_bridge.sim_clock import RealtimeClock
from ros1_bridge.sim_control import EpisodeControl
from ros1_bridge.sim_options import SimOptions
from ros1_bridge.sim_wiring import SimWiring

__all__ = ["SimNode", "SimOptions"]  # SimOptions: where the command line and tests find it


class SimNode:
    """The task, its perception module and the ROS plumbing around them.

    Args:
        opts: what to run and how (validated here).
        log: also given each log line (they always go to stderr).

    Raises:
        ConfigError: invalid options.
    """

    def __init__(self, opts: SimOptions, log: Any = None) -> None:
        opts.validate()
        self.opts = opts
        settings = {k.split(".", 1)[1]: v for k, v in opts.sets.items()}
        #: the world half of the one loop (habitbench.loop.episode)
        self.world = Episode(
            opts.task,
            opts.backend,
            opts.case,
            settings,
            opts.seed,
            opts.decisions or None,
            opts.camera_images,
        )
        self.task = self.world.task
        self.perception = self.world.perception
        self.actions = self.world.actions
        self._log_fn = log
        self.clock = MonotonicClock()
        self.queue = ActionQueue(opts.queue)
        #: publishers, subscribers, services (connected when the node has started)
        self.wiring = SimWiring(self.actions, self.queue, opts.queue, self.log)
        self.total = 0  # decisions in the whole run (--decisions counts these)
        self.stop_reason = ""
        self._stop = threading.Event()
        self.planning_s = 0.0
        self.round_trip_s: list[float] = []
        self.execute_s: list[float] = []  # wall time the sim spent on each action
        self._first_wall: float | None = None  # wall time of the first action taken
        self._last_wall = 0.0  # ... and of the last one published
        self._cost_label = ""
        self._controller_info_written: str | None = None
        self.realtime_clock = RealtimeClock(
            opts.rate, opts.clock_hz, self.clock, lambda: self.task.sim_time_ns, self._publish_tick
        )
        #: episodes, reset and pause (applied by the main loop)
        self.control = EpisodeControl(
            self.world,
            opts.mode,
            opts.start_paused,
            self.clock,
            self.realtime_clock,
            self.wiring,
            self.queue,
            self._publish_info,
            self.log,
        )
        self.queued_max = 0  # most actions seen waiting behind the one taken
        #: the run's books (run info, records digest, series); its bag is set when it runs
        self.log_book = RunLog(self.run_info)

    # -- logging ----------------------------------------------------------------------
    def log(self, text: str) -> None:
        """Write a log line to stderr (and to the ``log`` given)."""
        if self._log_fn is not None:
            self._log_fn(text)
        print(f"[habitbench sim] {text}", file=sys.stderr, flush=True)

    # -- the run ----------------------------------------------------------------------
    def run(self) -> dict[str, Any]:
        """Start the node, run until stopped or ``decisions`` are done, and shut it down.

        Returns:
            The run's summary (as :meth:`summary`).
        """
        from ros1_bridge.master_watch import MasterWatch
        from ros1_bridge.ros_env import master_uri, start_node

        rospy, address = start_node("habitbench_sim", False, self.opts.master_timeout_s, self.log)
        self.wiring.connect(rospy, self.world.plugin.topics)
        self._connect_scene(rospy)
        self.log(
            f"node {rospy.get_name()} bound to {address or 'all interfaces'}, master "
            f"{master_uri()}, {self.opts.mode} mode"
        )
        self.watch = MasterWatch(
            rospy,
            lambda: self.wiring.services,
            self.log,
            self.opts.master_timeout_s,
            lambda: self.request_stop("ROS master gone"),
        )
        self.watch.start()
        bag = BagRecorder(self.opts.record, self.opts.bag_compression) if self.opts.record else None
        self.log_book.bag = bag
        try:
            if bag is not None:
                bag.open()
            self.log_book.begin()  # the run info and /clock 0 (into the bag, if any)
            self.bag = bag
            self.looping = True
            self._loop()
            self.publish_scene(always=True)  # the world as the run left it (latched)
        finally:
            self.watch.stop()
            self.log_book.end(  # the run's end, into the bag (if any)
                self.clock.last_ns,
                status="finished" if not self.stop_reason else "stopped",
                stop_reason=self.stop_reason,
            )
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
        """A stop was asked for (signal, lost master)."""
        return self._stop.is_set()

    def request_stop(self, reason: str) -> None:
        """Stop the loop (from any thread); the first reason given is kept.

        Args:
            reason: why, for the summary's status.
        """
        if not self.stop_reason:
            self.stop_reason = reason
        self._stop.set()
        self.queue.post("stop")

    def run_info(self) -> dict[str, Any]:
        """What runs: version, options, mode, actions and progress (bag and topic)."""
        spec = asdict(self.opts)
        spec["sets"] = dict(self.opts.sets)
        return {
            "habitbench": habitbench.__version__,
            "node": "sim",
            "spec": spec,
            "mode": self.opts.mode,
            "rate": self.opts.rate,
            "actions": list(self.actions),
            "episode": self.control.episode,
            "decisions_done": self.total,
        }

    def _publish_info(self, status: str) -> None:
        # clock_ns: the last /clock published, so that a recorder on another connection can
        # wait for it before it closes (topics travel on separate connections)
        info = self.log_book.status(self.clock.last_ns, status=status, stop_reason=self.stop_reason)
        w = self.wiring
        w.pub[T.RUN_INFO].publish(w.L.String(data=json.dumps(info, sort_keys=True)))

    def _loop(self) -> None:
        """Take actions and service requests one at a time; tick ``/clock`` in realtime."""
        realtime = self.opts.mode == "realtime"
        control = self.control
        self._publish_info(control.status)
        control.begin_episode(publish_state=not control.paused)
        tick_s = self.realtime_clock.tick_s
        next_tick = time.monotonic()
        while not self._stop.is_set():
            if self.opts.decisions and self.total >= self.opts.decisions:
                break
            control.watch_controllers()
            wait = tick_s if realtime else 0.2
            ev = self.queue.take(wait, accept_actions=not control.paused)
            if ev is None and self._scene_stale:
                self.publish_scene(always=True)  # idle: the world as it is now, not as throttled
            if ev is not None:
                kind, payload = ev
                if kind == "stop":
                    break
                if kind == "action":
                    self.queued_max = max(self.queued_max, len(self.queue))
                    if control.reset_request is not None:
                        control.drop_stale(*payload)
                    else:
                        self._execute(*payload)
                elif kind == "reset":
                    control.request_reset(payload)
                elif kind == "pause":
                    control.pause(payload)
            if control.reset_due():
                control.apply_reset()
                self.publish_scene()
            if realtime and not control.paused and time.monotonic() >= next_tick:
                self.realtime_clock.tick(control.paused)
                next_tick = time.monotonic() + tick_s

    def _publish_tick(self, t: int) -> None:
        """A realtime ``/clock`` tick, recorded too."""
        w = self.wiring
        w.pub[T.CLOCK].publish(w.L.Clock(clock=w.L.stamp(t)))
        if self.bag is not None:
            self.bag.write(T.CLOCK, t, Messages.clock(t))

    # -- what RViz shows ---------------------------------------------------------------
    def _connect_scene(self, rospy: Any) -> None:
        """``robot_description`` (the URDF the world loads, PyBullet backend: with
        ``/joint_states``, what ``robot_state_publisher`` needs for TF) and the latched
        marker topic of the belt, the zones and the cubes (any conveyor backend)."""
        from habitbench.loop.render import robot_description, scene_of

        self._scene_of = scene_of
        urdf = robot_description(self.task)
        if urdf is not None:
            rospy.set_param(T.ROBOT_DESCRIPTION, urdf)
            self.log(f"set /{T.ROBOT_DESCRIPTION} ({len(urdf)} characters of URDF)")
        self._markers = None
        if scene_of(self.task) is not None:
            try:
                self._markers = self.wiring.L.marker_publisher(T.MARKERS)
            except ImportError as exc:  # the bridge runs on without the markers
                self.log(
                    f"no {T.MARKERS} ({exc.name} missing: apt-get install "
                    "python3-visualization-msgs python3-geometry-msgs)"
                )
                return
            self.publish_scene(always=True)

    #: markers per wall second at most (RViz draws at 30 fps; a lockstep sim runs hundreds of
    #: actions a second, and every subscriber, ``rosbag record -a`` too, would take them all)
    MARKER_HZ = 30.0
    _scene_wall = -1e9
    #: a scene was left unpublished by the rate limit: the loop publishes it when idle, so
    #: the latched markers (what RViz and late subscribers get) never show a past world
    _scene_stale = False

    def publish_scene(self, always: bool = False) -> None:
        """The scene's markers now, while someone listens and at most :attr:`MARKER_HZ` a
        second; ``always``: now in any case (the latched first and last)."""
        pub = getattr(self, "_markers", None)
        if pub is None:
            return
        now = time.monotonic()
        if not always and (
            not pub.get_num_connections() or now - self._scene_wall < 1.0 / self.MARKER_HZ
        ):
            self._scene_stale = True
            return
        self._scene_wall = now
        self._scene_stale = False
        scene = self._scene_of(self.task)
        if scene is not None:
            pub.publish(self.wiring.L.marker_array(scene))

    # -- one action -------------------------------------------------------------------
    def _execute(self, action: int, caller: str, arrived: float) -> None:
        t_start = time.monotonic()
        self._step(action, caller, arrived)
        self.execute_s.append(time.monotonic() - t_start)

    def _step(self, action: int, caller: str, arrived: float) -> None:
        """Charge the decision time, execute the action, record it and publish it."""
        opts, task, control = self.opts, self.task, self.control
        L, pub = self.wiring.L, self.wiring.pub
        self.round_trip_s.append(arrived - control.ready_wall)
        if self._first_wall is None:
            self._first_wall = time.monotonic()
        latency, expert, cost = self.wiring.paired(caller)
        t0_task = task.sim_time_ns
        if opts.mode == "lockstep":
            decision_s = latency or 0.0
        else:
            decision_s = max(0, self.realtime_clock.task_now_ns(control.paused) - t0_task) * 1e-9
        step = self.world.step(action, decision_s)  # the case's change, if due, first
        result = step.result
        if opts.mode == "realtime":
            self.realtime_clock.wait_until(result.end_ns, control.paused, self._stop)
        t0, t1 = self.clock.peek(t0_task), self.clock.peek(result.end_ns)
        roles = cost.layout.dim[0].label if cost is not None and cost.layout.dim else ""
        self._cost_label = roles or self._cost_label
        cost_data = (
            list(cost.data)
            if cost is not None
            else [-1.0] * (len(self._cost_label.split(",")) if self._cost_label else 0)
        )
        if cost is not None and PLANNING_ROLE in roles.split(","):
            planned = cost_data[roles.split(",").index(PLANNING_ROLE)]
            self.planning_s += max(planned, 0.0)
        task_data = self.world.task_data(step)
        # the per-decision record (with its index), stamped in published time: written to
        # the sim's bag and published, so that any recording of the wire joins by index
        record = self.world.record(
            step,
            expert,
            decision_s,
            cost_data,
            self._cost_label,
            self.clock.peek,
            task_data,
            index=self.total,
            episode=control.episode,
        )
        record = dataclasses.replace(record, by=caller)
        if self.bag is not None:
            info_text = self.wiring.controller_info
            if info_text is not None and info_text != self._controller_info_written:
                self.bag.write(T.CONTROLLER_INFO, t0, Messages.string(info_text))
                self._controller_info_written = info_text
        text = self.log_book.decision(record)
        # publish: outcome first, then clock, then marker and state (what a controller waits
        # for)
        pub[T.DECISION].publish(L.String(data=text.decode()))
        pub[T.ACTION].publish(L.String(data=self.actions[action]))
        pub[T.PERCEPTION].publish(
            L.uint8_array(
                np.asarray(result.perceptions, np.uint8), [("perception", len(result.perceptions))]
            )
        )
        pub[T.REWARD].publish(L.Float64(data=float(result.reward)))
        self._publish_task_data(step, task_data, t1)
        pub[T.CLOCK].publish(L.Clock(clock=L.stamp(self.clock.at(result.end_ns))))
        self.total += 1
        control.state = step.next_state
        data, label = encode_step(
            STEP_KIND_STEP,
            control.episode,
            self.world.index,
            result.terminal,
            dict(result.info.get("signals", {})),
        )
        pub[T.STEP].publish(L.float64_array(data, label))
        self.publish_scene()
        control.publish_state()
        if result.terminal:  # a trial ended: the controller learns it, then a fresh start
            control.state = self.world.next_trial()
            control.publish_start()
        self.realtime_clock.set_anchor(result.end_ns)
        control.ready_wall = self._last_wall = time.monotonic()

    def _publish_task_data(self, step: Step, task_data: Any, t1: int) -> None:
        """The task's own topics, stamped as in the bag (camera data when it looked)."""
        sensed = step.result.sense_time_ns
        t_sensed = self.clock.peek(sensed) if sensed else t1
        w = self.wiring
        for datum in task_data:
            if datum.msgtype in IMAGE_TYPES and not self.opts.camera_images:
                continue
            if isinstance(datum.stamp, int):
                t = t1 + datum.stamp  # its own instant, relative to the action's end
            else:
                t = t_sensed if datum.stamp == "sensed" else t1
            w.pub[datum.topic].publish(w.L.build(datum.msgtype, datum.value, t))

    # -- result -----------------------------------------------------------------------
    def summary(self) -> dict[str, Any]:
        """The run's result, as the runner's plus the live node's timings.

        Returns:
            A JSON-able dict (``decisions`` 0 and the timings when no action was taken).
        """
        book = self.log_book
        n = book.decisions
        stats = self.task.stats()
        rt = np.asarray(self.round_trip_s[1:] or [0.0]) * 1e3  # first waits for start-up
        wall = self._last_wall - self._first_wall if self._first_wall is not None else 0.0
        extra = {
            "status": "stopped: " + self.stop_reason if self.stop_reason else "ok",
            "mode": self.opts.mode,
            "episodes": self.control.episode + 1,
            "queued_max": self.queued_max,
            "task_stats": stats,
            "wall_s": wall,
            # the first action waits for the controller to start: not counted
            "decisions_per_s": (n - 1) / wall if n > 1 and wall > 0 else 0.0,
            "execute_ms": {
                "mean": float(np.mean(self.execute_s or [0.0])) * 1e3,
                "median": float(np.median(self.execute_s or [0.0])) * 1e3,
            },
            "round_trip_ms": {
                "mean": float(np.mean(rt)),
                "median": float(np.median(rt)),
                "p99": float(np.percentile(rt, 99)),
                "max": float(rt.max()),
            },
        }
        sim_s = self.clock.last_ns * 1e-9
        if not n:
            return {"decisions": 0, **extra}
        return self.world.summary(
            book.rewards, book.experts, book.latencies, self.planning_s, sim_s, extra
        )

    def close(self) -> None:
        """Release the world (its backend may hold a physics server)."""
        self.world.close()
