"""Plugin discovery: the scan of installed entry points is kept, and redone before a name is
declared unknown."""

from __future__ import annotations

from importlib.metadata import EntryPoint

import pytest

import decision.registry as registry
from decision.errors import PluginNotFound


def test_a_plugin_registered_after_the_first_scan_is_still_found(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    group = registry.META_GROUP
    installed = [EntryPoint("mf", "decision.meta.fixed:OnlyHabitual", group)]
    scans = []

    def fake_entry_points(group: str) -> list[EntryPoint]:
        scans.append(group)
        return list(installed)

    monkeypatch.setattr(registry, "entry_points", fake_entry_points)
    monkeypatch.setattr(registry, "_FOUND", {})
    first = registry.load(group, "mf")
    registry.load(group, "mf")
    assert len(scans) == 1  # kept: one scan for two loads
    installed.append(EntryPoint("late", "decision.meta.random_choice:RandomChoice", group))
    assert registry.load(group, "late").__name__ == "RandomChoice"  # rescanned on a miss
    assert registry.load(group, "mf") is first
    with pytest.raises(
        PluginNotFound, match="unknown meta-controller 'nope'; registered: late, mf"
    ):
        registry.load(group, "nope")
