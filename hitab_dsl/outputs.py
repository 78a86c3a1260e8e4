"""Where a command may write: the check that keeps an output option from destroying a file.

Every output option (``hitab compile -o``, ``hitab render -o``, ``hitab run --render``,
``hitab train -o``, a session's ``save``) passes its path through :func:`check_output` before
anything is written. An existing file is *protected* when it is a ``.hfa`` file, a
demonstration trace, or any file inside a library folder the command is reading; a protected
file is replaced only when it is the command's own kind of output (an earlier bundle, diagram,
picture, or trained HFA). On top of that come the rules of every write
(:func:`hitab_dsl.atomic.writable_target`): a symlink is written through to its target,
directories, devices and FIFOs are never replaced, read-only files are refused.
"""

from __future__ import annotations

import errno
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

from hitab_dsl.atomic import WriteError, writable_target
from hitab_dsl.reading import UnreadableInput, read_capped

TRAINED_MARKER = "// Written by hitab_dsl training"
"""A line of every file ``save_trained_hfa`` writes: what makes a .hfa file a training output."""

_HEAD_BYTES = 4096
_BUNDLE_BYTES = 256 * 1024 * 1024


def _head(path: Path) -> bytes:
    with open(path, "rb") as handle:
        return handle.read(_HEAD_BYTES)


def is_trace(path: Path) -> bool:
    """A demonstration trace: a ``.jsonl`` file, or any file whose first line is a trace
    header."""
    if path.suffix.lower() == ".jsonl":
        return True
    first = _head(path).split(b"\n", 1)[0]
    return b'"format": "hitab-trace"' in first or b'"format":"hitab-trace"' in first


def is_bundle(path: Path) -> bool:
    """A bundle ``hitab compile`` wrote: JSON whose ``format`` is ``hitab-bundle``."""
    if not _head(path).lstrip().startswith(b"{"):
        return False
    try:
        data = json.loads(read_capped(path, _BUNDLE_BYTES))
    except (ValueError, UnreadableInput, RecursionError):
        return False
    return isinstance(data, dict) and data.get("format") == "hitab-bundle"


def is_trained_hfa(path: Path) -> bool:
    """A .hfa file written by training (it carries :data:`TRAINED_MARKER`)."""
    return path.suffix == ".hfa" and TRAINED_MARKER.encode() in _head(path)


@dataclass(frozen=True)
class OutputKind:
    """What a command writes: its name in messages and how to recognize an earlier one."""

    name: str
    owns: Callable[[Path], bool]

    @staticmethod
    def by_signature(name: str, suffixes: Iterable[str]) -> "OutputKind":
        """A kind of file recognized by its suffix *and* its first bytes (a ``.png`` that is a
        PNG, an ``.svg`` that is SVG): a trace or a note renamed ``.png`` is not one."""
        wanted = frozenset(s.lower() for s in suffixes)

        def owns(path: Path) -> bool:
            suffix = path.suffix.lower()
            check = SIGNATURES.get(suffix)
            return suffix in wanted and check is not None and check(_head(path))

        return OutputKind(name, owns)


#: How the first bytes of each picture, animation or diagram format begin.
SIGNATURES: dict[str, Callable[[bytes], bool]] = {
    ".png": lambda head: head.startswith(b"\x89PNG\r\n\x1a\n"),
    ".gif": lambda head: head.startswith((b"GIF87a", b"GIF89a")),
    ".mp4": lambda head: head[4:8] == b"ftyp",
    ".pdf": lambda head: head.startswith(b"%PDF-"),
    ".svg": lambda head: b"<svg" in head,
    ".dot": lambda head: head.lstrip().startswith((b"digraph", b"graph", b"strict", b"//")),
}


BUNDLE = OutputKind("bundle", is_bundle)
TRAINED_HFA = OutputKind("trained HFA", is_trained_hfa)


def check_output(path: str | Path, kind: OutputKind, reading: Iterable[str | Path] = ()) -> Path:
    """The file to write for output ``path`` (a symlink's target), or :class:`WriteError`
    saying why it is not written. ``reading`` are the library files the command reads: every
    file inside their folders (at any depth) is protected."""
    given = Path(path)
    target = writable_target(given)
    try:
        exists = target.is_file()
    except OSError:
        exists = False
    if not exists:
        return target
    real = target.resolve()
    folders = {Path(p).resolve().parent for p in reading}
    if real.suffix.lower() == ".hfa":
        what = "a .hfa file"
    elif is_trace(real):
        what = "a demonstration trace"
    elif any(real.is_relative_to(folder) for folder in folders):
        what = "a file inside the library folder being read"
    else:
        return target
    if kind.owns(real):
        return target
    shown = f"{given} (-> {real})" if given.is_symlink() else given
    raise WriteError(shown, f"it is {what}, not an earlier {kind.name}; it was left as it is",
                     f"write the {kind.name} to another path", errno.EEXIST)


MAX_SCANNED = 10_000
"""Entries of an output folder looked at for sources and traces (a results folder has a few)."""


def check_output_folder(path: str | Path, what: str = "results") -> Path:
    """``path`` as a folder a command may fill with its files (``hitab experiment --out``,
    ``hitab report --out``), or :class:`WriteError`: a folder holding library sources (.hfa
    files) or demonstration traces is someone's own work, not a place for results."""
    folder = Path(path)
    if os.path.lexists(folder) and not folder.is_dir():
        raise WriteError(folder, "it is not a folder", f"give a folder for the {what}",
                         errno.ENOTDIR)
    if not folder.is_dir():
        return folder
    with os.scandir(folder) as entries:
        for count, entry in enumerate(entries):
            if count >= MAX_SCANNED:
                break
            name = Path(entry.path)
            if name.suffix.lower() == ".hfa":
                found = f"library sources ({entry.name})"
            elif entry.is_file() and is_trace(name):
                found = f"demonstration traces ({entry.name})"
            else:
                continue
            raise WriteError(folder, f"it holds {found}; {what} are not written among them",
                             f"choose a folder of their own, such as out/{folder.name}",
                             errno.EEXIST)
    return folder


__all__ = ["BUNDLE", "OutputKind", "TRAINED_HFA", "TRAINED_MARKER", "check_output",
           "check_output_folder", "is_bundle", "is_trace", "is_trained_hfa"]
