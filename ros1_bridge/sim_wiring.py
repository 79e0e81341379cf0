"""The sim node's ROS side: its publishers, subscribers and services, and what they receive.

Callbacks run on rospy's threads; they only parse, check and hand over (actions and service
requests through the :class:`~ros1_bridge.protocol.ActionQueue`, a controller's latency,
expert and cost through per-caller FIFOs), so that the main loop alone touches the world and
the bag. rospy and the message packages are imported lazily (the import contract).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from recording import topics as T
from ros1_bridge.protocol import (
    ActionQueue,
    PerCallerFifo,
    RateLimitedLog,
    parse_action,
    quote,
)

#: seconds the sim waits for the latency a controller published with its action
PAIR_TIMEOUT_S = 5.0
#: first action of a node never seen: how long to wait for a latency it may have sent
FIRST_PAIR_TIMEOUT_S = 0.5


@dataclass
class Request:
    """A service request handed to the main loop, answered when it has been applied."""

    arg: Any = None
    done: threading.Event = field(default_factory=threading.Event)
    ok: bool = False
    message: str = ""


class SimWiring:
    """Publishers, subscribers and services of the sim node.

    Args:
        actions: the task's action names (what ``/habitbench/action_cmd`` accepts).
        queue: where actions and service requests go to the main loop.
        queue_size: how many actions may wait (named in the refusal's log line).
        log: writes a log line.
    """

    def __init__(
        self,
        actions: Sequence[str],
        queue: ActionQueue,
        queue_size: int,
        log: Callable[[str], None],
    ) -> None:
        self.actions = actions
        self.queue = queue
        self.queue_size = queue_size
        self.log = log
        self.latencies = PerCallerFifo()
        self.experts = PerCallerFifo()
        self.costs = PerCallerFifo()
        self.callers: dict[str, bool] = {}  # caller -> publishes latencies
        self.controller_info: str | None = None  # latest from a decide node
        self.services: list[Any] = []
        self.pub: dict[str, Any] = {}

    def connect(self, rospy: Any, task_topics: Mapping[str, Any]) -> None:
        """Advertise, subscribe and offer the services (the node is started).

        Args:
            rospy: the started ``rospy`` module.
            task_topics: the task's own topics and their message types.
        """
        from std_srvs.srv import SetBool, SetBoolResponse, Trigger, TriggerResponse

        from ros1_bridge import live_msgs as L

        self.L = L
        self.rospy = rospy
        self.pub = {
            t: L.publisher(t) for t in (T.CLOCK, T.DECISION, T.ACTION, T.PERCEPTION, T.REWARD)
        }
        for topic, msgtype in task_topics.items():  # the task's own
            self.pub[topic] = L.publisher(topic, msgtype=msgtype)
        for t in (T.STATE, T.STEP, T.RUN_INFO):
            self.pub[t] = L.publisher(t, latch=True)
        self.sub_action = rospy.Subscriber(
            T.ACTION_CMD, rospy.AnyMsg, self._on_action, tcp_nodelay=True
        )
        self.sub_latency = rospy.Subscriber(
            T.LATENCY, L.msg_class(T.LATENCY), self._fifo_cb(self.latencies), tcp_nodelay=True
        )
        rospy.Subscriber(
            T.EXPERT, L.msg_class(T.EXPERT), self._fifo_cb(self.experts), tcp_nodelay=True
        )
        rospy.Subscriber(
            T.EXPERT_COST, L.msg_class(T.EXPERT_COST), self._fifo_cb(self.costs), tcp_nodelay=True
        )
        rospy.Subscriber(T.CONTROLLER_INFO, L.String, self._on_controller_info)

        def reset(_req: Any) -> Any:
            r = self.ask("reset")
            return TriggerResponse(success=r.ok, message=r.message)

        def pause(req: Any) -> Any:
            r = self.ask("pause", bool(req.data))
            return SetBoolResponse(success=r.ok, message=r.message)

        self.services = [
            rospy.Service(T.RESET_SERVICE, Trigger, reset),
            rospy.Service(T.PAUSE_SERVICE, SetBool, pause),
        ]

    def ask(self, kind: str, arg: Any = None) -> Request:
        """Hand a service request to the main loop and wait (10 s at most) for its answer.

        Args:
            kind: ``reset`` or ``pause``.
            arg: the request's argument (pause: on or off).

        Returns:
            The request, answered (or with a message saying it was not).
        """
        reply = Request(arg)
        self.queue.post(kind, reply)
        if not reply.done.wait(10.0):
            reply.message = f"{kind}: the sim did not answer within 10 s"
        return reply

    def action_publishers(self) -> int:
        """How many publishers are connected on ``/habitbench/action_cmd``."""
        return self.sub_action.get_num_connections()

    def knows_controller(self) -> bool:
        """A controller node (one that publishes latencies with its actions) has acted."""
        return any(self.callers.values())

    def _on_controller_info(self, msg: Any) -> None:
        """Kept for the bag (written by the main loop: the bag writer is not thread-safe)."""
        self.controller_info = msg.data

    def _fifo_cb(self, fifo: PerCallerFifo) -> Any:
        def cb(msg: Any) -> None:
            fifo.put(self.L.caller_of(msg), msg)

        return cb

    #: the refusal lines of the action topic, per caller at most one a second
    #: (RateLimitedLog: a flooding publisher is told about once a second, with the count)
    _refusals: dict[str, RateLimitedLog] | None = None

    def _on_action(self, msg: Any) -> None:
        """Accept exactly one of the action names in a std_msgs/String; refuse the rest."""
        caller = self.L.caller_of(msg)
        if self._refusals is None:
            self._refusals = {}
        refuse = self._refusals.get(caller)
        if refuse is None:
            refuse = self._refusals[caller] = RateLimitedLog(self.log)
        msgtype = (getattr(msg, "_connection_header", None) or {}).get("type", "?")
        if msgtype != "std_msgs/String":
            refuse(
                f"refused a {quote(msgtype)} message on {T.ACTION_CMD} from {caller}: "
                f"expected std_msgs/String with {' or '.join(self.actions)}"
            )
            return
        try:
            from std_msgs.msg import String

            text = String().deserialize(msg._buff).data
        except Exception as exc:
            refuse(
                f"refused a malformed std_msgs/String on {T.ACTION_CMD} from {caller} "
                f"({type(exc).__name__})"
            )
            return
        action = parse_action(text, self.actions)
        if action is None:
            refuse(
                f"refused action {quote(text)} from {caller}: expected one of "
                f"{', '.join(self.actions)}"
            )
            return
        if not self.queue.offer(action, caller):
            refuse(f"refused action {text} from {caller}: {self.queue_size} actions already queued")

    def paired(self, caller: str) -> tuple[float | None, str, Any]:
        """The latency, expert and cost the controller ``caller`` published for this action.

        A caller that sent no latency with its first action is taken for a shell (or any
        external publisher) and never waited for again.

        Args:
            caller: the node that published the action.

        Returns:
            The latency in s (None: none), the expert's name (``external`` or ``unknown``
            without one) and the cost message (None: none).
        """
        known = self.callers.get(caller)
        if known is False:
            return None, "external", None
        latency = self.latencies.take(caller, PAIR_TIMEOUT_S if known else FIRST_PAIR_TIMEOUT_S)
        if latency is None:
            if known:
                self.log(
                    f"no latency from {caller} for its action within {PAIR_TIMEOUT_S} s; charging 0"
                )
            else:
                self.callers[caller] = False
            return None, "external", None
        self.callers[caller] = True
        expert = self.experts.take(caller, 1.0)
        cost = self.costs.take(caller, 1.0)
        return float(latency.data), (expert.data if expert else "unknown"), cost
