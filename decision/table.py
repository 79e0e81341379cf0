"""The one grow-on-demand table of the decision layer: per-state rows, as states appear.

States are numbered as they are first met (:class:`decision.perception.StateIndex`), so every
per-state memory (an expert's values, a meta-controller's gates, counts or filtered
entropies) grows the same way: by doubling, new rows at a fixed fill value.
"""

from __future__ import annotations

from typing import Any

import numpy as np


class GrowingTable:
    """A per-state float table (``width`` columns, or one value a state when ``width`` is
    None) whose rows grow by doubling as states appear.

    ``table[state]`` reads and writes ``table.data[state]`` (no growth: call :meth:`ensure`
    first); hot loops use ``table.data`` directly.
    """

    def __init__(self, width: int | None, fill: float = 0.0, capacity: int = 64) -> None:
        self.fill = fill
        self.data = np.full((capacity,) if width is None else (capacity, width), fill)

    def ensure(self, n_rows: int) -> None:
        """At least ``n_rows`` rows: the table doubles (or grows to ``n_rows``) when short."""
        cap = self.data.shape[0]
        if n_rows > cap:
            new_cap = max(n_rows, 2 * cap)
            grown = np.full((new_cap, *self.data.shape[1:]), self.fill)
            grown[:cap] = self.data
            self.data = grown

    def __len__(self) -> int:
        return int(self.data.shape[0])

    def __getitem__(self, index: Any) -> Any:
        return self.data[index]

    def __setitem__(self, index: Any, value: Any) -> None:
        self.data[index] = value
