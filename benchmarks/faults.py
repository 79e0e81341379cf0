"""Fault injection: damage habitbench bags (and inputs) and check that every try ends in a
named error or warning, never in plausible numbers without one.

    python benchmarks/faults.py [--decisions N] [--tries N] [--seed S] [--out DIR]

prints one JSON document: per kind of damage, how many tries, how many gave a named error
(the bag refused, ``BagError``), a named warning (read but marked: ``IncompleteBag`` or
``problems``), the undamaged bag's numbers exactly (the damage hit bytes the analysis does
not use, e.g. padding or a value topic that the decision records repeat), and numbers that
differ from the undamaged bag's without a warning ("silent": must be 0).

The damage functions are imported by ``tests/test_faults_bags.py``, which runs a short
version of the same tries.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import sys
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from rosbags.rosbag1 import Reader, Writer

#: what a damaged bag's analysis can end in
NAMED_ERROR, NAMED_WARNING, SAME, SILENT = "named error", "named warning", "same numbers", "silent"


def copy_bag(
    src: Path, dst: Path, keep: Callable[[str, int, int], bool] = lambda topic, t, k: True
) -> Path:
    """Copy ``src`` to ``dst`` keeping the messages for which ``keep(topic, stamp, k)``
    holds (``k``: the message's position in its topic), as ``rosbag filter`` would."""
    seen: dict[str, int] = {}
    with Reader(src) as reader, Writer(dst) as writer:
        conns = {}
        for c in reader.connections:
            ext = c.ext
            conns[c.id] = writer.add_connection(
                c.topic,
                c.msgtype,
                msgdef=c.msgdef.data,
                md5sum=c.digest,
                callerid=getattr(ext, "callerid", None),
                latching=getattr(ext, "latching", None),
            )
        for c, t, raw in reader.messages():
            k = seen.get(c.topic, 0)
            seen[c.topic] = k + 1
            if keep(c.topic, t, k):
                writer.write(conns[c.id], t, raw)
    return dst


def only_topics(src: Path, dst: Path, topics: Iterable[str]) -> Path:
    """``rosbag filter src dst "topic in topics"``."""
    wanted = set(topics)
    return copy_bag(src, dst, lambda topic, t, k: topic in wanted)


def drop_first(src: Path, dst: Path, topics: Iterable[str], n: int) -> Path:
    """The first ``n`` messages of ``topics`` lost (a recorder that connected late)."""
    lost = set(topics)
    return copy_bag(src, dst, lambda topic, t, k: topic not in lost or k >= n)


def drop_some(src: Path, dst: Path, topics: Iterable[str], positions: Iterable[int]) -> Path:
    """Messages at ``positions`` of ``topics`` lost (a recorder that fell behind)."""
    lost, where = set(topics), set(positions)
    return copy_bag(src, dst, lambda topic, t, k: topic not in lost or k not in where)


def cut_at(src: Path, dst: Path, t_ns: int) -> Path:
    """Only the messages stamped before ``t_ns``: a run cut short (``rosbag filter`` on
    time), properly closed."""
    return copy_bag(src, dst, lambda topic, t, k: t < t_ns)


def truncate(src: Path, dst: Path, offset: int) -> Path:
    """The first ``offset`` bytes of ``src`` (a copy interrupted, a disk full)."""
    dst.write_bytes(src.read_bytes()[:offset])
    return dst


def flip_byte(src: Path, dst: Path, offset: int, mask: int = 0xFF) -> Path:
    """``src`` with one byte XOR ``mask`` at ``offset``."""
    data = bytearray(src.read_bytes())
    data[offset] ^= mask
    dst.write_bytes(bytes(data))
    return dst


def random_file(dst: Path, size: int, seed: int) -> Path:
    """``size`` random bytes (a file that is no bag at all), optionally with a bag's magic."""
    rng = random.Random(seed)
    data = bytes(rng.getrandbits(8) for _ in range(size))
    if seed % 2:
        data = b"#ROSBAG V2.0\n" + data
    dst.write_bytes(data)
    return dst


def analysis_of(bag: Path) -> tuple[str, Any]:
    """What ``habitbench analyze`` would make of one bag: (kind, detail)."""
    import recording
    from habitbench.analysis.runs import read_record
    from recording import BagError

    incomplete = getattr(recording, "IncompleteBag", ())  # () on a checkout before it
    try:
        r = read_record(bag)
    except incomplete as exc:
        return NAMED_WARNING, str(exc)
    except BagError as exc:
        return NAMED_ERROR, str(exc)
    return "numbers", _numbers(r.summary)


def _numbers(summary: dict[str, Any]) -> dict[str, Any]:
    out = {}
    for k, v in summary.items():
        if isinstance(v, float) and math.isnan(v):
            out[k] = "nan"
        else:
            out[k] = v
    return out


def classify(bag: Path, reference: dict[str, Any]) -> str:
    """``NAMED_ERROR``, ``NAMED_WARNING``, ``SAME`` (the undamaged bag's numbers) or
    ``SILENT`` (other numbers, no warning)."""
    try:
        kind, detail = analysis_of(bag)
    except Exception as exc:  # noqa: BLE001 - an unnamed crash is a failure of its own
        return f"crash: {type(exc).__name__}: {exc}"
    if kind != "numbers":
        return kind
    return SAME if detail == reference else SILENT


def damage_tries(bag: Path, work: Path, tries: int, seed: int) -> dict[str, list[str]]:
    """Truncations at random offsets, single-byte flips at random offsets, random files:
    each classified against the undamaged bag's analysis."""
    kind, reference = analysis_of(bag)
    assert kind == "numbers", reference
    rng = random.Random(seed)
    size = bag.stat().st_size
    out: dict[str, list[str]] = {"truncated": [], "byte flipped": [], "random bytes": []}
    for k in range(tries):
        d = truncate(bag, work / f"trunc{k}.bag", rng.randrange(0, size))
        out["truncated"].append(classify(d, reference))
        d = flip_byte(bag, work / f"flip{k}.bag", rng.randrange(0, size), rng.randrange(1, 256))
        out["byte flipped"].append(classify(d, reference))
        d = random_file(work / f"random{k}.bag", rng.randrange(0, 4096), seed * 1000 + k)
        out["random bytes"].append(classify(d, reference))
    return out


def tally(results: dict[str, list[str]]) -> dict[str, dict[str, int]]:
    table = {}
    for name, outcomes in results.items():
        row = {"tries": len(outcomes)}
        for o in outcomes:
            key = o if o in (NAMED_ERROR, NAMED_WARNING, SAME, SILENT) else "crash"
            row[key] = row.get(key, 0) + 1
        table[name] = row
    return table


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--decisions", type=int, default=300)
    ap.add_argument("--tries", type=int, default=200, help="tries per kind of damage")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    from habitbench.loop.runner import RunSpec, run

    results: dict[str, list[str]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for compression in ("lz4", "none"):
            spec = RunSpec(
                controller="mf",
                decisions=args.decisions,
                seed=args.seed,
                bag_compression=compression,
            )
            run(spec, work / compression)
            tries = damage_tries(work / compression / "run.bag", work, args.tries, args.seed)
            for kind, outcomes in tries.items():
                results[f"{kind} ({compression})"] = outcomes
    table = tally(results)
    crashes = sorted({o for v in results.values() for o in v if o.startswith("crash")})
    json.dump(
        {
            "command": "python benchmarks/faults.py " + " ".join(argv or sys.argv[1:]),
            "decisions": args.decisions,
            "table": table,
            "crashes": crashes,
        },
        sys.stdout,
        indent=2,
    )
    print()
    silent = sum(row.get(SILENT, 0) + row.get("crash", 0) for row in table.values())
    return 1 if silent else 0


if __name__ == "__main__":
    sys.exit(main())
