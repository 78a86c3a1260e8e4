"""``%%hfa`` cells: .hfa text written in a notebook, checked, drawn and bound to a name.

``%load_ext hitab_dsl`` registers the cell magic (:func:`hitab_dsl.load_ipython_extension`
imports this module then, and only then). A cell::

    %%hfa [--library DIR] [--save FILE] [--name NAME] [--show NAME] [--expand]
    behavior Forward;
    hfa Cruise { start state Go: Forward; }

is checked as ``hitab validate`` checks a file (every diagnostic, the world check included),
its diagnostics printed in the same caret-and-hint format but placed on the cell's own lines
(``cell:LINE:COL``, the ``%%hfa`` line being line 1, as the notebook numbers them). Then:

- without errors, the library is bound to ``NAME`` (default ``hfa_library``) in the notebook,
  the cell is saved to ``FILE`` if asked, and the diagram of the last HFA or layout the cell
  defines is shown (``--show`` picks another one, ``--expand`` nests sub-HFAs);
- with errors, nothing is bound or saved, and the last line says so.

Where the cell sits decides what its imports see. Alone, it is a file of the working directory
(``import "../library/forage/world.hfa";`` works from ``notebooks/``). With ``--library DIR``
it is one more file of that library folder, read in place of no file (or of ``FILE``, which
must then be in ``DIR``): ``import "world.hfa";`` then names the folder's file, and the bound
library is the whole folder with the cell in it.

``--save`` writes atomically and only where a command may write (:func:`check_output`): never
over a ``.hfa`` file someone wrote or any other file of the library folder, only over a file an
earlier ``%%hfa --save`` wrote (its last line is :data:`SAVED_MARKER`, so line numbers stay
those of the cell). A bad option, a missing folder or a refused file is one ``UsageError``
line, never a traceback.
"""

from __future__ import annotations

import itertools
import keyword
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from IPython.core import magic_arguments
from IPython.core.error import UsageError
from IPython.core.magic import Magics, cell_magic, magics_class
from IPython.display import display

from hitab_dsl.atomic import WriteError, atomic_write
from hitab_dsl.diagnostics import NOWHERE, Diagnostic, Related, Span, format_text
from hitab_dsl.language.parser import MAX_FILE_BYTES
from hitab_dsl.model.loader import display_path, hfa_files, load_files
from hitab_dsl.model.model import Library
from hitab_dsl.model.resolve import resolve
from hitab_dsl.outputs import OutputKind, check_output
from hitab_dsl.reading import UnreadableInput, read_text
from hitab_dsl.viz.render import MAX_NODES, HfaDiagram, LayoutDiagram, diagram_size
from hitab_dsl.worlds.registry import check_library

DEFAULT_NAME = "hfa_library"
CELL = "cell"
"""How diagnostics name the cell: ``cell:3:25: error[E202]: ...``."""
UNSAVED_NAME = "<cell>.hfa"
"""The cell's file name when it is not saved: no real file can be mistaken for it."""
MAX_LOOKED_AT = 500
"""Files below a ``--library`` folder without .hfa files of its own looked at for libraries."""
SAVED_MARKER = "// Saved from a %%hfa notebook cell; running the cell again replaces this file."
"""The last line of a file ``--save`` wrote: what lets a later run replace it."""


def _saved_by_a_cell(path: Path) -> bool:
    if path.suffix != ".hfa":
        return False
    try:
        return read_text(path, MAX_FILE_BYTES).rstrip().endswith(SAVED_MARKER)
    except (OSError, UnreadableInput):
        return False


SAVED_CELL = OutputKind("file saved from a %%hfa cell", _saved_by_a_cell)


@dataclass
class CellCheck:
    """What checking a cell gave: the library (None when the cell has errors), every diagnostic
    with the cell's own placed on the cell's lines, and the text of each source they point to."""

    library: Library | None
    diagnostics: list[Diagnostic]
    sources: dict[str, str] = field(default_factory=dict)
    cell_path: str = ""

    @property
    def errors(self) -> int:
        return sum(d.is_error for d in self.diagnostics)

    @property
    def warnings(self) -> int:
        return len(self.diagnostics) - self.errors

    def report(self) -> str:
        """The diagnostics as ``hitab validate`` prints them (carets and hints)."""
        split = {path: text.split("\n") for path, text in self.sources.items()}
        return "\n".join(format_text(d, split.get(d.path)) for d in self.diagnostics)

    def defined(self) -> list[tuple[str, str]]:
        """(kind, name) of the HFAs and layouts the cell defines, in the order written."""
        if self.library is None:
            return []
        found = [(h.span, "hfa", h.qualified) for h in self.library.all_hfas().values()
                 if h.path == self.cell_path]
        found += [(lay.span, "layout", lay.name) for lay in self.library.layouts.values()
                  if lay.path == self.cell_path]
        return [(kind, name) for _, kind, name in sorted(found)]


def _on_cell_lines(span: Span) -> Span:
    # The body's line 1 is the cell's line 2: the %%hfa line comes first.
    if span.line == 0:
        return NOWHERE
    return Span(span.line + 1, span.column, span.end_line + 1, span.end_column)


def _placed(diagnostic: Diagnostic, is_cell: Callable[[str], bool]) -> Diagnostic:
    related = tuple(Related(CELL, _on_cell_lines(r.span), r.message) if is_cell(r.path)
                    else r for r in diagnostic.related)
    if not is_cell(diagnostic.path):
        return Diagnostic(diagnostic.code, diagnostic.message, diagnostic.path, diagnostic.span,
                          diagnostic.hint, related)
    return Diagnostic(diagnostic.code, diagnostic.message, CELL,
                      _on_cell_lines(diagnostic.span), diagnostic.hint, related)


def _same_file(path: Path) -> Callable[[str], bool]:
    # The parser names a file as it was given, the resolver by its display path: compare
    # where they lead.
    real = path.resolve()
    return lambda shown: bool(shown) and Path(shown).resolve() == real


def check_cell(text: str, *, library: Path | None = None, path: Path | None = None,
               first_line: str = "%%hfa") -> CellCheck:
    """Check ``text`` as the file ``path`` (default: :data:`UNSAVED_NAME` in ``library``, or in
    the working directory), read from memory, together with every file of the folder
    ``library`` when given. ``first_line`` is the ``%%hfa`` line, shown above the cell's first
    line when a diagnostic points there."""
    folder = library if library is not None else Path.cwd()
    cell_file = path if path is not None else folder / UNSAVED_NAME
    unsaved = {cell_file: text}
    if library is None:
        loaded = load_files(None, [cell_file], unsaved)
    else:
        loaded = load_files(library, sorted({*hfa_files(library), cell_file}), unsaved)
    checked = resolve(loaded)
    # As `hitab validate`: the world check once the library resolved cleanly.
    found = checked.diagnostics + (check_library(checked) if checked.ok else [])
    shown = display_path(cell_file)
    placed = [_placed(d, _same_file(cell_file)) for d in found]
    placed.sort(key=lambda d: (d.path != CELL, d.sort_key()))
    sources = {p: t for p, t in checked.files.items() if p != shown}
    sources[CELL] = first_line + "\n" + checked.files.get(shown, text)
    ok = not any(d.is_error for d in placed)
    return CellCheck(checked if ok else None, placed, sources, shown)


def saved_text(text: str) -> str:
    """What ``--save`` writes: the cell's text, then :data:`SAVED_MARKER` as its last line."""
    body = text if text.endswith("\n") or not text else text + "\n"
    if body.rstrip().endswith(SAVED_MARKER):
        return body
    return body + SAVED_MARKER + "\n"


def _unquoted(value: str) -> str:
    # IPython splits a magic's line as Windows' shell would: quotes stay on the value.
    if len(value) >= 2 and value[0] == value[-1] and value[0] in "'\"":
        return value[1:-1]
    return value


def _library_folder(given: str) -> Path:
    folder = Path(given).expanduser()
    if not folder.exists():
        raise UsageError(f"--library {given}: no such folder")
    if not folder.is_dir():
        raise UsageError(f"--library {given}: not a folder; give the library's folder "
                         "(a cell is checked as one more file of it)")
    if not hfa_files(folder):
        # A folder of library folders (`library/`) is a mistake worth naming; a glance at a few
        # hundred files below is enough to tell, and never walks a whole home folder.
        below = itertools.islice(folder.rglob("*.hfa"), MAX_LOOKED_AT)
        inner = sorted({p.parent.name for p in below
                        if not any(part.startswith(".") for part in p.relative_to(folder).parts)})
        if inner:
            raise UsageError(f"--library {given}: holds no .hfa file of its own but library "
                             f"folders ({', '.join(inner)}); name one of them")
    return folder


def _save_target(given: str, folder: Path | None) -> Path:
    target = Path(given).expanduser()
    if target.suffix != ".hfa":
        raise UsageError(f"--save {given}: a library file's name ends in .hfa")
    if target.name.startswith("."):
        raise UsageError(f"--save {given}: a hidden file is not part of a library; "
                         "give a name that does not start with '.'")
    if not target.parent.is_dir():
        raise UsageError(f"--save {given}: no folder {target.parent}")
    if folder is not None and target.parent.resolve() != folder.resolve():
        raise UsageError(f"--save {given}: with --library {folder} the cell is a file of that "
                         f"folder; save it there (--save {folder / target.name})")
    reading = hfa_files(folder) if folder is not None else []
    try:
        check_output(target, SAVED_CELL, reading)
    except WriteError as error:
        raise UsageError(f"--save {given}: {error}") from None
    return target


def _diagram(check: CellCheck, show: str | None, expand: bool) -> Any:
    """The diagram to display (or a line saying why there is none)."""
    library = check.library
    assert library is not None
    if show is not None:
        if show in library.layouts:
            kind, name = "layout", show
        else:
            try:
                kind, name = "hfa", library.hfa(show).qualified
            except KeyError as error:
                raise UsageError(f"--show {show}: {error.args[0]}") from None
    else:
        defined = check.defined()
        if not defined:
            return "nothing to draw: the cell defines no HFA or layout"
        kind, name = defined[-1]
    if kind == "layout":
        return LayoutDiagram(library, name)
    size = diagram_size(library, hfa=name, expand=expand)
    if size > MAX_NODES:
        return (f"HFA {name} has {size:,} states to draw, more than {MAX_NODES:,}; not drawn "
                "(leave out --expand)")
    return HfaDiagram(library, name, expand=expand)


def _plural(count: int, word: str) -> str:
    return f"{count} {word}{'' if count == 1 else 's'}"


@magics_class
class HfaMagics(Magics):
    """The ``%%hfa`` cell magic."""

    @magic_arguments.magic_arguments()
    @magic_arguments.argument(
        "--library", metavar="DIR",
        help="check the cell as one more file of this library folder (its imports are the "
             "folder's files); the bound library is the folder with the cell in it")
    @magic_arguments.argument(
        "--save", metavar="FILE",
        help="write the cell to FILE (.hfa; in DIR with --library) when it has no errors; "
             "never over a file that an earlier --save did not write")
    @magic_arguments.argument(
        "--name", default=DEFAULT_NAME,
        help=f"the notebook variable the library is bound to (default {DEFAULT_NAME})")
    @magic_arguments.argument(
        "--show", metavar="NAME",
        help="draw this HFA or layout instead of the last one the cell defines")
    @magic_arguments.argument("--expand", action="store_true",
                              help="draw sub-HFAs nested inside their states")
    @cell_magic
    def hfa(self, line: str, cell: str) -> None:
        """Check the cell's .hfa text, show its diagnostics on the cell's lines, draw the last
        HFA or layout it defines, and bind the library to a name (see
        :mod:`hitab_dsl.notebook.magic`)."""
        args = magic_arguments.parse_argstring(self.hfa, line)
        if not args.name.isidentifier() or keyword.iskeyword(args.name):
            raise UsageError(f"--name {args.name}: not a Python name")
        folder = _library_folder(_unquoted(args.library)) if args.library is not None else None
        target = _save_target(_unquoted(args.save), folder) if args.save is not None else None
        check = check_cell(cell, library=folder, path=target,
                           first_line=f"%%hfa {line}".rstrip())
        if check.diagnostics:
            print(check.report())
        counts = f"{_plural(check.errors, 'error')}, {_plural(check.warnings, 'warning')}"
        namespace = self.shell.user_ns if self.shell is not None else {}
        if check.library is None:
            kept = (f"; `{args.name}` keeps its earlier value" if args.name in namespace
                    else f"; `{args.name}` is not bound")
            print(f"{counts}: nothing bound{kept}" + ("; not saved" if target else ""))
            return
        library = check.library
        diagram = _diagram(check, args.show, args.expand)  # a bad --show: nothing done yet
        if target is not None:
            try:
                written = atomic_write(target, saved_text(cell))
            except WriteError as error:
                raise UsageError(f"--save {args.save}: {error}") from None
        namespace[args.name] = library
        print(f"{counts}; `{args.name}` is the library ({_plural(len(library.files), 'file')}, "
              f"{_plural(len(library.all_hfas()), 'HFA')}, "
              f"{_plural(len(library.layouts), 'layout')})"
              + (f"; saved to {written}" if target is not None else ""))
        if isinstance(diagram, str):
            print(diagram)
        else:
            display(diagram)


def load_ipython_extension(ipython: Any) -> None:
    """Register ``%%hfa`` (``%load_ext hitab_dsl`` calls this)."""
    ipython.register_magics(HfaMagics)


__all__ = ["CellCheck", "DEFAULT_NAME", "HfaMagics", "SAVED_CELL", "SAVED_MARKER",
           "check_cell", "load_ipython_extension", "saved_text"]
