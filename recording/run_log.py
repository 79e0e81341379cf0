"""The run protocol, written once: what every run (a headless runner's, a live sim node's)
records of itself besides its decisions.

A run's bag opens with its run info (:data:`recording.topics.RUN_INFO`, then ``/clock`` at 0)
and ends with an end record: the run info again, its status, its final sim time and the
digest of its decision records (:class:`RecordsDigest`), which a reader recomputes. Between
them, each decision's record goes to the bag (or only into the digest, when nothing is
recorded), and the reward, expert and latency series of the run's summary are taken from it.

Why here: the runner and the sim node each kept these books, in two copies that had to stay
alike for their bags to read alike.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Iterable
from typing import Any

from recording import topics as T
from recording.messages import Messages
from recording.writer import BagRecorder, DecisionRecord, decision_record_bytes


class RecordsDigest:
    """What a run's end record says of its decision records: a SHA-256 over every record's
    JSON (each followed by a newline, in index order) and the run's final sim time.

    Why: a bag has no checksums; a flipped byte in a record or in the final clock would give
    plausible wrong numbers. The reader recomputes this and names a mismatch.
    """

    def __init__(self, texts: Iterable[bytes] = ()) -> None:
        self._records = hashlib.sha256()
        self._pending: list[bytes] = []  # records counted, not yet hashed (in order)
        for text in texts:
            self.add(text)

    @classmethod
    def of_texts(cls, texts: list[str]) -> RecordsDigest:
        """The digest of every record's JSON text (in index order) at once: UTF-8 of the
        texts joined is the texts' UTF-8 joined, so the hash is :meth:`add`'s of each."""
        digest = cls()
        if texts:
            digest._records.update(("\n".join(texts) + "\n").encode())
        return digest

    def add(self, text: bytes) -> None:
        """Count one decision record's JSON (the next in index order). Hashed a batch at a
        time: SHA-256 of the batch's bytes joined is that of each in turn (the hash's code
        then runs once for many decisions, not between each decision's others)."""
        pending = self._pending
        pending.append(text)
        if len(pending) >= 128:
            self._hash_pending()

    def _hash_pending(self) -> None:
        pending = self._pending
        if pending:
            pending.append(b"")  # every record followed by a newline, the last one too
            self._records.update(b"\n".join(pending))
            pending.clear()

    def hexdigest(self, clock_ns: int) -> str:
        """The digest of the records counted so far, ending at sim time ``clock_ns``."""
        self._hash_pending()
        return hashlib.sha256(
            self._records.digest() + f"clock_ns={int(clock_ns)}".encode()
        ).hexdigest()


#: decisions whose records :meth:`RunLog.add` keeps before recording them in a row (the
#: digest hashes 128 at a time too)
RECORD_BATCH = 128


class RunLog:
    """One run's books: its run info at the start and at the end, the digest of its decision
    records, and the series its summary is computed from.

    Args:
        info: the run's description now (called at the start, at the end, and for every
            status the caller reports: a live sim's changes as it runs).
        bag: where the run is recorded; None: nothing is written (the digest and the series
            are kept all the same: a live sim publishes them).
    """

    def __init__(self, info: Callable[[], dict[str, Any]], bag: BagRecorder | None = None) -> None:
        self.info = info
        self.bag = bag
        self.digest = RecordsDigest()
        self.rewards: list[float] = []
        self.experts: list[str] = []
        self.latencies: list[float] = []
        #: records handed over by :meth:`add`, recorded with the next batch (in order)
        self._pending: list[DecisionRecord] = []

    @property
    def decisions(self) -> int:
        """Decisions recorded so far (or handed over to be, :meth:`add`)."""
        return len(self.rewards) + len(self._pending)

    def begin(self) -> None:
        """Write the run info at sim time 0, then ``/clock`` 0 (the bag's first messages)."""
        if self.bag is not None:
            self.bag.write(T.RUN_INFO, 0, _json_string(self.info()))
            self.bag.write(T.CLOCK, 0, Messages.clock(0))

    def add(self, record: DecisionRecord) -> None:
        """Record one decision with the next :data:`RECORD_BATCH` (:meth:`flush`): for a
        driver that needs nothing back from it (the headless runner; a live sim publishes
        each record's JSON at once, :meth:`decision`).

        Why batched: a decision's record costs half as much again serialized between the
        decision's other work as in a row with other records (the CPU's caches then hold
        the recording's code and data, not the decision layer's and the task's): the runner
        with MF ran 1.15x faster. The bag is the same bytes, and no later: the bag writer
        keeps records until a chunk is whole anyway."""
        pending = self._pending
        pending.append(record)
        if len(pending) >= RECORD_BATCH:
            self.flush()

    def flush(self) -> None:
        """Record the decisions handed over by :meth:`add` and not recorded yet."""
        pending = self._pending
        if pending:
            self._pending = []
            for record in pending:
                self._record(record)

    def decision(self, record: DecisionRecord) -> bytes:
        """Record one decision now (to the bag, the digest and the series), after any
        handed over before it; returns its record's JSON (what a live sim publishes)."""
        self.flush()
        return self._record(record)

    def _record(self, record: DecisionRecord) -> bytes:
        if self.bag is not None:
            text = self.bag.write_decision(record)
        else:
            text = decision_record_bytes(record)
        self.digest.add(text)
        self.rewards.append(float(record.reward))
        self.experts.append(record.expert)
        self.latencies.append(float(record.latency_s))
        return text

    def status(self, clock_ns: int, **fields: Any) -> dict[str, Any]:
        """The run info with ``fields`` (its status), the sim time ``clock_ns`` and the
        digest of the records so far at it."""
        self.flush()
        return {
            **self.info(),
            **fields,
            "clock_ns": clock_ns,
            "records_sha256": self.digest.hexdigest(clock_ns),
        }

    def end(self, clock_ns: int, **fields: Any) -> None:
        """Write the end record (:meth:`status`) at ``clock_ns``: a reader compares the
        decisions it holds with it; a bag without one is of a run that did not end."""
        self.flush()
        if self.bag is not None:
            self.bag.write(T.RUN_INFO, clock_ns, _json_string(self.status(clock_ns, **fields)))


def _json_string(value: dict[str, Any]) -> Any:
    return Messages.string(json.dumps(value, sort_keys=True))
