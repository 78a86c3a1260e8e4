"""hitab_dsl: train hierarchical agent and swarm behaviors from demonstration (HiTAB).

The public API, one name per stage of the pipeline::

    import hitab_dsl as hd

    lib = hd.load_library("library/forage")     # parse, resolve, check: never raises for
    lib.ok, lib.diagnostics                      # a mistake in the library
    g = hd.hfa_graph(lib, "Goto")                # networkx MultiDiGraph of states
    hd.show(lib, "ReturnWithBox", expand=True)   # a diagram (SVG in Jupyter)
    text = hd.bundle_json(lib)                   # the deterministic compiled bundle
    sim = hd.Simulation(lib, config, layout="Groups10x5", runs=10)  # run it (docs/engine.md)

Each name is imported when it is first used (PEP 562), so ``import hitab_dsl`` and the
``hitab`` command start fast: validating a file never loads networkx, numpy or Graphviz.
"""

# This file runs before the `hitab` command guards Ctrl-C (hitab_dsl/cli/entry.py), so it
# imports nothing at load time (not `__future__`, `importlib` or `typing`: a Ctrl-C inside any
# of them would be a traceback). Type checkers treat a name TYPE_CHECKING as true.
TYPE_CHECKING = False

__version__ = "0.1.0"

#: Public name -> the module that defines it.
_EXPORTS = {
    "bundle": "hitab_dsl.bundle.compile",
    "bundle_json": "hitab_dsl.bundle.compile",
    "Diagnostic": "hitab_dsl.diagnostics",
    "HitabError": "hitab_dsl.diagnostics",
    "Severity": "hitab_dsl.diagnostics",
    "hfa_graph": "hitab_dsl.graphs.build",
    "layout_tree": "hitab_dsl.graphs.build",
    "uses_graph": "hitab_dsl.graphs.build",
    "format_text": "hitab_dsl.language.fmt",
    "parse_file": "hitab_dsl.language.parser",
    "parse_text": "hitab_dsl.language.parser",
    "load_libraries": "hitab_dsl.model",
    "load_library": "hitab_dsl.model",
    "Library": "hitab_dsl.model.model",
    # Drawing is a leaf: Graphviz is loaded only when a diagram is asked for.
    "show": "hitab_dsl.viz.render",
    # The engines load numba: only when asked for.
    "Simulation": "hitab_dsl.engine.simulation",
}

if TYPE_CHECKING:  # for type checkers and editors: the same names, imported eagerly
    from hitab_dsl.bundle.compile import bundle, bundle_json
    from hitab_dsl.diagnostics import Diagnostic, HitabError, Severity
    from hitab_dsl.graphs.build import hfa_graph, layout_tree, uses_graph
    from hitab_dsl.language.fmt import format_text
    from hitab_dsl.language.parser import parse_file, parse_text
    from hitab_dsl.model import load_libraries, load_library
    from hitab_dsl.model.model import Library
    from hitab_dsl.viz.render import show
    from hitab_dsl.engine.simulation import Simulation


def __getattr__(name: str) -> object:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'hitab_dsl' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # looked up once
    return value


def load_ipython_extension(ipython: object) -> None:
    """``%load_ext hitab_dsl`` in a notebook: registers the ``%%hfa`` cell magic (.hfa text
    in a cell, checked, drawn and bound to a name; :mod:`hitab_dsl.notebook.magic`). The
    notebook module, and IPython with it, is imported only here."""
    from hitab_dsl.notebook.magic import load_ipython_extension as register

    register(ipython)


def __dir__() -> "list[str]":
    return sorted([*globals(), *_EXPORTS])


__all__ = [
    "Diagnostic", "HitabError", "Library", "Severity", "bundle", "bundle_json", "format_text",
    "hfa_graph", "layout_tree", "load_libraries", "load_library", "parse_file", "parse_text",
    "Simulation", "show", "uses_graph",
]
