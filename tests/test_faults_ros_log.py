"""A flood of refused messages on ``action_cmd`` writes at most one line a second, and says
how many it held back (issue 26: 36k ``PA`` in 5 s wrote 25,218 stderr lines)."""

from __future__ import annotations

from ros1_bridge.protocol import RateLimitedLog


def test_a_flood_of_refusals_is_told_once_a_second_with_the_count() -> None:
    lines: list[str] = []
    now = [0.0]
    log = RateLimitedLog(lines.append, 1.0, clock=lambda: now[0])
    for k in range(36_000):  # 36k refusals over 5 s
        now[0] = k * 5.0 / 36_000
        log("refused action PA from /flood: 16 actions already queued")
    assert 5 <= len(lines) <= 6 and log.total == 36_000
    assert lines[0] == "refused action PA from /flood: 16 actions already queued"
    assert all("more refusals like it" in line for line in lines[1:])
    told = len(lines) + sum(int(line.split("(")[1].split()[0]) for line in lines[1:]) + log.held
    assert told == 36_000  # every refusal counted, none lost from the telling


def test_a_lone_refusal_is_written_at_once() -> None:
    lines: list[str] = []
    log = RateLimitedLog(lines.append)
    log("refused action 'pa' from /shell")
    assert lines == ["refused action 'pa' from /shell"]
