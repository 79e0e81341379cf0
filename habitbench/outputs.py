"""The one check of every command's output path (``--out``), made before any work starts.

``habitbench_cli/__init__.py`` calls :func:`check_output` for every subcommand that has ``--out``
(a directory for ``run``, ``paper``, ``sweep``, ``compare``, ``map``, ``two-step``,
``lever-press``, ``analyze``; a file for ``render``), and
:func:`habitbench.loop.runner.prepare_output` for every run directory, so no command checks its
own; the ROS nodes' ``--record`` has its own (:func:`ros1_bridge.ros_env.check_record_path`).
Nothing is created here: a refused path leaves nothing behind.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from habitbench.errors import ConfigError, OutputExistsError
from recording.errors import WriteFailed


def _nearest_existing(path: Path) -> Path:
    p = path.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _writable(p: Path) -> bool:
    # os.access asks with the real uid: as root every directory is writable, as another user
    # the mode bits and ACLs decide (what the later mkdir/open would meet)
    return os.access(p, os.W_OK | os.X_OK)


def check_output(path: str | Path, kind: str = "dir", option: str = "--out") -> Path:
    """Refuse, with one line, an output path the command could not use.

    ``kind="dir"``: ``path`` is, or will be created as, a directory: it must not exist as
    anything else, and it (or, if new, its nearest existing ancestor, which must be a
    directory) must be writable. ``kind="file"``: ``path`` will be a new file: it must not be a
    directory, and its directory must exist, or be creatable, and be writable.

    Raises:
        OutputExistsError: the path exists as the wrong kind of thing.
        ConfigError: an ancestor is a file, or the place is not writable.
    """
    p = Path(path)
    if kind == "file" and p.is_dir():
        raise OutputExistsError(f"{option} {p} is a directory; give a file name")
    if kind == "dir" and p.exists() and not p.is_dir():
        raise OutputExistsError(f"{option} {p} exists and is not a directory")
    target = p if kind == "dir" else p.parent
    base = _nearest_existing(target)
    if not base.is_dir():
        raise ConfigError(f"cannot create {option} {p}: {base} is not a directory")
    if not _writable(base):
        raise ConfigError(f"cannot write to {option} {p}: permission denied ({base})")
    return p


def json_ready(data: Any) -> Any:
    """``data`` with every non-finite float (NaN, ±Infinity) as None: what every JSON file a
    command writes goes through, since ``json.dumps`` would write ``NaN``/``Infinity``, which
    are not JSON (a strict reader, ``jq`` or a browser, refuses the file). A value without
    data (the slope of a run too short to have one) is ``null``."""
    if isinstance(data, float):
        return data if math.isfinite(data) else None
    if isinstance(data, Mapping):
        return {k: json_ready(v) for k, v in data.items()}
    if isinstance(data, list | tuple):
        return [json_ready(v) for v in data]
    return data


def write_json_atomic(path: str | Path, data: Any) -> None:
    """Write ``data`` (:func:`json_ready`) to ``path`` as a whole or not at all: to a
    temporary file beside it, then renamed over it. The one way a command writes a JSON file
    that marks a state (a run's summary, a failed run's ``failed.json``, a protocol).

    Raises:
        WriteFailed: the file could not be written (a full disk): the temporary file is
            removed (never a 0-byte ``.tmp`` left), ``path`` keeps its old content if any.
    """
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    text = json.dumps(json_ready(data), indent=2, sort_keys=True) + "\n"
    try:
        tmp.write_bytes(text.encode())
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        if isinstance(exc, PermissionError | IsADirectoryError | NotADirectoryError):
            raise  # a refusal of the place, told as such by the CLI
        what = exc.strerror or type(exc).__name__
        raise WriteFailed(f"{what} writing {path} (nothing partial left)") from None
