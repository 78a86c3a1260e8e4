"""The language server (``hitab lsp``): the validator's diagnostics, navigation, completion and
formatting for editors, over the Language Server Protocol.

:mod:`hitab_dsl.lsp.workspace` checks the library folder of an open file with the same loader,
resolver and world check as ``hitab validate`` and indexes the names its files declare and use;
:mod:`hitab_dsl.lsp.features` answers the editor's questions from that (hover, definition,
references, completion, outline, code actions); :mod:`hitab_dsl.lsp.server` speaks the
protocol (pygls). Only the CLI imports this stage, and only ``server`` needs pygls.
"""
