"""`hitab validate PATH...`: every diagnostic of every library, gcc-style or as JSON."""

from __future__ import annotations

import json

import click

from hitab_dsl.cli.common import InputPath, print_diagnostics
from hitab_dsl.model import load_libraries
from hitab_dsl.worlds.registry import check_library


@click.command()
@click.argument("paths", nargs=-1, required=True, type=InputPath(exists=True))
@click.option("--format", "output", type=click.Choice(["text", "json"]), default="text",
              show_default=True, help="Text for people, JSON for tools.")
@click.option("--strict", is_flag=True, help="Treat warnings as errors.")
def validate(paths: tuple[str, ...], output: str, strict: bool) -> int:
    """Check .hfa files or library directories and report every problem at once, including
    primitives the library's world does not implement."""
    libraries = load_libraries(list(paths))
    diagnostics = []
    for library in libraries:
        # A library is also checked against the world it names (once it resolved cleanly).
        found = library.diagnostics + (check_library(library) if library.ok else [])
        diagnostics.extend(sorted(found, key=lambda d: d.sort_key()))
    if output == "json":
        click.echo(json.dumps({
            "libraries": [sorted(lib.files) for lib in libraries],
            "diagnostics": [d.to_json() for d in diagnostics],
            "errors": sum(d.is_error for d in diagnostics),
            "warnings": sum(not d.is_error for d in diagnostics),
        }, indent=2, sort_keys=True))
    else:
        print_diagnostics(diagnostics, {p: t for lib in libraries for p, t in lib.files.items()})
        errors = sum(d.is_error for d in diagnostics)
        warnings = len(diagnostics) - errors
        files = sum(len(lib.files) for lib in libraries)
        click.echo(f"{files} file{'s' if files != 1 else ''} checked: {errors} error"
                   f"{'s' if errors != 1 else ''}, {warnings} warning{'s' if warnings != 1 else ''}",
                   err=True)
    failed = any(d.is_error for d in diagnostics) or (strict and bool(diagnostics))
    return 1 if failed else 0
