"""The Perception Module's memory semantics (SPEC §5, Eq. 12, and our reading)."""

from __future__ import annotations

import numpy as np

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
