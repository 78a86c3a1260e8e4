"""Finding, reading and importing the files of a library.

A library is a directory of ``.hfa`` files. ``discover`` turns the paths a user gives into
libraries: a file is a library of itself plus what it imports; a directory holding ``.hfa``
files is one library; a directory holding none stands for every directory below it that does.
Hidden files and folders (a name starting with ``.``: editor backups, temporary files of an
interrupted write) are never part of a library.

Imports stay inside the library: an import is a relative path to a ``.hfa`` file, and in a
library folder it may not leave that folder, symlinks resolved (E409). Nothing outside is
opened, so no content of a foreign file is ever shown.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping

from hitab_dsl.diagnostics import Diagnostic, Span
from hitab_dsl.language import ast
from hitab_dsl.language.parser import ParseResult, parse_file

SUPPORTED_FORMAT = 1
"""The newest ``format N;`` this version of hitab_dsl reads."""


@dataclass
class LoadedFiles:
    root: Path | None
    parsed: dict[str, ParseResult] = field(default_factory=dict)  # display path -> result
    imports: dict[str, list[str]] = field(default_factory=dict)  # display path -> imported paths
    diagnostics: list[Diagnostic] = field(default_factory=list)

    def visible_from(self, path: str) -> list[str]:
        """The file itself and everything it imports, directly or not, in a stable order."""
        seen: dict[str, None] = {path: None}
        queue = [path]
        while queue:
            current = queue.pop(0)
            for imported in self.imports.get(current, []):
                if imported not in seen:
                    seen[imported] = None
                    queue.append(imported)
        return list(seen)


def display_path(path: Path) -> str:
    """Paths in diagnostics: relative to the working directory when below it."""
    real = _real(path)
    try:
        return os.path.relpath(real, Path.cwd()) if real.is_relative_to(Path.cwd()) \
            else str(real)
    except ValueError:
        return str(real)


def _real(path: Path) -> Path:
    """``path`` with symlinks resolved; a symlink loop is kept as written (absolute), and
    reading it then says what it is (E401), rather than ``resolve`` raising."""
    try:
        return path.resolve()
    except (OSError, RuntimeError):
        return Path(os.path.abspath(path))


def _hidden(path: Path, below: Path) -> bool:
    return any(part.startswith(".") for part in path.relative_to(below).parts)


def hfa_files(directory: Path) -> list[Path]:
    """The ``.hfa`` files of a library folder (not below it), hidden ones left out, sorted."""
    return sorted(p for p in directory.glob("*.hfa") if not p.name.startswith("."))


def discover(paths: list[str | Path]) -> list[tuple[Path | None, list[Path]]]:
    """Group the given paths into libraries: (library directory or None, its starting files)."""
    groups: list[tuple[Path | None, list[Path]]] = []
    for raw in paths:
        path = Path(raw)
        if path.is_dir():
            dirs = [path] if hfa_files(path) else sorted(
                {p.parent for p in path.rglob("*.hfa") if not _hidden(p, path)})
            for directory in dirs:
                groups.append((directory, hfa_files(directory)))
            if not dirs:
                groups.append((path, []))
        else:
            groups.append((None, [path]))
    return groups


Parse = Callable[..., ParseResult]
"""How a file is parsed: called as ``parse(path, text=None or the unsaved text)``, like
:func:`~hitab_dsl.language.parser.parse_file`."""


def load_files(root: Path | None, starts: list[Path],
               unsaved: Mapping[Path, str] | None = None,
               parse: Parse = parse_file) -> LoadedFiles:
    """Parse ``starts`` and everything they import. ``unsaved`` maps paths to texts parsed in
    place of the files (a file about to be written is checked this way, with no temporary
    file in the library). ``parse`` replaces :func:`parse_file`: the language server passes
    one that keeps the results of files that did not change."""
    loaded = LoadedFiles(root)
    if root is not None and not starts:
        loaded.diagnostics.append(Diagnostic(
            "E408", "no .hfa files in this directory", display_path(root),
            hint="a library is a directory of .hfa files"))
        return loaded
    texts = {_real(Path(p)): t for p, t in (unsaved or {}).items()}
    real_root = root.resolve() if root is not None else None
    if root is not None:
        _refuse_unsafe_files(root, loaded.diagnostics)
    queue = list(starts)
    while queue:
        path = queue.pop(0)
        if real_root is not None and not _inside(path, real_root):
            link = display_path(path.parent) + "/" + path.name  # the link, not where it goes
            loaded.diagnostics.append(Diagnostic(
                "E409", f"`{link}` is a symlink to a file outside the library folder "
                f"`{display_path(root)}`; it is not read", link,  # type: ignore[arg-type]
                hint="a library's files stay inside its folder: copy the file in instead"))
            continue
        shown = display_path(path)
        if shown in loaded.parsed:
            continue
        result = parse(path, text=texts.get(_real(path)))
        loaded.parsed[shown] = result
        loaded.diagnostics.extend(result.diagnostics)
        loaded.imports[shown] = []
        if result.ast is None:
            continue
        _check_format(result.ast, shown, loaded.diagnostics)
        for item in result.ast.items:
            if not isinstance(item, ast.Import):
                continue
            refusal = _refused_import(item.path, path, real_root, root)
            if refusal is not None:
                loaded.diagnostics.append(Diagnostic("E409", refusal[0], shown, item.path_span,
                                                     refusal[1]))
                continue
            target = (path.parent / item.path)
            if not target.is_file() and _real(target) not in texts:
                near = [p.name for p in hfa_files(path.parent)]
                hint = "imports are paths relative to the importing file"
                if near:
                    hint += "; files here: " + ", ".join(near)
                exists = os.path.lexists(target)
                loaded.diagnostics.append(Diagnostic(
                    "E403", f"imported file `{item.path}` "
                    + ("is not a regular file" if exists else "not found"), shown,
                    item.path_span, hint))
                continue
            loaded.imports[shown].append(display_path(target))
            queue.append(target)
    return loaded


def _inside(path: Path, real_root: Path) -> bool:
    try:
        return path.resolve().is_relative_to(real_root)
    except (OSError, RuntimeError):  # a symlink loop: reported when the file is read
        return True


def _refused_import(written: str, importer: Path, real_root: Path | None,
                    root: Path | None) -> tuple[str, str] | None:
    """Why an import is not followed (message, hint), or None. Decided from the path alone,
    before anything is opened."""
    if Path(written).is_absolute() or written.startswith("~"):
        return (f"import `{written}` is an absolute path; imports are relative to the "
                "importing file", "write the path relative to this file")
    if not written.endswith(".hfa"):
        return (f"import `{written}` does not name a .hfa file; only .hfa files are imported",
                "imports name other .hfa files of the library")
    if real_root is not None and not _inside(importer.parent / written, real_root):
        return (f"import `{written}` leaves the library folder `{display_path(root)}`"  # type: ignore[arg-type]
                " (symlinks resolved); it is not read",
                "imports stay inside the library folder: copy the file into it")
    return None


def _check_format(file_ast: ast.FileAst, path: str, out: list[Diagnostic]) -> None:
    for item in file_ast.items:
        if isinstance(item, ast.FormatDecl) and item.version > SUPPORTED_FORMAT:
            out.append(Diagnostic(
                "E405", f"file is written in .hfa format {item.version}; this hitab_dsl reads "
                f"format {SUPPORTED_FORMAT}", path, item.span,
                "upgrade hitab_dsl to read it"))
        elif isinstance(item, ast.FormatDecl) and item.version < 1:
            out.append(Diagnostic("E405", f"unknown .hfa format {item.version}", path, item.span,
                                  f"write `format {SUPPORTED_FORMAT};`"))


UNSAFE_SUFFIXES = (".pkl", ".pickle", ".joblib", ".skops", ".dill", ".cloudpickle")


def _refuse_unsafe_files(root: Path, out: list[Diagnostic]) -> None:
    """Serialized Python objects in a library folder are refused, not silently skipped: a
    library is data only, and loading one never unpickles anything."""
    for path in sorted(root.iterdir()):
        if path.is_file() and path.suffix.lower() in UNSAFE_SUFFIXES:
            out.append(Diagnostic(
                "E402", f"unsafe format: `{path.name}` holds serialized Python objects; "
                "libraries are data only", display_path(path), Span(0, 0, 0, 0),
                "remove it; trained HFAs are saved as .hfa text"))
