"""What sets the size of a run's bag: the same messages rewritten without parts of them.

Runs one reference run (``habitbench run``'s defaults: MF, Regular, 2,500 decisions, full
recording, LZ4), then rewrites its messages with rosbags' writer, chunk size and the
project's LZ4 frames, leaving out one part at a time. The rewritten bags are measurements
only (an empty payload is not a valid message); the bag format is rosbags'. Prints JSON::

    .venv/bin/python benchmarks/bag_size.py [--decisions 2500] [--controller mf]

What each figure says:

- ``index_bytes``: 12 bytes per message (time and offset) that the format keeps after each
  chunk, uncompressed;
- ``empty_payloads``: every message kept with an empty payload: what the message count
  costs (index, record headers with their stamps, connection records);
- ``empty_payloads_one_stamp``: the same with every stamp 0: what the stamps cost;
- ``records_without_times``: the decision records without ``t0`` and ``t1`` (their sim
  times as decimal digits, the least compressible part of the records);
- ``without_records`` and ``without_clock``: a topic left out.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from rosbags.rosbag1 import Writer

from habitbench.loop.runner import Run, RunSpec
from recording import topics as T
from recording.writer import bag_writer

Message = tuple[str, int, bytes]


def run_and_capture(spec: RunSpec, out: Path) -> tuple[dict[str, Any], list[Message]]:
    """Run ``spec`` into ``out``; the connections by topic and the messages in the order the
    run wrote them (a reader gives them in time order, which compresses differently)."""
    conns: dict[str, Any] = {}
    msgs: list[Message] = []
    original = Writer.write

    def write(self: Writer, connection: Any, timestamp: int, data: bytes) -> None:
        conns.setdefault(connection.topic, connection)
        msgs.append((connection.topic, timestamp, bytes(data)))
        original(self, connection, timestamp, data)

    Writer.write = write  # type: ignore[method-assign]
    try:
        Run(spec).execute(out)
    finally:
        Writer.write = original  # type: ignore[method-assign]
    return conns, msgs


def rewrite(conns: dict[str, Any], msgs: Iterable[Message], path: Path) -> int:
    """Bytes of a bag holding ``msgs``, written as the project writes LZ4 bags."""
    path.unlink(missing_ok=True)
    writer = bag_writer(path, "lz4")
    writer.open()
    added: dict[str, Any] = {}
    for topic, c in conns.items():
        added[topic] = writer.add_connection(
            topic,
            c.msgtype,
            msgdef=c.msgdef.data,
            md5sum=c.digest,
            callerid=c.ext.callerid,
            latching=c.ext.latching,
        )
    for topic, t, raw in msgs:
        writer.write(added[topic], t, raw)
    writer.close()
    return path.stat().st_size


def without_times(raw: bytes) -> bytes:
    """A decision record (std_msgs/String of JSON) without its ``t0`` and ``t1``."""
    record = json.loads(raw[4:])
    record.pop("t0", None)
    record.pop("t1", None)
    text = json.dumps(record, separators=(",", ":")).encode()
    return len(text).to_bytes(4, "little") + text


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--decisions", type=int, default=2500)
    ap.add_argument("--controller", default="mf")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        out.mkdir()
        spec = RunSpec(controller=args.controller, decisions=args.decisions)
        conns, msgs = run_and_capture(spec, out)
        bag = out / "run.bag"
        scratch = Path(tmp) / "rewritten.bag"
        variants = {
            "rewritten_as_is": msgs,
            "empty_payloads": [(k, t, b"") for k, t, _ in msgs],
            "empty_payloads_one_stamp": [(k, 0, b"") for k, _, _ in msgs],
            "records_without_times": [
                (k, t, without_times(m) if k == T.DECISION else m) for k, t, m in msgs
            ],
            "without_records": [m for m in msgs if m[0] != T.DECISION],
            "without_clock": [m for m in msgs if m[0] != T.CLOCK],
        }
        sizes = {name: rewrite(conns, ms, scratch) for name, ms in variants.items()}
        result = {
            "controller": args.controller,
            "decisions": args.decisions,
            "messages": len(msgs),
            "bag_bytes": bag.stat().st_size,
            "index_bytes": 12 * len(msgs),
            "payload_bytes_uncompressed": sum(len(m) for _, _, m in msgs),
            "rewritten_bytes": sizes,
        }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
