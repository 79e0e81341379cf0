"""The Perception Module's memory semantics (SPEC §5, Eq. 12, and our reading)."""

from __future__ import annotations

import numpy as np
import pytest

from decision.perception import MemoryPerception, StateIndex

MS = 1_000_000
BS, BT = 0, 1


def test_time_shift_every_state_max_duration() -> None:
    m = MemoryPerception(2, 8, 100 * MS)
    m.observe(BT, 1, 50 * MS, 100 * MS)  # touched at 50 ms
    assert m.memories()[BT].tolist() == [1, 0, 0, 0, 0, 0, 0, 0]
    m.observe(None, 0, None, 149 * MS)  # 99 ms after the touch: no shift yet
    assert m.memories()[BT].tolist() == [1, 0, 0, 0, 0, 0, 0, 0]
    m.observe(None, 0, None, 150 * MS)  # exactly 0.1 s: one shift, 0 enters
    assert m.memories()[BT].tolist() == [0, 1, 0, 0, 0, 0, 0, 0]
    m.observe(None, 0, None, 480 * MS)  # a long wait (e.g. deliberation): 3 more shifts
    assert m.memories()[BT].tolist() == [0, 0, 0, 0, 1, 0, 0, 0]
    assert m.shifts == 5


def test_perception_shifts_all_memories_and_writes_only_its_modality() -> None:
    m = MemoryPerception(2, 8, 100 * MS)
    m.observe(BS, 1, 10 * MS, 20 * MS)
    m.observe(BT, 1, 30 * MS, 40 * MS)  # a new perception shifts before 0.1 s has elapsed
    mem = m.memories()
    assert mem[BS].tolist() == [0, 1, 0, 0, 0, 0, 0, 0]
    assert mem[BT].tolist() == [1, 0, 0, 0, 0, 0, 0, 0]


def test_oldest_element_is_forgotten_after_eight_shifts() -> None:
    m = MemoryPerception(2, 8, 100 * MS)
    m.observe(BS, 1, 0, 1)
    for k in range(1, 8):
        m.observe(BS, 0, k * 10 * MS, k * 10 * MS)
    assert m.memories()[BS].tolist() == [0, 0, 0, 0, 0, 0, 0, 1]
    m.observe(BS, 0, 80 * MS, 80 * MS)
    assert m.memories()[BS].tolist() == [0] * 8
    assert m.state == 0


def test_shift_due_at_the_sense_instant_is_absorbed_by_the_perception() -> None:
    m = MemoryPerception(2, 8, 100 * MS)
    m.observe(BT, 1, 0, 0)
    m.observe(BT, 1, 100 * MS, 100 * MS)  # time shift due exactly now: one shift, not two
    assert m.memories()[BT].tolist() == [1, 1, 0, 0, 0, 0, 0, 0]


def test_state_is_a_hashable_code_that_decodes_back() -> None:
    m = MemoryPerception(2, 8, 100 * MS)
    m.observe(BS, 1, 0, 0)
    m.observe(BT, 1, 10 * MS, 10 * MS)
    code = m.state
    assert isinstance(code, int) and hash(code) == hash(int(code))
    np.testing.assert_array_equal(m.decode(code), m.memories())
    assert code == (1 << 1) | (1 << 8)  # bs element 1, bt element 0
    m.reset()
    assert m.state == 0


def test_state_index_is_dense_and_stable() -> None:
    idx = StateIndex()
    assert [idx.id(k) for k in (7, 3, 7, 9, 3)] == [0, 1, 0, 2, 1]
    assert len(idx) == 3 and idx.keys == [7, 3, 9]


def test_memories_are_a_fresh_array_of_the_state_each_time() -> None:
    """The decoding of a state is kept, but each call hands out its own copy: a caller
    (a Gymnasium user's observation) that writes into it changes nothing after."""
    m = MemoryPerception(2, 8, 100 * MS)
    m.observe(BS, 1, 50 * MS, 100 * MS)
    first = m.memories()
    first[:] = 7
    again = m.memories()
    assert again[BS].tolist() == [1, 0, 0, 0, 0, 0, 0, 0] and again is not first
    assert np.array_equal(again, m.decode(m.state)) and again.dtype == np.uint8


def test_the_memories_view_is_the_kept_decoding_read_only() -> None:
    """What a decision's record reads (the conveyor's ``state_array``): the same numbers
    as ``memories``, without a copy, and read-only, so no caller can change the decoding a
    later decision in the same state reads."""
    from tasks.perception import MemoryStates

    states = MemoryStates(("bs", "bt"), 8, 100 * MS)
    m = states.memory
    m.observe(BT, 1, 50 * MS, 100 * MS)
    view = states.state_array()
    assert np.array_equal(view, m.memories()) and view.dtype == np.uint8
    assert view is m.memories_view() and not view.flags.writeable
    with pytest.raises(ValueError):
        view[0, 0] = 1
    copy = m.memories()
    copy[:] = 3  # a copy is the caller's own
    assert m.memories_view()[BT].tolist() == [1, 0, 0, 0, 0, 0, 0, 0]


def _memories_model(n: int, length: int, dur: int, events: list) -> list[int]:
    """Eq. (12) read literally: one list of elements per modality, shifted element by
    element, the packed state built from them (what the packed-int memory must equal)."""
    mem = [[0] * length for _ in range(n)]
    last = 0
    out = []

    def shift(k_datum: tuple[int, int] | None) -> None:
        for k in range(n):
            mem[k] = [k_datum[1] if k_datum and k == k_datum[0] else 0] + mem[k][:-1]

    def advance(t: int, inclusive: bool) -> None:
        nonlocal last
        steps = (t - last) // dur
        if not inclusive and steps > 0 and (t - last) % dur == 0:
            steps -= 1
        for _ in range(max(steps, 0)):
            shift(None)
        last += max(steps, 0) * dur

    for perceived, datum, sense, end in events:
        if perceived is not None:
            advance(sense, inclusive=False)
            shift((perceived, 1 if datum else 0))
            last = sense
        advance(end, inclusive=True)
        out.append(sum(bit << (k * length + i) for k in range(n) for i, bit in enumerate(mem[k])))
    return out


def test_packed_memories_equal_the_element_by_element_reading_of_eq_12() -> None:
    """Random step sequences (1-3 modalities, lengths 1-9, shifts of 0 to a whole memory
    and more at once, perceptions exactly on a time shift): the packed state, shifted as
    one int, equals the memories shifted element by element."""
    rnd = np.random.default_rng(7)
    for _ in range(200):
        n, length, dur = int(rnd.integers(1, 4)), int(rnd.integers(1, 10)), 100
        t, events = 0, []
        for _ in range(100):
            perceived = int(rnd.integers(-1, n))
            sense = t + int(rnd.choice([0, 100, 200, int(rnd.integers(0, 1000))]))
            end = sense + int(rnd.integers(0, 300))
            events.append(
                (None, 0, None, end)
                if perceived < 0
                else (perceived, int(rnd.integers(0, 2)), sense, end)
            )
            t = end
        m = MemoryPerception(n, length, dur)
        assert [m.observe(*e) for e in events] == _memories_model(n, length, dur, events)
