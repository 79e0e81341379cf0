"""Guarding plugin calls: a hung call is interrupted after a wall-clock timeout."""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator


class _Timeout(BaseException):
    """Raised inside a plugin call that overran its deadline (BaseException: not swallowed
    by a plugin's own ``except Exception``)."""


@contextlib.contextmanager
def deadline(seconds: float | None) -> Iterator[None]:
    """Interrupt the body after ``seconds`` of wall time (main thread only; else no limit)."""
    if not seconds or threading.current_thread() is not threading.main_thread():
        yield
        return

    def _expire(signum: int, frame: object) -> None:
        raise _Timeout()

    previous = signal.signal(signal.SIGALRM, _expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


Timeout = _Timeout
