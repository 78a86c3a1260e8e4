"""The language server (``hitab lsp``): the validator's diagnostics, navigation, completion and
formatting for editors, over the Language Server Protocol (docs/editors.md).

:mod:`hitab_dsl.lsp.workspace` checks the library folder of an open file with the same loader,
resolver and world check as ``hitab validate``, keeping the parses of unchanged files;
:mod:`hitab_dsl.lsp.index` reads the names each file declares and uses off its syntax tree;
:mod:`hitab_dsl.lsp.features` answers the editor's questions from those (hover, definition,
references, completion, outline, formatting, quick fixes); :mod:`hitab_dsl.lsp.server` speaks
the protocol (pygls); :mod:`hitab_dsl.lsp.jupyter` tells jupyter-lsp how to start it. Only the
CLI imports this stage (and jupyter-lsp the spec, through its entry point); pygls is needed by
``server`` alone, lsprotocol's types by ``features`` too.
"""
