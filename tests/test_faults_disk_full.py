"""A full disk loses nothing written before it (issue 26, "data lost"): ``run`` stops with one
line naming the condition and the bag, exit 1; the bag is closed and indexed as far as it got
(or, when not even its index fits, refused by every reader in one line); no 0-byte ``.tmp``
file is left. The fault is injected where a bag's bytes reach the disk
(:class:`recording.writer.BagFile`: a file that cannot grow past a capacity) and where a JSON
file is written, so these tests run everywhere; the last ones use a real 200 KB tmpfs when
``mount`` is permitted."""

from __future__ import annotations

import errno
import json
import re
import subprocess
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from habitbench.outputs import write_json_atomic
from habitbench_cli import main
from recording import BagError, WriteFailed, read_run
from recording import writer as W

RUN = ["run", "--decisions", "3000", "--record", "full", "--bag-compression", "none"]
RUN += ["--no-progress"]


def _capacity(monkeypatch: pytest.MonkeyPatch, capacity: int) -> None:
    """Every bag file holds at most ``capacity`` bytes: a write past it writes what fits,
    then fails with ENOSPC, as a full file system does."""
    write = W.BagFile.write

    def limited(self: W.BagFile, data: bytes | memoryview) -> int:
        view = memoryview(data).cast("B")
        room = max(0, capacity - self.tell())
        if len(view) > room:
            write(self, view[:room])
            raise OSError(errno.ENOSPC, "No space left on device")
        return write(self, view)

    monkeypatch.setattr(W.BagFile, "write", limited)


def _no_tmp(root: Path) -> None:
    assert not [p for p in root.rglob("*") if p.name.endswith(".tmp")]


def test_a_full_disk_mid_run_is_one_line_and_the_bag_is_indexed_as_far_as_it_got(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    _capacity(monkeypatch, 2_500_000)  # two 1 MiB chunks fit, the third does not
    out = tmp_path / "X"
    bag = out / "run.bag"
    rc = main([*RUN, "--out", str(out)])
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert rc == 1 and len(lines) == 1 and "Traceback" not in err, err
    assert "No space left on device" in lines[0] and str(bag) in lines[0], err
    n = int(re.search(r"with the (\d+) decision records", lines[0]).group(1))  # type: ignore[union-attr]
    assert 0 < n < 3000
    rec = read_run(bag)  # closed and indexed: every reader reads it
    assert rec.decisions == n and list(rec.indices) == list(range(n))
    assert any("no end record" in p for p in rec.problems)
    assert not (out / "summary.json").exists()  # not a finished run
    _no_tmp(tmp_path)
    rc = main(["analyze", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and "no end record" in err and f"present {n};" in err, err


def test_a_disk_too_full_for_the_index_leaves_a_bag_every_reader_refuses(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    _capacity(monkeypatch, 4_200)  # the header fits, no chunk and no index does
    out = tmp_path / "X"
    rc = main([*RUN, "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 1 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert "No space left on device" in err and "nothing of the bag could be kept" in err
    with pytest.raises(BagError, match="unreadable bag"):
        read_run(out / "run.bag")


def test_a_json_file_that_does_not_fit_leaves_no_tmp_and_its_old_content(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "failed.json"
    write_json_atomic(path, {"old": 1})

    def full(self: Path, data: bytes) -> int:
        self.touch()  # the file is created, then nothing fits: a 0-byte .tmp before
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Path, "write_bytes", full)
    with pytest.raises(WriteFailed, match=f"No space left on device writing {path}"):
        write_json_atomic(path, {"new": 2})
    monkeypatch.undo()
    assert json.loads(path.read_text()) == {"old": 1}
    _no_tmp(tmp_path)


@pytest.fixture
def tiny(tmp_path: Path) -> Iterator[Path]:
    """A real 200 KB tmpfs (root and permission to mount: else skipped, saying so)."""
    mnt = tmp_path / f"tiny-{uuid.uuid4().hex[:6]}"
    mnt.mkdir()
    r = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=200k", "tmpfs", str(mnt)],
        capture_output=True,
        text=True,
    )
    if r.returncode != 0:
        pytest.skip(f"mounting a 200 KB tmpfs is not permitted here: {r.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


def test_run_on_a_200k_tmpfs_is_one_line_exit_1(
    tiny: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tiny / "X"
    rc = main([*RUN, "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 1 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert f"No space left on device writing {out / 'run.bag'}" in err
    _no_tmp(tiny)
    rc = main(["analyze", str(out)])  # what is left is refused in one line, not misread
    assert rc == 2 and "Traceback" not in capsys.readouterr().err


def test_sweep_on_a_200k_tmpfs_leaves_no_tmp_files(
    tiny: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tiny / "S"
    rc = main(
        ["sweep", "--grid", "mf.alpha=0.1,0.2", "--seeds", "1", "--decisions", "3000"]
        + ["--bag-compression", "none", "--jobs", "1", "--no-progress", "--out", str(out)]
    )  # fmt: skip
    err = capsys.readouterr().err
    assert rc == 1 and "Traceback" not in err, err
    assert all("No space left on device" in ln for ln in err.strip().splitlines()), err
    _no_tmp(tiny)
    assert not [p for p in tiny.rglob("*") if p.is_file() and p.stat().st_size == 0]
