"""Atomic file writes: a temporary file in the same folder, fsync, os.replace.

Every stage that saves (bundles, diagrams, formatted .hfa files, trained libraries, animations)
writes this way, so a crash or a full disk never leaves a half-written file or loses what was
there, and a rewritten file keeps its permissions.
"""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator


def atomic_write(path: str | Path, data: bytes | str, *, make_parents: bool = False) -> None:
    """Replace ``path`` with ``data``. The folder must exist unless ``make_parents``: a
    mistyped ``-o`` path is an error, not a new directory tree. Raises OSError, which the CLI
    reports."""
    target = Path(path)
    if make_parents:
        target.parent.mkdir(parents=True, exist_ok=True)
    payload = data.encode("utf-8") if isinstance(data, str) else data
    with replacing(target) as tmp:
        with open(tmp, "wb") as handle:
            handle.write(payload)


@contextmanager
def replacing(path: str | Path, *, suffix: str = ".tmp") -> Iterator[Path]:
    """A temporary path beside ``path`` to write to (``suffix`` for writers that pick their
    format from the name). On success it gets the file's permissions (a new file the usual
    ``0o666 & ~umask``), is fsynced and moved over ``path``; on failure it is removed."""
    target = Path(path)
    if not target.parent.is_dir():
        raise FileNotFoundError(2, "no such directory", str(target.parent))
    try:
        mode = target.stat().st_mode & 0o7777
    except FileNotFoundError:
        umask = os.umask(0)
        os.umask(umask)
        mode = 0o666 & ~umask
    fd, name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=suffix)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, mode)
        with open(tmp, "rb") as handle:
            os.fsync(handle.fileno())
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
