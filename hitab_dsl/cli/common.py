"""What the subcommands share: printing diagnostics, loading one library (or finding the one a
config or trace sits in), atomic writes."""

from __future__ import annotations

import errno
import os
from pathlib import Path
from typing import Iterable, Mapping

import click

from hitab_dsl.atomic import atomic_write
from hitab_dsl.diagnostics import Diagnostic, format_text
from hitab_dsl.model.model import Library


class InputPath(click.Path):
    """``click.Path`` that names a symlink loop as such (click's own message would say the
    path "does not exist")."""

    def convert(self, value, param, ctx):  # type: ignore[no-untyped-def]
        if isinstance(value, str) and os.path.islink(value):
            try:
                os.stat(value)
            except OSError as error:
                if error.errno == errno.ELOOP:
                    self.fail(f"{value!r} is a symlink loop (too many levels of symbolic links)",
                              param, ctx)
        return super().convert(value, param, ctx)


def print_diagnostics(diagnostics: Iterable[Diagnostic], texts: Mapping[str, str]) -> None:
    lines: dict[str, list[str] | None] = {}  # split once per file, not once per diagnostic
    out = []
    for diagnostic in diagnostics:
        if diagnostic.path not in lines:
            text = texts.get(diagnostic.path)
            lines[diagnostic.path] = text.split("\n") if text else None
        out.append(format_text(diagnostic, lines[diagnostic.path]))
    if out:
        click.echo("\n".join(out), err=True)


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


def load_usable_library(path: str, refusal: str, *, show_warnings: bool = True) -> Library | int:
    """The library at ``path`` for a command that needs it free of errors, or the exit code to
    return: 2 when the path holds several libraries, 1 (diagnostics printed, and ``refusal``
    saying what was not done) when it has errors."""
    library = load_one_library(path)
    if library is None:
        return 2
    if show_warnings or not library.ok:
        print_diagnostics(library.diagnostics, library.files)
    if not library.ok:
        click.echo(f"{refusal}: {len(library.errors)} error(s) in the library; fix them first "
                   "(hitab validate)", err=True)
        return 1
    return library


def library_around(path: str, levels: int = 3) -> str | None:
    """The library folder a config or a trace sits in: the nearest of its folder and the
    ``levels - 1`` folders above that holds .hfa files (``library/forage`` for
    ``library/forage/worlds/exp1.toml`` and ``library/forage/traces/goto.jsonl``)."""
    from hitab_dsl.model.loader import display_path, hfa_files

    folder = Path(path).resolve().parent
    for _ in range(levels):
        if hfa_files(folder):
            return display_path(folder)
        if folder.parent == folder:
            break
        folder = folder.parent
    return None
