"""PyBullet's own time inside a running world: each physics step timed where it is called.

The world calls ``client.step`` (and ``client.step_for`` to land on an instant); wrapping
both measures ``stepSimulation`` as the task drives it, with no change to what it does.
"""

from __future__ import annotations

import time
from typing import Any


def time_steps(client: Any) -> list[float]:
    """Wrap ``client``'s step calls; the returned one-element list accumulates their thread
    CPU seconds (~1.5 µs of each call is the clock reads themselves)."""
    inner_step, inner_for = client.step, client.step_for
    spent = [0.0]
    clock = time.thread_time

    def step() -> None:
        t = clock()
        inner_step()
        spent[0] += clock() - t

    def step_for(seconds: float) -> None:
        t = clock()
        inner_for(seconds)
        spent[0] += clock() - t

    client.step, client.step_for = step, step_for
    return spent
