"""The Perception Module (SPEC §5): perceptive memories that define the discrete state.

Each modality keeps a memory of ``length`` binary elements; element 0 is the newest.
Eq. (12): on a shift, ``m(i) = m(i-1)`` for i >= 1 and ``m(0) = p``.

When memories shift (our reading of the paper, documented in the README):

* **time**: each time ``max_duration`` (State Max Duration, 0.1 s) elapses since the last
  shift, all memories shift and receive 0;
* **perception**: when an action perceives (LookCam writes ``p_bs``, PushArm ``p_bt``), all
  memories shift at the sense instant; the perceiving modality receives its datum, the
  others 0, and the time base restarts at that instant. A time shift that falls exactly on a
  sense instant is absorbed by the perception shift.

The state is the configuration of all memories, packed in one int: bit ``k*length + i`` is
element ``i`` of modality ``k``. It is hashable, compact, and decodes back with
:meth:`MemoryPerception.decode`.
"""

from __future__ import annotations

import numpy as np


class MemoryPerception:
    """Shifting binary memories for ``n_modalities`` senses."""

    def __init__(
        self, n_modalities: int = 2, length: int = 8, max_duration_ns: int = 100_000_000
    ) -> None:
        if n_modalities < 1 or length < 1:
            raise ValueError("need at least one modality and a memory length >= 1")
        if max_duration_ns <= 0:
            raise ValueError(f"State Max Duration must be > 0, got {max_duration_ns} ns")
        self.n_modalities = n_modalities
        self.length = length
        self.max_duration_ns = max_duration_ns
        self._mask = (1 << length) - 1
        #: [n]: the bits of the packed state that may be set after every memory shifted by
        #: ``n`` (elements n and older of each modality): a shift of the packed state moves
        #: a memory's oldest elements into the next modality's newest, which this clears
        self._kept = tuple(
            sum(((self._mask << n) & self._mask) << (k * length) for k in range(n_modalities))
            for n in range(length + 1)
        )
        self._decoded: dict[int, np.ndarray] = {}  # state -> decode(state), as met
        self.reset()

    def reset(self, t_ns: int = 0) -> int:
        """Empty memories, time base at ``t_ns``; returns the initial state."""
        self._code = 0  # the state: every memory, packed (see the module's docstring)
        self._last_shift_ns = t_ns
        self.shifts = 0
        return 0

    @property
    def state(self) -> int:
        return self._code

    def _shift_zeros(self, n: int) -> None:
        """Every memory shifts by ``n`` and receives zeros: the packed state shifted, the
        bits that crossed into the next modality (or out of the last) cleared."""
        n = min(n, self.length)
        self._code = (self._code << n) & self._kept[n]

    def _advance_to(self, t_ns: int, inclusive: bool) -> None:
        elapsed = t_ns - self._last_shift_ns
        n = elapsed // self.max_duration_ns
        if not inclusive and n > 0 and elapsed % self.max_duration_ns == 0:
            n -= 1  # a shift due exactly now is absorbed by the perception shift
        if n > 0:
            self._shift_zeros(n)
            self.shifts += n
            self._last_shift_ns += n * self.max_duration_ns

    def observe(self, perceived: int | None, datum: int, sense_ns: int | None, end_ns: int) -> int:
        """Update with one step's perception and return the new state.

        Args:
            perceived: modality that perceived, or ``None`` (nothing perceived).
            datum: its binary datum.
            sense_ns: sim time of the perception.
            end_ns: sim time at the end of the step (time shifts up to then).
        """
        if perceived is not None:
            assert sense_ns is not None
            self._advance_to(sense_ns, inclusive=False)
            shifted = (self._code << 1) & self._kept[1]
            self._code = shifted | (1 << (perceived * self.length)) if datum else shifted
            self.shifts += 1
            self._last_shift_ns = sense_ns
        self._advance_to(end_ns, inclusive=True)
        return self._code

    def memories(self) -> np.ndarray:
        """Memories as a ``(n_modalities, length)`` uint8 array, element 0 first (a fresh
        copy of :meth:`memories_view`)."""
        return self.memories_view().copy()

    def memories_view(self) -> np.ndarray:
        """:meth:`memories`, read-only and not copied: the state's decoding, kept (a run
        meets few states, each every few decisions, and decoding bit by bit cost more than
        the task's step). What a decision's record reads: the copy cost 3 % of a habitual
        decision, for an array nothing writes to."""
        state = self._code
        decoded = self._decoded.get(state)
        if decoded is None:
            decoded = self._decoded[state] = self.decode(state)
            decoded.flags.writeable = False
        return decoded

    def decode(self, state: int) -> np.ndarray:
        out = np.zeros((self.n_modalities, self.length), dtype=np.uint8)
        for k in range(self.n_modalities):
            m = (state >> (k * self.length)) & self._mask
            for i in range(self.length):
                out[k, i] = (m >> i) & 1
        return out


class StateIndex:
    """Maps hashable states to dense ids 0, 1, 2, ... in order of first appearance."""

    def __init__(self) -> None:
        self._ids: dict[object, int] = {}
        self.keys: list[object] = []

    def __len__(self) -> int:
        return len(self.keys)

    def id(self, key: object) -> int:
        i = self._ids.get(key)
        if i is None:
            i = len(self.keys)
            self._ids[key] = i
            self.keys.append(key)
        return i
