"""Atomic file writes: a temporary file in the same folder, fsync, os.replace.

Every stage that saves (bundles, diagrams, formatted .hfa files, trained libraries) writes this
way, so a crash or a full disk never leaves a half-written file or loses what was there.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def atomic_write(path: str | Path, data: bytes | str, *, make_parents: bool = False) -> None:
    """Replace ``path`` with ``data``. The file keeps its permissions (a new one gets the usual
    ``0o666 & ~umask``). The folder must exist unless ``make_parents``: a mistyped ``-o`` path
    is an error, not a new directory tree. Raises OSError, which the CLI reports."""
    target = Path(path)
    if make_parents:
        target.parent.mkdir(parents=True, exist_ok=True)
    elif not target.parent.is_dir():
        raise FileNotFoundError(2, "no such directory", str(target.parent))
    payload = data.encode("utf-8") if isinstance(data, str) else data
    try:
        mode = target.stat().st_mode & 0o7777
    except FileNotFoundError:
        umask = os.umask(0)
        os.umask(umask)
        mode = 0o666 & ~umask
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    try:
        os.chmod(tmp, mode)
        with os.fdopen(fd, "wb") as handle:
            handle.write(payload)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
