"""What the host did while a benchmark ran: steal time and load, from ``/proc``.

Shared machines are noisy; every figure a benchmark prints carries these beside it, so a
reader can tell a slow host from slow code.
"""

from __future__ import annotations

from pathlib import Path


def steal() -> tuple[int, int]:
    """(steal, total) jiffies of all CPUs so far, from ``/proc/stat``."""
    fields = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    return fields[7], sum(fields)


def steal_pct(before: tuple[int, int], after: tuple[int, int]) -> float:
    """The share of CPU time stolen by the hypervisor between two :func:`steal` readings."""
    total = after[1] - before[1]
    return round(100.0 * (after[0] - before[0]) / total, 2) if total else 0.0


def load_average_1min() -> float:
    """The 1-minute load average (``/proc/loadavg``)."""
    return float(Path("/proc/loadavg").read_text().split()[0])
