"""hitab_dsl: train hierarchical agent and swarm behaviors from demonstration (HiTAB).

The public API, one name per stage of the pipeline::

    import hitab_dsl as hd

    lib = hd.load_library("library/forage")     # parse, resolve, check: never raises for
    lib.ok, lib.diagnostics                      # a mistake in the library
    g = hd.hfa_graph(lib, "Goto")                # networkx MultiDiGraph of states
    hd.show(lib, "ReturnWithBox", expand=True)   # a diagram (SVG in Jupyter)
    text = hd.bundle_json(lib)                   # the deterministic compiled bundle
    sim = hd.Simulation(lib, config, layout="Groups10x5", runs=10)  # run it (docs/engine.md)
"""

from __future__ import annotations

from hitab_dsl.bundle.compile import bundle, bundle_json
from hitab_dsl.diagnostics import Diagnostic, HitabError, Severity
from hitab_dsl.graphs.build import hfa_graph, layout_tree, uses_graph
from hitab_dsl.language.fmt import format_text
from hitab_dsl.language.parser import parse_file, parse_text
from hitab_dsl.model import load_libraries, load_library
from hitab_dsl.model.model import Library

__version__ = "0.1.0"


def __getattr__(name: str) -> object:
    # Drawing is a leaf: importing the package must not load Graphviz until a diagram is asked for.
    if name == "show":
        from hitab_dsl.viz.render import show

        return show
    if name == "Simulation":  # the engines load numba: only when asked for
        from hitab_dsl.engine.simulation import Simulation

        return Simulation
    raise AttributeError(f"module 'hitab_dsl' has no attribute {name!r}")

__all__ = [
    "Diagnostic", "HitabError", "Library", "Severity", "bundle", "bundle_json", "format_text",
    "hfa_graph", "layout_tree", "load_libraries", "load_library", "parse_file", "parse_text",
    "Simulation", "show", "uses_graph",
]
