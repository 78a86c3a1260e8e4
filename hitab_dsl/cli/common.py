"""What the subcommands share: printing diagnostics, writing files atomically."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Iterable, Mapping

import click

from hitab_dsl.diagnostics import Diagnostic, format_text
from hitab_dsl.model.model import Library


def print_diagnostics(diagnostics: Iterable[Diagnostic], texts: Mapping[str, str]) -> None:
    for diagnostic in diagnostics:
        text = texts.get(diagnostic.path)
        lines = text.split("\n") if text else None
        click.echo(format_text(diagnostic, lines), err=True)


def atomic_write(path: str | Path, data: bytes | str) -> None:
    """Write via a temporary file in the same folder and os.replace: a crash loses nothing."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    payload = data.encode("utf-8") if isinstance(data, str) else data
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    try:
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


def load_one_library(path: str) -> "Library | None":
    """The library at ``path``, or None (with a message) if it holds several."""
    from hitab_dsl.model import load_libraries

    libraries = load_libraries([path])
    if len(libraries) != 1:
        folders = sorted({Path(next(iter(lib.files))).parent.as_posix() for lib in libraries
                          if lib.files})
        click.echo(f"error: {path} holds {len(libraries)} libraries ({', '.join(folders)}); "
                   "name one of them", err=True)
        return None
    return libraries[0]
