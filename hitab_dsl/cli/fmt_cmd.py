"""`hitab fmt [--check] [--diff] PATH...`: rewrite .hfa files in the canonical style.

``--check`` and ``--diff`` change nothing: they report (and ``--diff`` prints) what formatting
would change. Exit codes: 0 done (or nothing to change), 1 a file with errors, a file that
could not be written, or (with ``--check``) a file that would change; 2 usage.
"""

from __future__ import annotations

import difflib
from pathlib import Path

import click

from hitab_dsl.atomic import WriteError
from hitab_dsl.cli.common import InputPath, atomic_write, print_diagnostics
from hitab_dsl.language.parser import MAX_FILE_BYTES
from hitab_dsl.language.fmt import format_ast
from hitab_dsl.language.parser import parse_file
from hitab_dsl.model.loader import display_path
from hitab_dsl.reading import read_capped


@click.command()
@click.argument("paths", nargs=-1, required=True, type=InputPath(exists=True))
@click.option("--check", is_flag=True, help="Change nothing; exit 1 if a file would change.")
@click.option("--diff", "show_diff", is_flag=True,
              help="Change nothing; print what would change as a unified diff.")
def fmt(paths: tuple[str, ...], check: bool, show_diff: bool) -> int:
    """Format .hfa files (directories: every .hfa file below them, hidden ones left out).
    Comments are kept. With --check or --diff nothing is written."""
    files: list[Path] = []
    for raw in paths:
        path = Path(raw)
        files.extend(hfa_files_below(path) if path.is_dir() else [path])
    dry_run = check or show_diff
    changed = failed = 0
    for path in files:
        shown = display_path(path)
        result = parse_file(path)
        if not result.ok or result.ast is None:
            print_diagnostics(result.diagnostics, {shown: result.text, str(path): result.text})
            failed += 1
            continue
        formatted = format_ast(result.ast)
        original = read_capped(path, MAX_FILE_BYTES).decode("utf-8")  # parsed: it reads
        if formatted == original:
            continue
        changed += 1
        if show_diff:
            click.echo("".join(difflib.unified_diff(
                original.splitlines(keepends=True), formatted.splitlines(keepends=True),
                f"{shown} (original)", f"{shown} (formatted)")), nl=False)
        if dry_run:
            click.echo(f"would reformat {shown}", err=True)
            continue
        try:
            atomic_write(path, formatted)
        except WriteError as error:  # read-only, say: report it and go on with the others
            click.echo(f"error: {error}", err=True)
            failed += 1
            continue
        click.echo(f"reformatted {shown}", err=True)
    verb = "would be reformatted" if dry_run else "reformatted"
    click.echo(f"{len(files)} file{'s' if len(files) != 1 else ''} checked, {changed} {verb}"
               + (f", {failed} with errors (left untouched)" if failed else ""), err=True)
    return 1 if failed or (check and changed) else 0


def hfa_files_below(folder: Path) -> list[Path]:
    """Every .hfa file below ``folder``, none of them hidden or in a hidden folder, sorted."""
    return sorted(p for p in folder.rglob("*.hfa")
                  if not any(part.startswith(".") for part in p.relative_to(folder).parts))
