"""The live diagram of the HFA a session is training: Figure-3 style, current state lit.

:func:`live_dot` draws the HFA as the session runs it *now* — its learned trees (not those of
the file it was loaded from), the hand-written rules of the states not trained yet, substitutes
in place — with :func:`hitab_dsl.viz.render.hfa_dot`, and lights up the current state. The
learned conditions are drawn with their thresholds rounded to :data:`DIGITS` significant
digits, so a label reads ``bearing > 0.214`` rather than ``bearing > 0.21376832202076912``
(the saved file keeps full precision; only the picture is rounded). :class:`Figure` draws an
HFA of a library the same way, for the notebooks' Figure 3 diagrams.

:class:`LiveDiagram` caches the SVG by (learned trees, current state): Graphviz runs again only
when the HFA learned something or the state changed.
"""

from __future__ import annotations

import copy
import dataclasses
import html
import shutil
from typing import Any

import graphviz

from hitab_dsl.language import ast
from hitab_dsl.model import model as m
from hitab_dsl.viz.render import hfa_dot

DIGITS = 3
CURRENT_FILL = "#ffd54f"  # the current state's fill (the world's mark is the same amber)


def rounded(node: ast.TreeNode, digits: int = DIGITS) -> ast.TreeNode:
    """A copy of a learned tree whose split thresholds read with ``digits`` significant
    digits (for pictures only: the copy does not predict what the tree predicts)."""
    if isinstance(node, ast.Leaf):
        return node
    value = float(f"{node.threshold.value:.{digits}g}")
    text = f"{value:.{digits}g}"
    return ast.Split(node.feature, ast.NumberValue(text, value), rounded(node.left, digits),
                     rounded(node.right, digits), node.span)


def live_hfa(session: Any, digits: int | None = DIGITS) -> m.HfaDef:
    """The session's HFA as it runs now (its new trees over those of the file), the learned
    trees rounded to ``digits`` for drawing (None: as they are)."""
    running = session.running_hfa
    roots = {state: tree.root for state, tree in running.learned.items()}
    roots.update(session.learned_trees())
    learned = {state: m.LearnedTree({}, rounded(root, digits) if digits else root)
               for state, root in roots.items()}
    return dataclasses.replace(running, learned=learned)


def _library_with(library: m.Library, hfa: m.HfaDef) -> m.Library:
    """A shallow copy of ``library`` in which ``hfa`` replaces its namesake."""
    view = copy.copy(library)
    if hfa.scope is None:
        view.hfas = {**library.hfas, hfa.name: hfa}
    else:
        controller = copy.copy(library.controllers[hfa.scope])
        controller.hfas = {**controller.hfas, hfa.name: hfa}
        view.controllers = {**library.controllers, hfa.scope: controller}
    return view


def live_dot(session: Any, state: str | None = None,
             digits: int | None = DIGITS) -> graphviz.Digraph:
    """The diagram of ``session``'s HFA now, ``state`` (default: the current one) lit."""
    hfa = live_hfa(session, digits)
    dot = hfa_dot(_library_with(session.library, hfa), hfa.qualified)
    lit = session.state if state is None else state
    # Node ids of a diagram that is not expanded are the state names (identifiers); declaring
    # the node again adds these attributes to it.
    dot.node(graphviz.nohtml(lit), style="filled,bold", fillcolor=CURRENT_FILL, penwidth="3")
    return dot


def rounded_library_hfa(library: m.Library, name: str, digits: int = DIGITS) -> m.Library:
    """``library`` with HFA ``name``'s learned trees rounded for drawing (a view; the
    library itself is unchanged)."""
    hfa = library.hfa(name)
    learned = {state: m.LearnedTree(tree.provenance, rounded(tree.root, digits), tree.span)
               for state, tree in hfa.learned.items()}
    return _library_with(library, dataclasses.replace(hfa, learned=learned))


class Figure:
    """A Figure-3-style diagram of a library's HFA for a notebook cell: learned thresholds
    rounded to ``digits`` (``expand`` nests sub-HFAs). Shows as SVG; ``save(path)`` renders it
    to a file (:func:`hitab_dsl.viz.render.render_to`)."""

    def __init__(self, library: m.Library, name: str, digits: int = DIGITS,
                 expand: bool = False) -> None:
        self.name = library.hfa(name).qualified  # fails here, with close matches
        self.dot = hfa_dot(rounded_library_hfa(library, self.name, digits), self.name,
                           expand=expand)

    def _repr_svg_(self) -> str | None:
        if shutil.which("dot") is None:
            return None
        return self.dot.pipe(format="svg", encoding="utf-8")

    def save(self, path: Any) -> Any:
        from hitab_dsl.viz.render import render_to

        return render_to(self.dot, path)

    def __repr__(self) -> str:
        return f"<Figure {self.name}>"


class LiveDiagram:
    """SVG of :func:`live_dot`, redrawn only when the learned trees or the state change."""

    def __init__(self, session: Any, digits: int | None = DIGITS, cache_size: int = 32):
        self.session = session
        self.digits = digits
        self.cache_size = cache_size
        self._cache: dict[tuple[Any, str], str] = {}
        self.renders = 0  # how many times Graphviz ran (for tests and curiosity)

    def _trees_key(self) -> tuple[Any, ...]:
        # The fitted trees themselves (compared by identity): a refit makes new ones, and the
        # cache holding them keeps an old tree's identity from being reused.
        trees = getattr(self.session.estimator, "trees_", {}) if self.session.fitted else {}
        return tuple(trees.items())

    def html(self) -> str:
        """The diagram as an HTML fragment (the SVG, or the DOT text when Graphviz is
        missing)."""
        key = (self._trees_key(), self.session.state)
        cached = self._cache.get(key)
        if cached is None:
            dot = live_dot(self.session, digits=self.digits)
            svg = dot.pipe(format="svg", encoding="utf-8") if shutil.which("dot") else None
            self.renders += 1
            if svg is not None:  # shrink to the panel's width, keeping the proportions
                svg = svg.replace("<svg ", "<svg style='max-width:100%;height:auto' ", 1)
            cached = svg if svg is not None else (
                "<pre>Graphviz `dot` not found; the diagram as DOT text:\n"
                + html.escape(dot.source) + "</pre>")
            if len(self._cache) >= self.cache_size:
                self._cache.clear()
            self._cache[key] = cached
        return cached


__all__ = ["CURRENT_FILL", "DIGITS", "Figure", "LiveDiagram", "live_dot", "live_hfa", "rounded",
           "rounded_library_hfa"]
