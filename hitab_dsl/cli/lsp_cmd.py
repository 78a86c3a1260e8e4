"""`hitab lsp`: the language server, speaking LSP over stdio (for editors; docs/editors.md)."""

from __future__ import annotations

import click


@click.command()
@click.option("--stdio", is_flag=True, help="Speak over stdin/stdout (the default and only "
              "transport; accepted because editors pass it).")
def lsp(stdio: bool) -> int:
    """Run the .hfa language server: diagnostics as you type (the same as `hitab validate`),
    hover, go to definition, references, completion, outline, formatting, quick fixes."""
    try:
        from hitab_dsl.lsp.server import main
    except ImportError as error:  # pygls or lsprotocol missing
        raise click.ClickException(
            f"the language server needs pygls and lsprotocol ({error}); install them with "
            "`pip install 'hitab_dsl[lsp]'`") from None
    main()
    return 0
