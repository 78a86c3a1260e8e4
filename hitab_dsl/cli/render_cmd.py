"""`hitab render FILE|LIBRARY [--hfa NAME | --layout NAME] [--expand] -o out.svg`: diagrams.

Without ``--hfa`` or ``--layout`` the library's uses-graph is drawn. The suffix of ``-o`` picks the
format (.svg, .png, .pdf or .dot). When the Graphviz ``dot`` program is missing the DOT text is
written next to the requested file (``out.dot``) with an install hint; the exit code stays 0
(the diagram is there, as DOT), and the message says so.
"""

from __future__ import annotations

from pathlib import Path

import click

from hitab_dsl.cli.common import InputPath, atomic_write, load_usable_library
from hitab_dsl.outputs import OutputKind, check_output
from hitab_dsl.viz.render import (FORMATS, MAX_NODES, DiagramTooLarge, hfa_dot, layout_dot,
                                  library_dot, render_to)


@click.command("render")
@click.argument("library", metavar="FILE|LIBRARY", type=InputPath(exists=True))
@click.option("--hfa", "hfa_name", metavar="NAME",
              help="Draw this HFA as a state machine (`Goto`, `ForageL1.ControlForage`).")
@click.option("--layout", "layout_name", metavar="NAME", help="Draw this hierarchy layout.")
@click.option("--expand", is_flag=True,
              help="With --hfa: draw states that run other HFAs as nested clusters.")
@click.option("--stay", is_flag=True,
              help="With --hfa: also draw the learned edges from a state to itself (hidden by "
              "default: every learned state has one).")
@click.option("--summary", is_flag=True,
              help="With --layout: one node per level with its count (any size).")
@click.option("--max-nodes", type=click.IntRange(min=1), default=MAX_NODES, show_default=True,
              help="Refuse to draw a diagram built from more units or states than this.")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="Where to write the diagram: " + ", ".join(FORMATS) + ".")
def render(library: str, hfa_name: str | None, layout_name: str | None, expand: bool,
           stay: bool, summary: bool, max_nodes: int, output: str) -> int:
    """Draw an HFA, a hierarchy layout, or (with neither option) the library's uses-graph."""
    if hfa_name is not None and layout_name is not None:
        raise click.UsageError("give --hfa or --layout, not both")
    if (expand or stay) and hfa_name is None:
        raise click.UsageError(f"--{'expand' if expand else 'stay'} only applies with --hfa")
    if summary and layout_name is None:
        raise click.UsageError("--summary only applies with --layout")
    suffix = Path(output).suffix.lower()
    if suffix not in FORMATS:
        click.echo(f"error: cannot render to `{output}`: the output must end in "
                   + ", ".join(FORMATS), err=True)
        return 2
    lib = load_usable_library(library, "not rendered")
    if isinstance(lib, int):
        return lib
    try:
        if hfa_name is not None:
            dot = hfa_dot(lib, hfa_name, expand=expand, stay=stay, max_nodes=max_nodes)
        elif layout_name is not None:
            dot = layout_dot(lib, layout_name, max_nodes=max_nodes, summary=summary)
        else:
            dot = library_dot(lib, max_nodes=max_nodes)
    except KeyError as error:
        click.echo(f"error: {error.args[0] if error.args else error}", err=True)
        return 2
    except DiagramTooLarge as error:
        click.echo(f"error: {error}", err=True)
        click.echo(f"  hint: {error.hint}", err=True)
        return 1
    kind = OutputKind.by_signature("diagram", FORMATS)

    def write(path: Path, data: bytes) -> None:
        # Never over a .hfa file, a trace or a library's file, unless it is a diagram.
        atomic_write(check_output(path, kind, reading=lib.files), data)

    rendered = render_to(dot, output, write=write)
    click.echo(rendered.message, err=True)
    return 0
