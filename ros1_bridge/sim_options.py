"""Options of ``habitbench ros sim`` and their validation.

Apart from the node so that the command line can build and check them before ROS is started
or a (possibly heavy) world is built.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from habitbench.errors import ConfigError
from habitbench.limits import (
    MAX_CLOCK_HZ,
    MAX_DECISIONS,
    MAX_QUEUE,
    MAX_RATE,
    MAX_TIMEOUT_S,
    check_count,
    check_number,
)
from recording import DEFAULT_COMPRESSION, check_recording
from ros1_bridge.ros_env import check_record_path
from tasks.registry import check_backend, get_case, get_task

#: how the sim charges time: ``lockstep`` waits for each action, ``realtime`` runs on its own
MODES = ("lockstep", "realtime")


@dataclass(frozen=True)
class SimOptions:
    """What the sim node runs and how (one field per ``habitbench ros sim`` option)."""

    task: str = "conveyor"
    backend: str = "reference"
    case: str = "regular"
    seed: int = 0
    sets: Mapping[str, str] = field(default_factory=dict)
    mode: str = "lockstep"
    rate: float = 1.0
    decisions: int = 0  # 0: until stopped
    record: str | None = None
    queue: int = 16
    start_paused: bool = False
    master_timeout_s: float = 30.0
    clock_hz: float = 50.0
    camera_images: bool = True
    bag_compression: str = DEFAULT_COMPRESSION  # of the --record bag

    def validate(self) -> None:
        """Refuse options the node could not run with, before anything is started.

        Raises:
            ConfigError: an unknown task, backend, case or mode, a value out of range, a
                setting that is not ``task.*``, or a ``record`` path that exists or has no
                directory (nothing is overwritten).
        """
        check_backend(self.task, self.backend)
        get_case(get_task(self.task), self.case)
        if self.mode not in MODES:
            raise ConfigError(f"unknown mode {self.mode!r}; choose {', '.join(MODES)}")
        check_number("--rate", self.rate, MAX_RATE)
        check_count("--decisions", self.decisions, MAX_DECISIONS, low=0)
        check_count("--queue", self.queue, MAX_QUEUE)
        check_number("--master-timeout", self.master_timeout_s, MAX_TIMEOUT_S)
        check_number("--clock-hz", self.clock_hz, MAX_CLOCK_HZ)
        bad = sorted(k for k in self.sets if not k.startswith("task."))
        if bad:
            raise ConfigError(
                f"the sim node takes only task.* settings, not {bad[0]!r} "
                "(controller settings go to `habitbench ros decide`)"
            )
        check_record_path(self.record)
        check_recording(self.bag_compression)
