"""The resolved model as plain networkx graphs with documented attributes.

``hfa_graph(library, name)`` -> ``nx.MultiDiGraph``, one node per state:

=============  =====================================================================
node attribute meaning
=============  =====================================================================
behavior       qualified name of the basic behavior or HFA the state runs (for ``direct``
               states the plain name the subordinates run)
kind           ``"basic"``, ``"hfa"`` or ``"direct"`` (a controller directing subordinates)
directs        for ``direct`` states: subordinate kind -> qualified behavior it runs
arguments      dict parameter -> bound text (``"Deposit"``, ``"X"``, ``"0.5"``)
binding        ``"Goto(Deposit)"``: the behavior call as it reads
start          True for the start state
flags          tuple of flags raised on entry (non-empty = a flag state)
once           True if the behavior runs exactly once
line, column   where the state is declared
=============  =====================================================================

Edges ``(from, to, key)``; ``key`` is ``"any:N"``, ``"rule:N"``, ``"learned"`` or ``"return"``:

=============  =====================================================================
edge attribute meaning
=============  =====================================================================
kind           ``"any"`` (any-state rule), ``"rule"``, ``"learned"`` or ``"return"``
               (a flag state going back to the start state)
priority       the order in which hand-written rules are tried (any rules first)
condition      the condition as .hfa text (rules), or a summary of the tree paths
label          the condition for people: as written (rules); for learned edges the summary
               with rounded thresholds, ``Done`` / ``not Done`` for booleans and ``Color = red``
               for categories (graphs.text.tree_summary)
stay           True for a learned edge from a state to itself (diagrams hide these by default)
probability    for learned edges: the largest leaf probability of this target
=============  =====================================================================

Graph attributes: ``name``, ``qualified``, ``start``, ``columns`` (feature keys in order),
``params`` and ``path``.

``uses_graph(library)`` -> ``nx.DiGraph`` of HFAs and behaviors; an edge ``A -> B`` means a
state of A runs B, with ``kind`` ``"runs"`` or ``"directs"`` and ``states`` (list of names).
A ``direct`` state over several subordinate kinds has an edge to each kind's behavior.

``layout_tree(library, name)`` -> ``nx.DiGraph``, a tree from each root to its agents; node
ids are paths such as ``"L2:0"``, ``"L1:0.3"``, ``"L0:0.3.4"``; attributes ``level``, ``kind``,
``runs`` and ``index`` (the unit's position among its superior's subordinates, or among
the roots).
"""

from __future__ import annotations

import networkx as nx

from hitab_dsl.language import ast
from hitab_dsl.model import model as m
from hitab_dsl.graphs.text import expr_text, tree_summary


def hfa_graph(library: m.Library, name: str) -> nx.MultiDiGraph:
    hfa = library.hfa(name)
    graph = nx.MultiDiGraph(name=hfa.name, qualified=hfa.qualified, start=hfa.start,
                            columns=[c.key for c in hfa.columns],
                            params=[p.signature() for p in hfa.params], path=hfa.path)
    for state in hfa.states.values():
        graph.add_node(state.name, behavior=state.behavior, kind=state.behavior_kind,
                       arguments={k: b.text() for k, b in state.arguments.items()},
                       binding=m.call_text(state.behavior.split(".")[-1], state.arguments),
                       directs=dict(state.directs),
                       start=state.name == hfa.start, flags=state.raises, once=state.once,
                       line=state.span.line, column=state.span.column)
    def describe(call: ast.Call) -> tuple[str, tuple[str, ...]] | None:
        column = m.column_of(hfa, call)
        return (column.kind, column.values) if column is not None else None

    for source in hfa.states:
        for index, rule in enumerate(hfa.any_rules):
            if rule.target in hfa.states:
                text = expr_text(rule.condition)
                graph.add_edge(source, rule.target, key=f"any:{index}", kind="any",
                               priority=index, condition=text, label=text, stay=False)
        priority = len(hfa.any_rules)
        for index, rule in enumerate(hfa.rules.get(source, [])):
            if rule.target in hfa.states:
                text = expr_text(rule.condition)
                graph.add_edge(source, rule.target, key=f"rule:{index}", kind="rule",
                               priority=priority + index, condition=text, label=text,
                               stay=False)
        tree = hfa.learned.get(source)
        if tree is not None:
            readable = tree_summary(tree.root, describe)
            for target, (condition, probability) in tree_summary(tree.root).items():
                if target in hfa.states:
                    graph.add_edge(source, target, key="learned", kind="learned",
                                   priority=priority, condition=condition,
                                   label=readable[target][0], stay=source == target,
                                   probability=probability)
        state = hfa.states[source]
        if state.is_flag_state and hfa.start is not None:
            text = "raise " + ", ".join(state.raises)
            graph.add_edge(source, hfa.start, key="return", kind="return", priority=-1,
                           condition=text, label=text, stay=False)
    return graph


def uses_graph(library: m.Library) -> nx.DiGraph:
    graph = nx.DiGraph()
    every = library.all_hfas()
    for behavior in library.behaviors.values():
        graph.add_node(behavior.name, type="behavior", scope=None)
    for hfa in every.values():
        graph.add_node(hfa.qualified, type="hfa", scope=hfa.scope)
    for hfa in every.values():
        for state in hfa.states.values():
            kind = "directs" if state.behavior_kind == "direct" else "runs"
            used = list(state.directs.values()) if kind == "directs" else [state.behavior]
            for behavior in used:
                if behavior not in graph:
                    continue
                if graph.has_edge(hfa.qualified, behavior):
                    graph.edges[hfa.qualified, behavior]["states"].append(state.name)
                else:
                    graph.add_edge(hfa.qualified, behavior, kind=kind, states=[state.name])
    return graph


def layout_tree(library: m.Library, name: str) -> nx.DiGraph:
    if name not in library.layouts:
        from hitab_dsl.diagnostics import did_you_mean
        hint = did_you_mean(name, library.layouts)
        raise KeyError(f"no layout `{name}`" + (f"; {hint}" if hint else ""))
    layout = library.layouts[name]
    graph = nx.DiGraph(name=layout.name, roots=layout.roots, agents=layout.agents,
                       controllers=layout.controllers)
    frontier: list[str] = []
    for level in layout.levels:
        if not frontier:
            frontier = [f"L{level.level}:{i}" for i in range(layout.roots)]
            for index, node in enumerate(frontier):
                graph.add_node(node, level=level.level, kind=level.kind, runs=level.runs,
                               index=index)
            parent_level = level
            continue
        children: list[str] = []
        for parent in frontier:
            for i in range(parent_level.group or 1):  # no group size is E305; draw one
                suffix = parent.split(":", 1)[1]
                node = f"L{level.level}:{suffix}.{i}"
                graph.add_node(node, level=level.level, kind=level.kind, runs=level.runs,
                               index=i)
                graph.add_edge(parent, node)
                children.append(node)
        frontier = children
        parent_level = level
    return graph


def flatten_check(graph: nx.DiGraph) -> bool:
    """True when a layout graph is a forest (every node has at most one superior)."""
    return nx.is_forest(graph.to_undirected()) and all(d <= 1 for _, d in graph.in_degree())


__all__ = ["hfa_graph", "uses_graph", "layout_tree", "flatten_check", "ast"]
