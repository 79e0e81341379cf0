"""Behaviour digests: what a refactor must not change.

Runs every built-in controller on both conveyor backends in both cases, and the lever press,
each through the ``habitbench run`` command line with fixed seeds, and hashes what the run
left: every bag message (topic, stamp, serialized bytes) and ``summary.json``. The run's
*description* (the ``spec`` in the bag's run info and in the summary, and the version) is
hashed apart, so a refactor that only renames how a run is described shows as exactly that.

    python tests/behaviour/digests.py --write       # record (before a refactor)
    python tests/behaviour/digests.py               # compare with the recorded digests

``tests/test_behaviour_digests.py`` runs the comparison in the suite.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

HERE = Path(__file__).resolve().parent
DIGESTS = HERE / "digests.json"
#: what the reader makes of each golden bag (recorded before the reader's speed-up, apart
#: from the bags' and summaries' digests, which keep their provenance)
READ_DIGESTS = HERE / "read_digests.json"
CONTROLLERS = (
    "mf",
    "mb",
    "random",
    "keramati",
    "uncertainty",
    "entropy-cost",
    "entropy",
    "gating",
    "change-aware",
)
DECISIONS = 600  # the speed shift is moved into the run (decision 300) so both halves count


def cases() -> dict[str, list[str]]:
    """Name -> ``habitbench run`` arguments (without --out)."""
    out: dict[str, list[str]] = {}
    for backend in ("reference", "bullet"):
        for case in ("regular", "speed-shift"):
            for controller in CONTROLLERS:
                args = [
                    "--backend",
                    backend,
                    "--case",
                    case,
                    "--controller",
                    controller,
                    "--decisions",
                    str(DECISIONS),
                    "--seed",
                    "7",
                ]
                if case == "speed-shift":
                    args += shift_args(DECISIONS // 2)
                out[f"conveyor/{backend}/{case}/{controller}"] = args
    for case in ("moderate", "extensive"):
        for controller in ("keramati", "mf", "mb"):
            out[f"lever-press/reference/{case}/{controller}"] = [
                "--task",
                "lever-press",
                "--case",
                case,
                "--controller",
                controller,
                "--seed",
                "3",
            ]
    out.update(more_cases())
    return out


#: the conveyor's other cases (recorded with the first 42 runs' code, before round three's
#: restructuring): their change is placed inside the run like the speed shift's
OTHER_CASES = ("devaluation", "camera-shift", "push-cost")


def more_cases() -> dict[str, list[str]]:
    """Every case of every task at both record levels: the conveyor's other cases with four
    controllers at ``full``; every conveyor case with MF, MB and random at ``decisions``; the
    lever press and the two-step task at ``decisions``; the two-step task at ``full``."""
    out: dict[str, list[str]] = {}
    for backend in ("reference", "bullet"):
        base = ["--backend", backend, "--decisions", str(DECISIONS), "--seed", "7"]
        for case in OTHER_CASES:
            for controller in ("mf", "mb", "random", "keramati"):
                out[f"conveyor/{backend}/{case}/{controller}"] = [
                    *base,
                    "--case",
                    case,
                    "--controller",
                    controller,
                    *shift_args(DECISIONS // 2),
                ]
        for case in ("regular", "speed-shift", *OTHER_CASES):
            for controller in ("mf", "mb", "random"):
                args = [*base, "--case", case, "--controller", controller, "--record", "decisions"]
                if case != "regular":
                    args += shift_args(DECISIONS // 2)
                out[f"conveyor/{backend}/{case}/{controller}/decisions"] = args
    for case in ("moderate", "extensive"):
        for controller in ("keramati", "mb"):
            out[f"lever-press/reference/{case}/{controller}/decisions"] = [
                "--task", "lever-press", "--case", case, "--controller", controller,
                "--seed", "3", "--record", "decisions",
            ]  # fmt: skip
    for case in ("regular", "long"):
        for controller in ("mf", "mb", "lee", "random"):
            for level in ("full", "decisions"):
                out[f"two-step/reference/{case}/{controller}/{level}"] = [
                    "--task", "two-step", "--case", case, "--controller", controller,
                    "--seed", "5", "--record", level,
                ]  # fmt: skip
    return out


def shift_args(decision: int) -> list[str]:
    """How the command line places the speed shift (spelled once, here)."""
    return ["--set", f"task.shift_decision={decision}"]


def _bag_digests(bag: Path) -> tuple[str, dict, dict[str, str]]:
    from rosbags.rosbag1 import Reader

    h = hashlib.sha256()
    per_topic: dict[str, hashlib._Hash] = {}
    run_info: dict = {}
    with Reader(bag) as reader:
        for conn, t_ns, raw in reader.messages():
            if conn.topic == "/habitbench/run_info":
                from rosbags.typesys import Stores, get_typestore

                store = get_typestore(Stores.ROS1_NOETIC)
                run_info = json.loads(store.deserialize_ros1(raw, conn.msgtype).data)
                continue
            line = f"{conn.topic}|{conn.msgtype}|{t_ns}|".encode() + bytes(raw)
            h.update(line)
            per_topic.setdefault(conn.topic, hashlib.sha256()).update(line)
    return h.hexdigest(), run_info, {t: d.hexdigest() for t, d in sorted(per_topic.items())}


def _description_free(d: dict) -> dict:
    return {k: v for k, v in d.items() if k not in ("spec", "habitbench")}


def _canonical(value: object) -> bytes:
    """Bytes that differ when ``value`` does: an array by dtype, shape and bytes; a float by
    its shortest repr (NaN, -0.0); containers element by element (sets and dicts sorted)."""
    import numpy as np

    if isinstance(value, np.ndarray):
        return f"a{value.dtype.str}{value.shape}".encode() + value.tobytes()
    if isinstance(value, dict):
        items = sorted(value.items(), key=lambda kv: repr(kv[0]))
        return b"d{" + b",".join(_canonical(k) + b":" + _canonical(v) for k, v in items) + b"}"
    if isinstance(value, set | frozenset):
        return b"s{" + b",".join(sorted(_canonical(v) for v in value)) + b"}"
    if isinstance(value, list | tuple):
        return f"{type(value).__name__}[".encode() + b",".join(map(_canonical, value)) + b"]"
    return f"{type(value).__name__}:{value!r}".encode()


def read_digests(bag: Path) -> dict[str, str]:
    """What the reader makes of ``bag``: every field of its :class:`recording.RunRecord`
    (every topic, and the analysed ones a sweep reads), and of the analysed result, but for
    the bag's place and the version (the run's description: hashed apart)."""
    import dataclasses

    from habitbench.analysis.runs import ANALYSED_TOPICS, result_of
    from recording import read_run

    out = {}
    for name, topics in (("record", None), ("record_analysed", ANALYSED_TOPICS)):
        rec = read_run(bag, topics)
        h = hashlib.sha256()
        for f in dataclasses.fields(rec):
            value = getattr(rec, f.name)
            if f.name == "path":
                continue
            if f.name == "info":
                value = {k: v for k, v in value.items() if k != "habitbench"}
            h.update(f.name.encode() + b"=" + _canonical(value) + b";")
        out[name] = h.hexdigest()
        if topics is ANALYSED_TOPICS:
            result = dataclasses.asdict(result_of(rec))
            result.pop("path")
            result["spec"] = {k: v for k, v in result["spec"].items() if k != "habitbench"}
            out["result"] = hashlib.sha256(_canonical(result)).hexdigest()
    return out


def digest_run(args: list[str], tmp: Path) -> dict[str, str]:
    out = tmp / hashlib.sha1(" ".join(args).encode()).hexdigest()[:12]
    cmd = [sys.executable, "-m", "habitbench_cli", "run", *args, "--out", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode not in (0, 1):
        raise RuntimeError(f"{' '.join(cmd)} exited {proc.returncode}: {proc.stderr.strip()}")
    bag = out / "run.bag"
    messages, run_info, topics = _bag_digests(bag)
    summary = json.loads((out / "summary.json").read_text())

    def sha(x: object) -> str:
        return hashlib.sha256(json.dumps(x, sort_keys=True).encode()).hexdigest()

    return {
        "bag_file": hashlib.sha256(bag.read_bytes()).hexdigest(),
        "bag_messages": messages,
        "run_info": sha(_description_free(run_info)),
        "summary": sha(_description_free(summary)),
        "summary_file": hashlib.sha256((out / "summary.json").read_bytes()).hexdigest(),
        "spec": sha(summary.get("spec")),
        "topics": topics,
        "read": read_digests(bag),
    }


def compute(jobs: int = 2) -> dict[str, dict[str, str]]:
    table = cases()
    with tempfile.TemporaryDirectory() as tmp, ThreadPoolExecutor(jobs) as pool:
        futures = {name: pool.submit(digest_run, args, Path(tmp)) for name, args in table.items()}
        return {name: f.result() for name, f in futures.items()}


#: the fields a behaviour-preserving change must keep equal (the file hashes and the spec may
#: change when only the run's description changes shape)
BEHAVIOUR = ("bag_messages", "run_info", "summary")


def compare(recorded: dict, now: dict) -> list[str]:
    bad = []
    for name in sorted(set(recorded) | set(now)):
        if name not in now or name not in recorded:
            bad.append(f"{name}: {'missing now' if name not in now else 'not recorded'}")
            continue
        for key in BEHAVIOUR:
            if recorded[name][key] != now[name][key]:
                bad.append(f"{name}: {key} differs")
        if recorded[name]["bag_messages"] != now[name]["bag_messages"]:
            old, new = recorded[name].get("topics", {}), now[name]["topics"]
            bad += [
                f"{name}:   topic {t} differs"
                for t in sorted(set(old) | set(new))
                if old.get(t) != new.get(t)
            ]
    return bad


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help="record the digests (overwrites)")
    ap.add_argument(
        "--write-reads",
        action="store_true",
        help=f"record only what the reader makes of the bags, in {READ_DIGESTS.name}",
    )
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args()
    now = compute(a.jobs)
    reads = {name: d.pop("read") for name, d in now.items()}
    if a.write or a.write_reads:
        if a.write:
            DIGESTS.write_text(json.dumps(now, indent=1, sort_keys=True) + "\n")
        READ_DIGESTS.write_text(json.dumps(reads, indent=1, sort_keys=True) + "\n")
        print(f"wrote {len(now)} digests to {DIGESTS if a.write else READ_DIGESTS}")
        return 0
    recorded = json.loads(DIGESTS.read_text())
    bad = compare(recorded, now)
    recorded_reads = json.loads(READ_DIGESTS.read_text()) if READ_DIGESTS.exists() else {}
    bad += [f"{n}: reads differently" for n in sorted(reads) if reads[n] != recorded_reads.get(n)]
    same_files = sum(
        recorded[n]["bag_file"] == now[n]["bag_file"]
        and recorded[n]["summary_file"] == now[n]["summary_file"]
        for n in now
        if n in recorded
    )
    print(
        json.dumps(
            {"runs": len(now), "behaviour_differs": bad, "byte_identical_files": same_files},
            indent=1,
        )
    )
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
