"""Reading a user's input file: regular files only, never more than a cap, never blocking.

Every file the package reads goes through this module: the files a user names (``.hfa`` files
and their imports, traces, world configs, experiment files), the files a results folder holds
(``experiment.json``, Parquet parts), notebook panel saves, the engine's pass cache, and the
package's own data and sources (:func:`package_text`, :func:`own_source`). A test
(``tests/test_one_reader.py``) fails when code under ``hitab_dsl/`` reads a file another way,
so a new file kind gets these rules by construction. A FIFO, a device, a socket or a directory where a
file is expected is refused before it is opened, so reading never hangs on a pipe with no
writer and ``/dev/zero`` never fills memory; a symlink loop is reported as such; and no more than
``limit + 1`` bytes are ever read, even from a file that grows while it is read.
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path


class UnreadableInput(OSError):
    """An input that cannot be read as a file. ``str()`` is a message for people: what the path
    is and why it is not read; ``reason`` is that message without the path."""

    def __init__(self, path: str | Path, reason: str, code: int = errno.EINVAL):
        super().__init__(code, reason, str(path))
        self.reason = reason

    def __str__(self) -> str:
        return f"{self.filename}: {self.reason}"


class InputTooLarge(UnreadableInput):
    """A regular file larger than the cap; ``size`` is what was seen (at least ``limit + 1``)."""

    def __init__(self, path: str | Path, size: int, limit: int):
        super().__init__(path, f"file is {size:,} bytes, larger than the limit of {limit:,} "
                         "bytes; not read", errno.EFBIG)
        self.size, self.limit = size, limit


def kind_of(mode: int) -> str:
    """What a file of this ``st_mode`` is, for messages: ``a directory``, ``a FIFO``..."""
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    if stat.S_ISREG(mode):
        return "a regular file"
    return "not a regular file"


def regular_file_stat(path: str | Path) -> os.stat_result:
    """``os.stat`` of ``path`` (symlinks followed), refusing anything but a regular file with
    :class:`UnreadableInput`; a missing file raises FileNotFoundError as usual."""
    try:
        info = os.stat(path)
    except OSError as error:
        if error.errno == errno.ELOOP:
            raise UnreadableInput(path, "is a symlink loop (too many levels of symbolic links)",
                                  errno.ELOOP) from None
        raise
    if not stat.S_ISREG(info.st_mode):
        raise UnreadableInput(path, f"is {kind_of(info.st_mode)}, not a regular file",
                              errno.EISDIR if stat.S_ISDIR(info.st_mode) else errno.EINVAL)
    return info


def read_capped(path: str | Path, limit: int) -> bytes:
    """The bytes of the regular file ``path``, at most ``limit`` of them.

    Raises :class:`InputTooLarge` when the file is larger (by its size, or by what could be
    read: a file that grows meanwhile), :class:`UnreadableInput` for anything that is not a
    regular file, and OSError (with the file name) when it cannot be opened.
    """
    info = regular_file_stat(path)
    if info.st_size > limit:
        raise InputTooLarge(path, info.st_size, limit)
    # O_NONBLOCK: should the path become a FIFO between the stat and the open, opening it does
    # not wait for a writer; the fstat below then refuses it.
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0)
    fd = os.open(path, flags)
    try:
        opened = os.fstat(fd)
        if not stat.S_ISREG(opened.st_mode):
            raise UnreadableInput(path, f"is {kind_of(opened.st_mode)}, not a regular file")
        chunks: list[bytes] = []
        remaining = limit + 1
        while remaining > 0:
            chunk = os.read(fd, min(remaining, 1 << 20))
            if not chunk:
                break
            chunks.append(chunk)
            remaining -= len(chunk)
    finally:
        os.close(fd)
    data = b"".join(chunks)
    if len(data) > limit:
        raise InputTooLarge(path, len(data), limit)
    return data


class NotText(UnreadableInput):
    """A file that is not UTF-8 text; ``offset`` is the first bad byte."""

    def __init__(self, path: str | Path, offset: int):
        super().__init__(path, f"is not UTF-8 text (invalid byte at offset {offset:,})")
        self.offset = offset


def read_text(path: str | Path, limit: int) -> str:
    """The UTF-8 text of the regular file ``path``, at most ``limit`` bytes (a BOM dropped):
    :func:`read_capped`, then :class:`NotText` for bytes that are not UTF-8."""
    data = read_capped(path, limit)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as error:
        raise NotText(path, error.start) from None


#: Caps of the file kinds read here besides sources, traces and world configs (whose caps
#: live with their readers): what a sane file of the kind can be, many times over.
EXPERIMENT_BYTES = 1024 * 1024  # an experiment file: a few dozen lines
MANIFEST_BYTES = 64 * 1024 * 1024  # experiment.json: a grid of 100,000 cells fits
PART_BYTES = 1024 * 1024 * 1024  # one Parquet part: a task's runs and their series
PANEL_BYTES = 64 * 1024 * 1024  # a notebook panel's save (a manifest)
PASS_BYTES = 16 * 1024 * 1024  # a pass written out for one plan
OWN_BYTES = 16 * 1024 * 1024  # the package's own sources and data files


def package_text(relative: str) -> str:
    """A data file shipped inside the package (``grammars/hfa.lark``, ``schemas/...``), through
    the import system, so a zipped install works too."""
    from importlib import resources

    return resources.files("hitab_dsl").joinpath(relative).read_text(encoding="utf-8")


def own_source(path: str | Path) -> bytes:
    """The bytes of one of the package's own files (a module the engine's generator copies
    from, or digests), capped like any other read."""
    return read_capped(path, OWN_BYTES)


__all__ = ["EXPERIMENT_BYTES", "InputTooLarge", "MANIFEST_BYTES", "NotText", "OWN_BYTES",
           "PANEL_BYTES", "PART_BYTES", "PASS_BYTES", "UnreadableInput", "kind_of",
           "own_source", "package_text", "read_capped", "read_text", "regular_file_stat"]
