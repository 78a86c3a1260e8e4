"""`hitab compile LIBRARY -o bundle.json`: the resolved library as deterministic JSON."""

from __future__ import annotations

import click

from hitab_dsl.bundle.compile import bundle_json
from hitab_dsl.cli.common import InputPath, atomic_write, load_usable_library
from hitab_dsl.outputs import BUNDLE, check_output


@click.command("compile")
@click.argument("library", type=InputPath(exists=True))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, allow_dash=True),
              help="Where to write the bundle (`-` for standard output).")
def compile_library(library: str, output: str) -> int:
    """Compile a library into one JSON bundle (schema: hitab_dsl/schemas/bundle.schema.json)."""
    lib = load_usable_library(library, "not compiled")
    if isinstance(lib, int):
        return lib
    text = bundle_json(lib)
    if output == "-":
        click.echo(text, nl=False)
    else:
        # Never over a .hfa file, a trace or a library's file, unless it is an earlier bundle.
        atomic_write(check_output(output, BUNDLE, reading=lib.files), text)
        click.echo(f"wrote {output}", err=True)
    return 0
