"""Refactors change nothing: every built-in controller on both backends, every case of every
task at both record levels (116 runs) gives the bags and summaries recorded in
``tests/behaviour/digests.json`` (recorded before round three's restructuring)."""

from __future__ import annotations

import json

import pytest
from behaviour.digests import DIGESTS, cases, compare, compute

pytestmark = [pytest.mark.slow, pytest.mark.bullet]


def test_every_built_in_controller_behaves_as_recorded_before_the_refactor() -> None:
    recorded = json.loads(DIGESTS.read_text())
    now = compute(jobs=2)
    assert len(now) == len(recorded) == len(cases())
    assert compare(recorded, now) == []
