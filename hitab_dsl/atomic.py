"""Atomic file writes: a temporary file in the same folder, fsync, os.replace.

Every stage that saves (bundles, diagrams, formatted .hfa files, trained libraries, animations)
writes this way, so a crash or a full disk never leaves a half-written file or loses what was
there. The rules, each tested (tests/test_user_files.py):

- a symlink is written through: its target is replaced, the link stays a link;
- a directory, a device, a FIFO or a socket is never replaced;
- a read-only file is refused (the folder being writable is not enough), and a replaced file
  keeps its mode and its owner;
- the temporary file is hidden and ends in ``.tmp`` (or the writer's own suffix), so a library
  loader never reads it, and it is removed on every exit path Python sees (errors, Ctrl-C, the
  CLI's SIGTERM handler);
- every failure names the file: :class:`WriteError` says which file, why, and what to try.
"""

from __future__ import annotations

import errno
import os
import stat
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from hitab_dsl.reading import kind_of


class WriteError(OSError):
    """A file that was not written; ``str()`` names it, says why and, where one helps, what
    to try. The file as it was before is untouched."""

    def __init__(self, path: str | Path, reason: str, hint: str | None = None,
                 code: int = errno.EIO):
        super().__init__(code, reason, str(path))
        self.reason, self.hint = reason, hint

    def __str__(self) -> str:
        return f"cannot write {self.filename}: {self.reason}" + (
            f" ({self.hint})" if self.hint else "")


def atomic_write(path: str | Path, data: bytes | str, *, make_parents: bool = False) -> Path:
    """Replace ``path`` with ``data`` and return the file written (a symlink's target). The
    folder must exist unless ``make_parents``: a mistyped ``-o`` path is an error, not a new
    directory tree. Raises :class:`WriteError`, which the CLI reports."""
    target = Path(path)
    if make_parents:
        writable_target(target).parent.mkdir(parents=True, exist_ok=True)
    payload = data.encode("utf-8") if isinstance(data, str) else data
    with replacing(target) as tmp:
        with open(tmp, "wb") as handle:
            handle.write(payload)
    return writable_target(target)


def open_stream(path: str | Path, *, overwrite: bool = False):
    """A text file opened for writing line by line (a trace being recorded: each line is
    flushed as it comes, so a crash keeps what was written). ``overwrite`` False: the file
    must not exist (``x``). The one writer besides :func:`atomic_write`."""
    target = writable_target(path) if overwrite else Path(path)
    return open(target, "w" if overwrite else "x", encoding="utf-8", newline="\n")


def writable_target(path: str | Path) -> Path:
    """The file a write to ``path`` replaces: ``path`` itself, or where its symlink points.
    Raises :class:`WriteError` when that is a directory, a device, a FIFO or a socket, a symlink
    loop, or a read-only file."""
    given = Path(path)
    target = given
    if given.is_symlink():
        try:
            os.stat(given)
        except OSError as error:
            if error.errno == errno.ELOOP:
                raise WriteError(given, "it is a symlink loop", code=errno.ELOOP) from None
        target = Path(os.path.realpath(given))
    try:
        info = os.stat(target)
    except FileNotFoundError:
        return target
    except OSError as error:
        raise WriteError(given, error.strerror or str(error), code=error.errno or errno.EIO) \
            from None
    if not stat.S_ISREG(info.st_mode):
        what = kind_of(info.st_mode)
        raise WriteError(given, f"it is {what}; only regular files are replaced",
                         "give the path of a file, not " + what.split(" (")[0],
                         errno.EISDIR if stat.S_ISDIR(info.st_mode) else errno.EINVAL)
    # Root may write anything, so look at the mode bits as well as asking the kernel.
    if not (info.st_mode & 0o222) or not os.access(target, os.W_OK):
        shown = given if target == given else f"{given} (-> {target})"
        raise WriteError(shown, "the file is read-only; it was left as it is",
                         "make it writable (chmod u+w) to allow replacing it", errno.EACCES)
    return target


@contextmanager
def replacing(path: str | Path, *, suffix: str = ".tmp") -> Iterator[Path]:
    """A temporary path beside ``path`` to write to (``suffix`` for writers that pick their
    format from the name). On success it gets the file's mode and owner (a new file the usual
    ``0o666 & ~umask``), is fsynced and moved over ``path`` (over a symlink's target: the link
    stays); on failure it is removed. Raises :class:`WriteError`."""
    given = Path(path)
    target = writable_target(given)
    if not target.parent.is_dir():
        raise WriteError(given, f"the folder {target.parent} does not exist",
                         "create it first", errno.ENOENT)
    try:
        info: os.stat_result | None = target.stat()
        mode = info.st_mode & 0o7777
    except FileNotFoundError:
        info = None
        umask = os.umask(0)
        os.umask(umask)
        mode = 0o666 & ~umask
    try:
        fd, name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=suffix)
    except OSError as error:
        raise _named(error, given) from None
    os.close(fd)
    tmp = Path(name)
    IN_FLIGHT.add(tmp)
    try:
        yield tmp
        os.chmod(tmp, mode)
        if info is not None:
            _keep_owner(tmp, info, given)
        with open(tmp, "rb") as handle:
            os.fsync(handle.fileno())
        os.replace(tmp, target)
    except BaseException as error:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(error, OSError) and not isinstance(error, WriteError):
            raise _named(error, given) from None
        raise
    finally:
        IN_FLIGHT.discard(tmp)


IN_FLIGHT: set[Path] = set()
"""The temporary files of the writes under way: a process that must end at once (the CLI's
signal watchdog) removes them first, so no partial output is left behind."""


def remove_in_flight() -> None:
    for tmp in list(IN_FLIGHT):
        try:
            os.unlink(tmp)
        except OSError:
            pass


def exclusive_lock(path: str | Path):
    """An open file holding an exclusive ``fcntl.flock`` on ``path`` (created if need be; it
    stays empty), to be closed to let go; None where there is no ``fcntl`` or the file cannot
    be opened (the caller then goes on unlocked). Blocks until the lock is free."""
    try:
        import fcntl
    except ImportError:  # not POSIX
        return None
    try:
        handle = open(path, "a")  # noqa: SIM115 - the lock lives as long as the handle
    except OSError:
        return None
    try:
        fcntl.flock(handle.fileno(), fcntl.LOCK_EX)
    except OSError:
        handle.close()
        return None
    return handle


def _keep_owner(tmp: Path, info: os.stat_result, shown: Path) -> None:
    mine = tmp.stat()
    if (mine.st_uid, mine.st_gid) == (info.st_uid, info.st_gid):
        return
    try:
        os.chown(tmp, info.st_uid, info.st_gid)
    except PermissionError:
        raise WriteError(shown, f"it is owned by uid {info.st_uid} and gid {info.st_gid}, and a "
                         "replacement written by this user could not keep that owner",
                         "write it as its owner, or to another path", errno.EPERM) from None


def _named(error: OSError, path: Path) -> WriteError:
    """An OSError of writing ``path`` (a full disk, a permission) as a WriteError naming it."""
    reason = error.strerror or str(error)
    hint = {errno.ENOSPC: "free some space and try again",
            errno.EDQUOT: "free some space and try again",
            errno.EACCES: "check the folder's permissions",
            errno.EROFS: "the file system is read-only"}.get(error.errno or 0)
    return WriteError(path, reason, hint, error.errno or errno.EIO)


__all__ = ["WriteError", "atomic_write", "exclusive_lock", "replacing", "writable_target"]
