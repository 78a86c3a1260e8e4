"""Checking the library around an open file, as ``hitab validate`` does, fast enough to run on
every keystroke.

A file belongs to the library folder it sits in (``hitab validate FOLDER``): every ``.hfa`` file
of the folder is loaded, imports followed, with the editor's unsaved buffers read in place of
the files on disk. The diagnostics are the validator's own: the same loader and resolver, then
the world check once the library resolved cleanly. What makes it fast is the parse cache: a
file whose text (for a buffer) or size and modification time (on disk) did not change keeps
its parse, so one edit costs one file's parse plus the resolution of the library.
"""

from __future__ import annotations

import gc
import hashlib
import os
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, Mapping

from hitab_dsl.diagnostics import Diagnostic
from hitab_dsl.language.parser import ParseResult, parse_file
from hitab_dsl.model.loader import LoadedFiles, hfa_files, load_files
from hitab_dsl.model.model import Library
from hitab_dsl.model.resolve import resolve
from hitab_dsl.worlds.registry import check_library


def absolute(path: str | Path) -> Path:
    """A path as the server keys it: absolute, ``..`` folded, symlinks kept (the editor's
    name for a file, not the file it links to)."""
    return Path(os.path.abspath(path))


def library_of(path: Path) -> tuple[Path | None, Path]:
    """(library folder or None, key) of the file at ``path``: its folder, unless the file is
    hidden, not a ``.hfa`` file or in no folder that exists (a new buffer), which is then
    checked on its own."""
    if path.suffix == ".hfa" and not path.name.startswith(".") and path.parent.is_dir():
        return path.parent, path.parent
    return None, path


class ParseCache:
    """The last parse of each file, reused while its text, or its size and modification time
    on disk, stay the same. One entry per file, so the cache never outgrows the library."""

    def __init__(self) -> None:
        self._entries: dict[str, tuple[tuple[object, ...], ParseResult]] = {}
        self.hits = 0
        self.misses = 0

    def parse(self, path: str | Path, *, text: str | None = None) -> ParseResult:
        name = str(path)
        if text is not None:
            key: tuple[object, ...] = ("text", hashlib.blake2b(
                text.encode("utf-8", "surrogatepass"), digest_size=16).digest())
        else:
            try:
                info = os.stat(path)
            except OSError:  # missing, a symlink loop...: parse_file says which, every time
                return parse_file(path)
            key = ("disk", info.st_mode, info.st_size, info.st_mtime_ns, info.st_ino)
        entry = self._entries.get(name)
        if entry is not None and entry[0] == key:
            self.hits += 1
            return entry[1]
        self.misses += 1
        result = parse_file(path, text=text)
        self._entries[name] = (key, result)
        return result


@dataclass
class Snapshot:
    """One check of one library: its files, the resolved library, every diagnostic by file."""

    key: Path
    root: Path | None
    loaded: LoadedFiles
    library: Library
    diagnostics: dict[Path, list[Diagnostic]]  # absolute path -> its diagnostics, sorted
    texts: dict[Path, str]  # absolute path -> the text checked (buffer or disk)
    parsed: dict[Path, ParseResult] = field(default_factory=dict)

    def files(self) -> list[Path]:
        return sorted(set(self.parsed) | set(self.diagnostics))


def release(snapshot: Snapshot) -> None:
    """Break the one reference cycle a check makes (each HFA points back to its library, so
    that a notebook can draw it): an old check is then freed by reference counting as soon as
    it is replaced, and leaves no garbage for the cyclic collector (measured: 5 MB a check
    of 20,000 lines until a full collection, which itself took 1.5 s)."""
    for hfa in snapshot.library.all_hfas().values():
        hfa.library = None


def checkable_text(text: str) -> str:
    """``text`` as the parser can take it: lone surrogates (which a client may send and UTF-8
    cannot encode) become U+FFFD, which the validator reports like any stray character."""
    try:
        text.encode("utf-8")
        return text
    except UnicodeEncodeError:
        return text.encode("utf-8", "surrogatepass").decode("utf-8", "replace")


class Checker:
    """Checks libraries with the validator's pipeline and keeps what can be kept between
    checks: the parses of unchanged files, and the last good parse of each file (what the
    outline and completion use while a file is half typed)."""

    def __init__(self) -> None:
        self.cache = ParseCache()
        self.last_good: dict[Path, ParseResult] = {}

    def check(self, path: Path, buffers: Mapping[Path, str]) -> Snapshot:
        """Check the library that holds ``path``; ``buffers`` are the open files' texts."""
        with _collector_paused():
            return self._check(absolute(path), buffers)

    def _check(self, path: Path, buffers: Mapping[Path, str]) -> Snapshot:
        root, key = library_of(path)
        unsaved = {p: checkable_text(t) for p, t in buffers.items()}
        if root is not None:
            starts = set(hfa_files(root))
            starts.update(p for p in unsaved if p.parent == root and p.suffix == ".hfa"
                          and not p.name.startswith("."))
            starts.add(path)
            loaded = load_files(root, sorted(starts), unsaved, parse=self.cache.parse)
        else:
            loaded = load_files(None, [path], unsaved, parse=self.cache.parse)
        library = resolve(loaded)
        # As `hitab validate`: the world check once the library resolved cleanly.
        found = library.diagnostics + (check_library(library) if library.ok else [])
        diagnostics: dict[Path, list[Diagnostic]] = {}
        for diagnostic in sorted(found, key=Diagnostic.sort_key):
            diagnostics.setdefault(absolute(diagnostic.path), []).append(diagnostic)
        parsed = {absolute(shown): result for shown, result in loaded.parsed.items()}
        for file, result in parsed.items():
            if result.ast is not None:
                self.last_good[file] = result
        texts = {file: result.text for file, result in parsed.items()}
        return Snapshot(key, root, loaded, library, diagnostics, texts, parsed)

    def syntax_tree(self, path: Path, snapshot: Snapshot | None) -> ParseResult | None:
        """The file's parse in ``snapshot`` if it parsed, else its last good parse."""
        if snapshot is not None:
            result = snapshot.parsed.get(path)
            if result is not None and result.ast is not None:
                return result
        return self.last_good.get(path)


@contextmanager
def _collector_paused() -> Iterator[None]:
    """A check allocates much and frees little until it is done, as a load does
    (:func:`hitab_dsl.model.load_library` pauses the collector too); in a server that keeps
    every file's syntax tree, each full collection would also rescan all of them."""
    collecting = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if collecting:
            gc.enable()
