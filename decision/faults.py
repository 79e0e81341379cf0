"""Guarding plugin calls: a hung call is interrupted after a wall-clock timeout."""

from __future__ import annotations

import contextlib
import signal
import threading
import time
from collections.abc import Callable, Iterator
from types import FrameType
from typing import Any, TypeAlias

#: what :func:`signal.signal` returns: a Python handler, SIG_DFL / SIG_IGN, or None (a
#: handler not installed from Python)
_Handler: TypeAlias = "Callable[[int, FrameType | None], Any] | int | signal.Handlers | None"


class _Timeout(BaseException):
    """Raised inside a plugin call that overran its deadline (BaseException: not swallowed
    by a plugin's own ``except Exception``)."""


#: the guarded call under way while :func:`watch` is on: its end (``time.monotonic``)
_due: float | None = None
#: the interval of the periodic timer :func:`watch`'s guarded calls share (0: not running)
_tick_s = 0.0
#: how finely a watched call's end is checked: a tenth of its limit, at most this often
#: and at least this often (an overrun is interrupted at most a tick late)
TICK_RANGE_S = (0.005, 1.0)


def _expire(signum: int, frame: object) -> None:
    """SIGALRM's handler. Alone (a one-shot timer per call) it always interrupts; under
    :func:`watch` the timer ticks, and it interrupts only a guarded call past its end."""
    if _tick_s and (_due is None or time.monotonic() < _due):
        return
    raise _Timeout()


_watching = False  # the SIGALRM handler is installed by watch()
#: the thread that installed it (:func:`watch` runs in the main thread): a guarded call in
#: it only stores its end, one comparison of thread ids rather than two lookups of threads
_watcher = 0


def _restore(previous: _Handler) -> None:
    # None: the previous handler was not installed from Python; the default is the best guess
    signal.signal(signal.SIGALRM, signal.SIG_DFL if previous is None else previous)


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextlib.contextmanager
def watch() -> Iterator[None]:
    """Keep the handler and the timer :func:`deadline` needs for a series of guarded calls.

    Installing a signal handler costs about as much as a whole habitual decision, and arming
    and disarming the kernel's timer around every call cost two system calls a decision; a
    driver that makes thousands of guarded calls in a row (the runner) installs the handler
    once here, the first :func:`deadline` starts one periodic timer, and each call then only
    stores its end. (A thread that watched the clock instead cost 5-15 % of a run: with a
    second thread alive, every release of the GIL costs more.)
    """
    global _watching, _tick_s, _due, _watcher
    if _watching or not _main_thread():
        yield
        return
    previous = signal.signal(signal.SIGALRM, _expire)
    _watching, _watcher = True, threading.get_ident()
    try:
        yield
    finally:
        if _tick_s:
            signal.setitimer(signal.ITIMER_REAL, 0)
        _watching, _tick_s, _due, _watcher = False, 0.0, None, 0
        _restore(previous)


#: how a :class:`deadline` guards its call
_UNLIMITED, _WATCHED, _ALONE = 0, 1, 2


class deadline:  # noqa: N801 - used as ``with deadline(seconds):``, like a function
    """Interrupt the body after ``seconds`` of wall time (main thread only; else no limit).

    A class, not a ``@contextmanager`` generator: it guards every decision of a run, and a
    generator's setup cost more than the guard itself; one instance may guard call after
    call (the decision layer keeps one), as long as they do not nest. Under :func:`watch`
    an overrun is interrupted within a tick (a tenth of ``seconds``, :data:`TICK_RANGE_S`)
    of its end.
    """

    __slots__ = ("seconds", "tick", "mode", "previous")

    def __init__(self, seconds: float | None) -> None:
        self.seconds = seconds
        self.tick = min(max(seconds / 10, TICK_RANGE_S[0]), TICK_RANGE_S[1]) if seconds else 0.0

    def __enter__(self) -> None:
        global _due, _tick_s
        seconds = self.seconds
        if not seconds:
            self.mode = _UNLIMITED
        elif _watching and threading.get_ident() == _watcher:  # the run's periodic timer
            self.mode = _WATCHED
            tick = self.tick
            if tick != _tick_s:  # once for a run's calls, which share one limit
                _tick_s = tick
                signal.setitimer(signal.ITIMER_REAL, tick, tick)
            _due = time.monotonic() + seconds
        elif not _main_thread():
            self.mode = _UNLIMITED
        else:  # a one-shot timer and the handler for this call alone
            self.mode = _ALONE
            self.previous = signal.signal(signal.SIGALRM, _expire)
            signal.setitimer(signal.ITIMER_REAL, seconds)

    def __exit__(self, *exc: object) -> None:
        global _due
        if self.mode == _WATCHED:
            _due = None
        elif self.mode == _ALONE:
            signal.setitimer(signal.ITIMER_REAL, 0)
            _restore(self.previous)


Timeout = _Timeout
