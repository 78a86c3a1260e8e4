"""The resolved semantic model: load a library, get its definitions and every diagnostic."""

from __future__ import annotations

import gc
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator, Mapping

from hitab_dsl.model.loader import discover, load_files
from hitab_dsl.model.model import Library
from hitab_dsl.model.resolve import resolve


def load_library(path: str | Path, *, unsaved: Mapping[Path, str] | None = None) -> Library:
    """Load one library: a directory of .hfa files, or a single file with what it imports.

    Never raises for a mistake in the library: look at ``library.diagnostics`` (or ``.ok``).
    A directory that holds no .hfa file of its own but several library folders is refused:
    use :func:`load_libraries` for it. ``unsaved`` maps paths to texts read in place of those
    files (or as files that do not exist yet): how a file is checked before it is written.
    """
    groups = discover([path])
    if len(groups) != 1:
        raise ValueError(f"{path} holds {len(groups)} libraries; use load_libraries()")
    root, starts = groups[0]
    with _collector_paused():
        return resolve(load_files(root, starts, unsaved))


def load_libraries(paths: list[str | Path]) -> list[Library]:
    """Every library among ``paths`` (see :func:`hitab_dsl.model.loader.discover`)."""
    with _collector_paused():
        return [resolve(load_files(root, starts)) for root, starts in discover(list(paths))]


@contextmanager
def _collector_paused() -> Iterator[None]:
    """Loading builds a large, acyclic structure and frees almost nothing until it is done: the
    cyclic garbage collector would only rescan the growing heap (a fifth of the time)."""
    collecting = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if collecting:
            gc.enable()


__all__ = ["Library", "load_library", "load_libraries"]
