"""Guarding plugin calls: a hung call is interrupted after a wall-clock timeout."""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Callable, Iterator
from types import FrameType
from typing import Any, TypeAlias

#: what :func:`signal.signal` returns: a Python handler, SIG_DFL / SIG_IGN, or None (a
#: handler not installed from Python)
_Handler: TypeAlias = "Callable[[int, FrameType | None], Any] | int | signal.Handlers | None"


class _Timeout(BaseException):
    """Raised inside a plugin call that overran its deadline (BaseException: not swallowed
    by a plugin's own ``except Exception``)."""


def _expire(signum: int, frame: object) -> None:
    raise _Timeout()


_watching = False  # the SIGALRM handler is installed by watch()


def _restore(previous: _Handler) -> None:
    # None: the previous handler was not installed from Python; the default is the best guess
    signal.signal(signal.SIGALRM, signal.SIG_DFL if previous is None else previous)


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextlib.contextmanager
def watch() -> Iterator[None]:
    """Keep the handler :func:`deadline` needs installed for a series of guarded calls.

    Installing a signal handler costs about as much as a whole habitual decision; a driver
    that makes thousands of guarded calls in a row (the runner) installs it once here, and
    each :func:`deadline` then only arms and disarms the timer.
    """
    global _watching
    if _watching or not _main_thread():
        yield
        return
    previous = signal.signal(signal.SIGALRM, _expire)
    _watching = True
    try:
        yield
    finally:
        _watching = False
        _restore(previous)


@contextlib.contextmanager
def deadline(seconds: float | None) -> Iterator[None]:
    """Interrupt the body after ``seconds`` of wall time (main thread only; else no limit)."""
    if not seconds or not _main_thread():
        yield
        return
    install = not _watching
    previous = signal.signal(signal.SIGALRM, _expire) if install else None
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        if install:
            _restore(previous)


Timeout = _Timeout
