"""Refactors and speed-ups change nothing: every built-in controller on both backends, every
case of every task at both record levels (116 runs) gives the bags and summaries recorded in
``tests/behaviour/digests.json`` (recorded before round three's restructuring): their
behaviour (messages, run info, summary fields) and, byte for byte, the files themselves."""

from __future__ import annotations

import json

import pytest
from behaviour.digests import DIGESTS, READ_DIGESTS, cases, compare, compute

pytestmark = [pytest.mark.slow, pytest.mark.bullet]


@pytest.fixture(scope="module")
def digests() -> tuple[dict, dict]:
    """(recorded, now): the 116 runs made once for both tests."""
    return json.loads(DIGESTS.read_text()), compute(jobs=2)


def test_every_built_in_controller_behaves_as_recorded_before_the_refactor(digests) -> None:
    recorded, now = digests
    assert len(now) == len(recorded) == len(cases())
    assert compare(recorded, now) == []


def test_every_golden_bag_and_summary_is_byte_identical(digests) -> None:
    """A change of one byte in a bag or a summary file fails (issue 25: speed-ups must leave
    every file as it was). The files also hold the run's description (its spec, the
    version): a change that only renames how a run is described re-records them, saying so."""
    recorded, now = digests
    changed = [
        f"{name}: {key}"
        for name in sorted(recorded)
        for key in ("bag_file", "summary_file")
        if recorded[name][key] != now.get(name, {}).get(key)
    ]
    assert changed == []


def test_every_golden_bag_reads_as_it_read_before_the_readers_speed_up(digests) -> None:
    """What the reader makes of each golden bag (every field of its record, all topics and
    the analysed ones, and the analysed result) is what it made before the reader was made
    faster (``read_digests.json``, recorded with the reader of ``a213192``)."""
    _, now = digests
    recorded = json.loads(READ_DIGESTS.read_text())
    assert sorted(recorded) == sorted(now)
    assert [name for name in sorted(now) if now[name]["read"] != recorded[name]] == []
