"""A flood of refused messages on ``action_cmd`` writes at most one line a second, and says
how many it held back (issue 26: 36k ``PA`` in 5 s wrote 25,218 stderr lines)."""

from __future__ import annotations

import pytest
from rosutil import requires_ros, wait_for

from recording import topics as T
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


@pytest.mark.ros
@requires_ros
def test_a_live_flood_on_action_cmd_is_told_in_a_few_lines(ros_master) -> None:
    """The reproducer on a real rosmaster: ``rostopic pub -r 2000 … PA`` past the queue's cap.
    The sim refuses the overflow; its stderr holds a few lines, each telling how many
    refusals it stands for (the old sim wrote one line per refused message)."""
    m = ros_master
    sim = m.habitbench("ros", "sim", name="sim")
    sim.wait_log("lockstep mode")
    flood = m.spawn(
        ["rostopic", "pub", "-r", "2000", T.ACTION_CMD, "std_msgs/String", "PA"], name="flood"
    )
    # the event: the limiter's first summary, so the flood outlasted one interval
    wait_for(lambda: "more refusals like it" in sim.stderr, 90.0, "a summary of held lines")
    flood.kill()
    lines = [ln for ln in sim.stderr.splitlines() if "refused action PA" in ln]
    held = sum(int(ln.split("(")[1].split()[0]) for ln in lines if "more refusals" in ln)
    assert held >= 10 * len(lines), (held, lines)  # each line stands for many refusals
    assert "Traceback" not in sim.stderr
