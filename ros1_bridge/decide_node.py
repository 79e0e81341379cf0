"""``habitbench ros decide``: the decision layer as a ROS 1 node.

It reads the state, the reward and the sim's step markers, and for each state publishes, in
this order, the chosen expert, the decision latency, the experts' costs and then the action
(``/habitbench/action_cmd``). In lockstep, the latency it publishes is the one the time model
charged (the sim charges it to sim time before the action: same result as the headless run);
in realtime it is the real wall-clock time the decision took.
"""

from __future__ import annotations

import json
import math
import sys
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import habitbench
from decision.controller import Controller
from decision.timing import TIME_MODELS
from habitbench.errors import ConfigError, HabitbenchError, RunFailed
from habitbench.limits import (
    MAX_DECISIONS,
    MAX_TIME_SCALE,
    MAX_TIMEOUT_S,
    check_count,
    check_number,
)
from habitbench.loop.config import resolve, with_task_defaults
from habitbench.loop.episode import Agent
from recording import DEFAULT_COMPRESSION, check_recording
from recording import topics as T
from ros1_bridge.protocol import Transition, TransitionAssembler, quote
from ros1_bridge.ros_env import check_record_path


@dataclass(frozen=True)
class DecideOptions:
    controller: str = "mf"
    sets: Mapping[str, str] = field(default_factory=dict)
    seed: int = 0
    time_model: str = "modelled"
    time_scale: float = 1.0
    decision_timeout_s: float | None = 30.0
    decisions: int = 0  # 0: until the sim finishes
    record: str | None = None
    master_timeout_s: float = 30.0
    connect_timeout_s: float = 30.0
    bag_compression: str = DEFAULT_COMPRESSION  # of the --record bag

    def validate(self) -> Controller:
        """Check everything that can be checked without ROS; returns the resolved controller."""
        if self.time_model not in TIME_MODELS:
            raise ConfigError(
                f"unknown time model {self.time_model!r}; choose {', '.join(TIME_MODELS)}"
            )
        check_count("--decisions", self.decisions, MAX_DECISIONS, low=0)
        check_number("--time-scale", self.time_scale, MAX_TIME_SCALE)
        for name, value in (
            ("--decision-timeout", self.decision_timeout_s),
            ("--master-timeout", self.master_timeout_s),
            ("--connect-timeout", self.connect_timeout_s),
        ):
            if value is not None:
                check_number(name, value, MAX_TIMEOUT_S)
        controller, task_params = resolve(self.controller, self.sets)
        if task_params:
            raise ConfigError(
                f"task.{sorted(task_params)[0]} is a setting of the sim node "
                "(`habitbench ros sim --set task....`), not of the controller"
            )
        check_record_path(self.record)
        check_recording(self.bag_compression)
        return controller


class DecideNode:
    """The decision layer between the sim's topics and the action topic."""

    def __init__(self, opts: DecideOptions) -> None:
        self.controller = opts.validate()
        self.opts = opts
        self._cond = threading.Condition()
        # exists from the start: latched messages arrive as soon as a subscription connects
        self.assembler = TransitionAssembler()
        self.run_info: dict[str, Any] | None = None
        self.stop_reason = ""
        self.finished = ""
        self._stop = threading.Event()
        self.decisions = 0
        self.layer: Any = None
        self.recorder: Any = None
        self._sim_connected = True

    def log(self, text: str) -> None:
        print(f"[habitbench decide] {text}", file=sys.stderr, flush=True)

    looping = False  # the node's loop runs (signals then stop it cleanly)

    @property
    def stop_requested(self) -> bool:
        return self._stop.is_set()

    def request_stop(self, reason: str, ok: bool = False) -> None:
        """Stop the loop; ``ok`` marks a normal end (the run is complete)."""
        if not self.stop_reason and not self.finished:
            if ok:
                self.finished = reason
            else:
                self.stop_reason = reason
        self._stop.set()
        with self._cond:
            self._cond.notify_all()

    # -- callbacks --------------------------------------------------------------------
    def _on_info(self, msg: Any) -> None:
        msg = self.L.as_class(msg, self.L.String)
        try:
            info = json.loads(msg.data)
        except ValueError:
            self.log(f"ignored a run_info that is not JSON: {quote(msg.data)}")
            return
        if not isinstance(info, dict) or info.get("node") != "sim":
            return
        with self._cond:
            self.run_info = info
            self._cond.notify_all()

    def _feed(self, kind: str) -> Any:
        cls = self.L.msg_class({"step": T.STEP, "state": T.STATE, "reward": T.REWARD}[kind])

        def cb(msg: Any) -> None:
            with self._cond:
                try:
                    msg = self.L.as_class(msg, cls)
                    if kind == "step":
                        self.assembler.add_marker(
                            msg.data, msg.layout.dim[0].label if msg.layout.dim else ""
                        )
                    elif kind == "state":
                        self.assembler.add_state(bytes(msg.data))
                    else:
                        reward = float(msg.data)
                        if not math.isfinite(reward):
                            self._refuse_reward(reward, msg)
                            return
                        self.assembler.add_reward(reward)
                except Exception as exc:  # noqa: BLE001 - whatever arrives, never crash
                    self.log(f"ignored a malformed {kind} message: {exc}")
                    return
                self._cond.notify_all()

        return cb

    def _refuse_reward(self, reward: float, msg: Any) -> None:
        """A NaN or infinite reward on the reward topic: nothing is learned from it, and the
        node stops (every later transition would pair with the wrong reward), naming who
        sent it."""
        sender = self.L.caller_of(msg)
        reason = (
            f"refused non-finite reward {reward!r} on {T.REWARD} from {sender}: "
            "nothing learned from it"
        )
        self.log(reason)
        self.request_stop(reason)

    # -- run --------------------------------------------------------------------------
    def run(self) -> dict[str, Any]:
        from ros1_bridge.master_watch import MasterWatch
        from ros1_bridge.ros_env import master_uri, start_node

        rospy, address = start_node("habitbench_decide", True, self.opts.master_timeout_s, self.log)
        from std_msgs.msg import String

        from ros1_bridge import live_msgs as L

        self.L = L
        me = rospy.get_name()
        self.log(
            f"node {me} bound to {address or 'all interfaces'}, master {master_uri()}, "
            f"controller {self.opts.controller}"
        )
        watch = MasterWatch(
            rospy,
            lambda: [],
            self.log,
            self.opts.master_timeout_s,
            lambda: self.request_stop("ROS master gone"),
        )
        watch.start()
        pubs = {t: L.publisher(t) for t in (T.EXPERT, T.LATENCY, T.EXPERT_COST, T.ACTION_CMD)}
        pubs[T.CONTROLLER_INFO] = L.publisher(T.CONTROLLER_INFO, latch=True)
        rospy.Subscriber(T.RUN_INFO, String, self._on_info, tcp_nodelay=True)
        self.sub_step = rospy.Subscriber(
            T.STEP, L.msg_class(T.STEP), self._feed("step"), tcp_nodelay=True
        )
        self.sub_state = rospy.Subscriber(
            T.STATE, L.msg_class(T.STATE), self._feed("state"), tcp_nodelay=True
        )
        rospy.Subscriber(T.REWARD, L.msg_class(T.REWARD), self._feed("reward"), tcp_nodelay=True)
        self.pubs = pubs
        recorder = None
        if self.opts.record:
            from ros1_bridge.live_record import LiveRecorder

            recorder = LiveRecorder(rospy, self.opts.record, self.opts.bag_compression)
            recorder.start()
        self.recorder = recorder
        try:
            self._connect(rospy, me)
            self.looping = True
            self._loop()
        finally:
            watch.stop()
            if recorder is not None:
                final = (self.run_info or {}).get("clock_ns")
                if isinstance(final, int) and not recorder.wait_clock(final, 5.0):
                    self.log(
                        f"--record: the sim's last /clock ({final} ns) did not arrive "
                        "within 5 s; closing the bag without it"
                    )
                done = (self.run_info or {}).get("decisions_done")
                if isinstance(done, int) and not recorder.wait_decisions(done, 5.0):
                    self.log(
                        f"--record: the records of the sim's decisions up to {done} did not "
                        "all arrive within 5 s; closing the bag without them (its reader "
                        "names the gap)"
                    )
                n = recorder.close()
                self.log(f"bag closed: {self.opts.record} ({n} messages)")
            rospy.signal_shutdown("habitbench decide done")
        return {
            "decisions": self.decisions,
            "controller": self.opts.controller,
            "status": "stopped: " + self.stop_reason if self.stop_reason else "ok",
            "end": self.finished or self.stop_reason,
        }

    def _wait(self, predicate: Any, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while not predicate():
                left = deadline - time.monotonic()
                if left <= 0 or self._stop.is_set():
                    return predicate()
                self._cond.wait(min(left, 0.2))
        return True

    def _connect(self, rospy: Any, me: str) -> None:
        """Wait for a sim node, build the layer, and connect to everyone who listens."""
        self.log(f"waiting for a sim node on {T.RUN_INFO}")
        if not self._wait(lambda: self.run_info is not None, self.opts.connect_timeout_s):
            raise RunFailed(
                f"no sim node answered on {T.RUN_INFO} within "
                f"{self.opts.connect_timeout_s:g} s (is `habitbench ros sim` "
                "running on this ROS_MASTER_URI?)"
            )
        info = self.run_info
        assert info is not None  # _wait saw it set, and run_info is never set back to None
        self.mode = info.get("mode", "lockstep")
        actions = info.get("actions")  # the task's: no default, the sim knows its task
        if (
            not isinstance(actions, list)
            or not actions
            or not all(isinstance(a, str) for a in actions)
        ):
            raise RunFailed(f"the sim announced invalid actions {quote(actions)}")
        self.actions = tuple(actions)
        task = (info.get("spec") or {}).get("task")
        if isinstance(task, str):  # the controller's defaults on the sim's task
            try:
                self.controller = resolve(
                    self.opts.controller,
                    with_task_defaults(task, self.opts.controller, self.opts.sets),
                )[0]
            except HabitbenchError as exc:
                raise RunFailed(f"the sim runs task {quote(task)}: {exc}") from None
        #: the decide half of the one loop (habitbench.loop.episode)
        self.agent = Agent.build(
            self.controller,
            len(self.actions),
            self.opts.seed,
            self.opts.time_model,
            self.opts.time_scale,
            self.opts.decision_timeout_s,
        )
        self.layer = self.agent.layer
        self.roles = self.agent.roles
        self.pubs[T.CONTROLLER_INFO].publish(
            self.L.String(
                data=json.dumps(
                    {
                        "habitbench": habitbench.__version__,
                        "node": "decide",
                        "controller": self.opts.controller,
                        "seed": self.opts.seed,
                        "sets": dict(self.opts.sets),
                        "time_model": self.opts.time_model,
                        "roles": self.roles,
                        "mode": self.mode,
                    },
                    sort_keys=True,
                )
            )
        )
        # every node that subscribes to our topics must be connected before we publish:
        # ROS 1 drops messages sent before a subscriber's connection is up
        deadline = time.monotonic() + self.opts.connect_timeout_s
        for topic, pub in self.pubs.items():
            while True:
                missing = self.L.subscribers_to_connect(pub, topic, me, self.log)
                if topic == T.ACTION_CMD and not self.L.connected_subscribers(pub) - {me}:
                    missing.add("a sim")  # the actions need a sim, whoever else listens
                if not missing:
                    break
                if time.monotonic() > deadline or self._stop.is_set():
                    raise RunFailed(
                        f"{topic}: {', '.join(sorted(missing))} not connected within "
                        f"{self.opts.connect_timeout_s:g} s"
                    )
                time.sleep(0.02)
        self._wait(lambda: self.sub_state.get_num_connections() > 0, 5.0)
        if self.recorder is not None and not self.recorder.wait_connected(
            self.opts.connect_timeout_s
        ):
            self.log("--record: not every publisher connected in time; recording anyway")
        with self._cond:
            self.assembler.use_markers = self.sub_step.get_num_connections() > 0
        self.log(f"connected to the sim ({self.mode}); deciding")

    def _next(self) -> Transition | None:
        with self._cond:
            while not self._stop.is_set():
                tr = self.assembler.pop()
                if tr is not None:
                    return tr
                info = self.run_info or {}
                if info.get("status") in ("finished", "stopped"):
                    self.request_stop(f"the sim {info['status']}", ok=info["status"] == "finished")
                    return None
                connected = self.sub_state.get_num_connections() > 0
                if connected != self._sim_connected:
                    self._sim_connected = connected
                    self.log(
                        f"a sim publishes on {T.STATE} again"
                        if connected
                        else f"no sim publishes on {T.STATE} any more: waiting for one"
                    )
                self._cond.wait(0.2)
        return None

    def _loop(self) -> None:
        agent, L, pubs = self.agent, self.L, self.pubs
        pending: tuple[bytes, Any] | None = None
        while not self._stop.is_set():
            tr = self._next()
            if tr is None:
                break
            if tr.is_reset:
                if pending is not None:  # the episode was reset under our action
                    agent.layer.end_trial()
                pending = None
            elif pending is not None:
                state, decision = pending
                assert tr.reward is not None  # not tr.is_reset, which is reward is None
                agent.learn(state, decision, tr.reward, tr.state, tr.terminal, tr.signals)
                pending = None
                if tr.terminal:
                    continue  # a fresh start follows
            t0 = time.perf_counter()
            decision = agent.decide(tr.state, tr.signals)
            real_s = time.perf_counter() - t0
            latency = decision.latency_s if self.mode == "lockstep" else real_s
            pubs[T.EXPERT].publish(L.String(data=decision.expert))
            pubs[T.LATENCY].publish(L.Float64(data=float(latency)))
            pubs[T.EXPERT_COST].publish(L.float64_array(agent.costs(decision), agent.cost_label))
            action = int(decision.action)
            pubs[T.ACTION_CMD].publish(L.String(data=self.actions[action]))
            pending = (tr.state, decision)
            self.decisions += 1
            if self.opts.decisions and self.decisions >= self.opts.decisions:
                self.request_stop(f"{self.decisions} decisions done", ok=True)
