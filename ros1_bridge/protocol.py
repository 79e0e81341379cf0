"""The pure-Python half of the live bridge: what the nodes accept and how they pair messages.

Nothing here imports ROS, so it is tested without a master. ROS 1 keeps order only within a
topic (one TCP connection per publisher and topic), never across topics, so every pairing
below is by per-topic FIFO order, not by arrival time:

* the sim node pairs the k-th action of a controller with the k-th latency (and expert and
  cost) the same controller published: :class:`PerCallerFifo`;
* the decide node reads the sim's per-step marker (:data:`recording.topics.STEP`), then
  takes exactly the messages that marker announces (a reward and a state after a step, a
  state alone after a reset): :class:`TransitionAssembler`.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

#: the only strings the action topic accepts, index = task action id
ACTION_NAMES: tuple[str, ...] = ("DN", "LC", "PA")
#: longest text quoted back in a refusal log line
_QUOTE_LIMIT = 40

#: /habitbench/step kinds
STEP_KIND_RESET = 0.0
STEP_KIND_STEP = 1.0
#: labels of the fixed fields at the head of a /habitbench/step message
STEP_FIELDS = ("kind", "episode", "decision", "terminal")


def quote(text: object) -> str:
    """A short, printable rendering of untrusted input for a log line."""
    s = repr(text)
    return s if len(s) <= _QUOTE_LIMIT else s[: _QUOTE_LIMIT - 3] + "..."


def parse_action(text: object, actions: Sequence[str] = ACTION_NAMES) -> int | None:
    """The action index of ``text``, or ``None`` unless it is exactly one action name.

    The text is compared, never evaluated: ``"PA"`` is accepted, ``" PA"``, ``"pa"``,
    ``"2"`` and ``"PA; rm -rf /"`` are not.
    """
    if not isinstance(text, str):
        return None
    try:
        return actions.index(text)
    except ValueError:
        return None


class RateLimitedLog:
    """At most one line per ``interval_s`` through ``emit``; the lines held back in between
    are counted and said with the next line that goes out. Why: a flood of refused messages
    (36k ``PA`` in 5 s on ``action_cmd``, past the queue's cap) once wrote one stderr line
    each; the refusals themselves are not limited, only their telling.

    Args:
        emit: writes one line.
        interval_s: the shortest time between two lines.
        clock: seconds, monotonic (a test's own clock).
    """

    def __init__(
        self,
        emit: Callable[[str], None],
        interval_s: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._emit = emit
        self.interval_s = interval_s
        self._clock = clock
        self._last = -math.inf
        self.held = 0  # lines held back since the last one written
        self.total = 0  # every line asked for

    def __call__(self, text: str) -> None:
        self.total += 1
        now = self._clock()
        if now - self._last < self.interval_s:
            self.held += 1
            return
        if self.held:
            text += f" ({self.held} more refusals like it in the last {now - self._last:.1f} s)"
        self._last, self.held = now, 0
        self._emit(text)


class ActionQueue:
    """Actions waiting to execute: bounded FIFO; beyond ``capacity`` an action is refused.

    Thread-safe: ROS callbacks ``offer``, the sim's main loop ``take``s.
    """

    def __init__(self, capacity: int) -> None:
        if capacity < 1:
            raise ValueError(f"queue capacity must be >= 1, got {capacity}")
        self.capacity = capacity
        self._items: deque[tuple[int, str, float]] = deque()
        self._cond = threading.Condition()
        self._events: deque[tuple[str, Any]] = deque()
        self.refused = 0

    def offer(self, action: int, caller: str) -> bool:
        """Queue an action; False (refused) when the queue is full."""
        with self._cond:
            if len(self._items) >= self.capacity:
                self.refused += 1
                return False
            self._items.append((action, caller, time.monotonic()))
            self._cond.notify_all()
            return True

    def post(self, kind: str, payload: Any = None) -> None:
        """Hand a control event (reset, pause, stop) to the main loop, ahead of actions."""
        with self._cond:
            self._events.append((kind, payload))
            self._cond.notify_all()

    def take(self, timeout_s: float, accept_actions: bool = True) -> tuple[str, Any] | None:
        """Next control event, else next action (when accepted); None after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                if self._events:
                    return self._events.popleft()
                if accept_actions and self._items:
                    return "action", self._items.popleft()
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)

    def clear(self) -> list[tuple[int, str, float]]:
        """Drop every queued action; returns them (their senders' pairing must be kept)."""
        with self._cond:
            items = list(self._items)
            self._items.clear()
            return items

    def __len__(self) -> int:
        with self._cond:
            return len(self._items)


class PerCallerFifo:
    """Messages of one topic, queued per publishing node, taken in the order they were sent."""

    def __init__(self) -> None:
        self._by_caller: dict[str, deque[Any]] = {}
        self._cond = threading.Condition()

    #: most items kept per node: a node that floods a topic cannot grow memory without bound
    MAX_PER_CALLER = 1024

    def put(self, caller: str, item: Any) -> None:
        with self._cond:
            q = self._by_caller.get(caller)
            if q is None:
                q = self._by_caller[caller] = deque(maxlen=self.MAX_PER_CALLER)
            q.append(item)
            self._cond.notify_all()

    def take(self, caller: str, timeout_s: float) -> Any | None:
        """The oldest item from ``caller``, waiting up to ``timeout_s``; None if none came."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                q = self._by_caller.get(caller)
                if q:
                    return q.popleft()
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)

    def drop(self, caller: str) -> None:
        with self._cond:
            self._by_caller.pop(caller, None)


@dataclass
class Transition:
    """What the decide node acts on: a fresh start (``reward is None``) or a step's outcome."""

    state: bytes
    reward: float | None = None
    terminal: bool = False
    episode: int = 0
    decision: int = 0
    signals: dict[str, float] = field(default_factory=dict)

    @property
    def is_reset(self) -> bool:
        return self.reward is None


def encode_step(
    kind: float, episode: int, decision: int, terminal: bool, signals: dict[str, float]
) -> tuple[list[float], str]:
    """Data and layout label of a /habitbench/step message."""
    names = sorted(signals)
    data = [kind, float(episode), float(decision), 1.0 if terminal else 0.0]
    data += [float(signals[n]) for n in names]
    return data, ",".join([*STEP_FIELDS, *names])


def decode_step(
    data: Sequence[float], label: str
) -> tuple[float, int, int, bool, dict[str, float]]:
    """Inverse of :func:`encode_step`; raises ValueError on a message of another shape."""
    names = label.split(",") if label else []
    if (
        len(data) < len(STEP_FIELDS)
        or len(names) != len(data)
        or tuple(names[: len(STEP_FIELDS)]) != STEP_FIELDS
    ):
        raise ValueError(f"not a habitbench step marker (label {quote(label)})")
    kind, episode, decision, terminal = data[: len(STEP_FIELDS)]
    if kind not in (STEP_KIND_RESET, STEP_KIND_STEP):
        raise ValueError(f"unknown step kind {kind!r}")
    signals = {
        n: float(v)
        for n, v in zip(names[len(STEP_FIELDS) :], data[len(STEP_FIELDS) :], strict=True)
    }
    return kind, int(episode), int(decision), bool(terminal), signals


class TransitionAssembler:
    """Rebuilds the sim's sequence of transitions from three independently ordered topics.

    Feed it messages as they arrive (any interleaving across topics); :meth:`pop` returns
    complete transitions in the order the sim produced them. Without step markers (a robot
    that publishes only state and reward), the first state is a start and then each
    (reward, state) pair is a step.
    """

    def __init__(self, use_markers: bool = True) -> None:
        self.use_markers = use_markers
        self._markers: deque[tuple[float, int, int, bool, dict[str, float]]] = deque()
        self._states: deque[bytes] = deque()
        self._rewards: deque[float] = deque()
        self._started = False

    def add_marker(self, data: Sequence[float], label: str) -> None:
        self._markers.append(decode_step(data, label))

    def add_state(self, state: bytes) -> None:
        self._states.append(state)

    def add_reward(self, reward: float) -> None:
        self._rewards.append(reward)

    def pop(self) -> Transition | None:
        """The next complete transition, or None while one of its messages is missing."""
        if not self.use_markers:
            if not self._started:
                if not self._states:
                    return None
                self._started = True
                return Transition(self._states.popleft())
            if not (self._states and self._rewards):
                return None
            return Transition(self._states.popleft(), self._rewards.popleft())
        if not self._markers or not self._states:
            return None
        kind, episode, decision, terminal, signals = self._markers[0]
        if not self._started:
            # joining a running sim: the latched marker and state are where it stands now,
            # whatever produced them; rewards from before that are not ours to learn from
            self._started = True
            self._markers.popleft()
            self._rewards.clear()
            return Transition(self._states.popleft(), None, False, episode, decision, {})
        if kind == STEP_KIND_RESET:
            self._markers.popleft()
            return Transition(self._states.popleft(), None, False, episode, decision, signals)
        if not self._rewards:
            return None
        self._markers.popleft()
        return Transition(
            self._states.popleft(), self._rewards.popleft(), terminal, episode, decision, signals
        )

    def pending(self) -> tuple[int, int, int]:
        """Queued markers, states and rewards (for diagnostics)."""
        return len(self._markers), len(self._states), len(self._rewards)


class MonotonicClock:
    """The published sim clock: task time plus an offset that grows at each reset.

    A task restarts at 0 on reset; /clock must not go backwards, so the offset keeps the
    published time continuous (and strictly after the last published instant).
    """

    def __init__(self) -> None:
        self.offset_ns = 0
        self.last_ns = 0

    def at(self, task_ns: int) -> int:
        """The instant to publish for ``task_ns``; never before the last one published.

        (Realtime ticks estimate the task's time from the wall clock; the step that follows
        may round a nanosecond below the last tick: it is published at the tick.)
        """
        t = max(self.offset_ns + int(task_ns), self.last_ns)
        self.last_ns = t
        return t

    def peek(self, task_ns: int) -> int:
        return self.offset_ns + int(task_ns)

    def on_reset(self, task_ns_before: int, task_ns_after: int = 0) -> None:
        """Call with the task's time just before and just after a reset."""
        self.offset_ns = max(self.last_ns, self.offset_ns + task_ns_before) - task_ns_after


def wait_until(predicate: Callable[[], bool], timeout_s: float, poll_s: float = 0.01) -> bool:
    """Poll ``predicate`` until it holds or ``timeout_s`` passes; returns whether it held."""
    deadline = time.monotonic() + timeout_s
    while True:
        if predicate():
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(poll_s)
