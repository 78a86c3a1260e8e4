"""`hitab compile LIBRARY -o bundle.json`: the resolved library as deterministic JSON."""

from __future__ import annotations

import click

from hitab_dsl.bundle.compile import bundle_json
from hitab_dsl.cli.common import atomic_write, load_one_library, print_diagnostics


@click.command("compile")
@click.argument("library", type=click.Path(exists=True))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, allow_dash=True),
              help="Where to write the bundle (`-` for standard output).")
def compile_library(library: str, output: str) -> int:
    """Compile a library into one JSON bundle (schema: hitab_dsl/schemas/bundle.schema.json)."""
    lib = load_one_library(library)
    if lib is None:
        return 2
    print_diagnostics(lib.diagnostics, lib.files)
    if not lib.ok:
        click.echo(f"not compiled: {len(lib.errors)} error(s)", err=True)
        return 1
    text = bundle_json(lib)
    if output == "-":
        click.echo(text, nl=False)
    else:
        atomic_write(output, text)
        click.echo(f"wrote {output}", err=True)
    return 0
