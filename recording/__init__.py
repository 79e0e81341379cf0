"""Recording: ROS 1 bags and the topic table, written and read with ``rosbags`` (no rospy).

A run's bag holds the topics and types the live bridge publishes (:mod:`recording.topics`);
:class:`BagRecorder` writes it, :func:`read_run` reads it back for analysis.
"""

from recording.errors import BagError, IncompleteBag, WriteFailed
from recording.messages import Messages, deserialize, serialize
from recording.reader import (
    RECORD_TOPICS,
    RunRecord,
    check_whole,
    read_run,
    read_whole_run,
    read_written,
)
from recording.writer import (
    COMPRESSIONS,
    DEFAULT_COMPRESSION,
    RECORD_LEVELS,
    BagRecorder,
    DecisionRecord,
    check_recording,
)

__all__ = [
    "COMPRESSIONS",
    "DEFAULT_COMPRESSION",
    "RECORD_LEVELS",
    "RECORD_TOPICS",
    "BagError",
    "BagRecorder",
    "IncompleteBag",
    "DecisionRecord",
    "Messages",
    "RunRecord",
    "deserialize",
    "read_run",
    "read_whole_run",
    "check_whole",
    "read_written",
    "check_recording",
    "serialize",
    "WriteFailed",
]
