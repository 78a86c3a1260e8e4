"""Graphviz diagrams of a library: HFAs as state machines, hierarchy layouts, the uses-graph.

Diagrams are drawn from the graphs of :mod:`hitab_dsl.graphs.build` and returned as
:class:`graphviz.Digraph` objects, so they can be rendered, saved as DOT text or shown in Jupyter.
The look follows Figure 3 of the paper:

- one node per state: its name and, below it, its binding (``Goto(Deposit)``; a controller's
  ``direct`` states read ``⇒ Goto(Deposit)``);
- the start state has a bold border and an entry arrow from a small point;
- flag states are double octagons that list the flags they raise; the dotted edge from a flag
  state back to the start state is the automaton resetting after it raised its flags;
- hand-written rules are solid edges labelled with their condition; ``any`` rules are drawn once,
  dashed, from a small ``any`` node; learned trees are blue edges labelled with where the tree
  most likely chooses that state, as the paper's figures read: thresholds rounded to three
  digits (the file keeps every digit), booleans as ``Done`` / ``not Done``, categories as
  ``Color = red``; ``(p≤0.75)`` follows when even the likeliest leaf is not certain;
- a learned "stay in this state" edge is left out unless ``stay=True`` (every learned state
  has one: the examples that kept the demonstrator in it), and the legend says how many;
- a legend under the diagram explains the kinds of edges it shows;
- with ``expand=True`` a state that runs (or directs its subordinates to run) another HFA is a
  cluster holding that HFA's states, recursively down to :data:`MAX_DEPTH` levels.

Every label is plain text: backslashes are doubled and labels are marked as non-HTML, so
conditions such as ``dist < 1`` or ``a <= b`` never turn into HTML labels. The same input gives
the same DOT text.

Rendering to SVG, PNG or PDF needs the Graphviz ``dot`` program. Without it, :func:`render_to`
writes the DOT text instead and says how to install Graphviz; :func:`hfa_svg` and
:func:`library_svg` return None (Jupyter then falls back to the text ``repr``).
"""

from __future__ import annotations

import re
import shutil
import textwrap
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import graphviz

from hitab_dsl.atomic import atomic_write
import networkx as nx

from hitab_dsl.graphs.build import hfa_graph, layout_tree, uses_graph
from hitab_dsl.graphs.text import expr_text
from hitab_dsl.model import model as m

__all__ = [
    "FORMATS", "INSTALL_HINT", "MAX_DEPTH", "LAYOUT_WIDTH", "HfaDiagram", "LayoutDiagram",
    "Rendered",
    "hfa_dot", "layout_dot", "library_dot", "render_to", "hfa_svg", "library_svg", "show",
]

FORMATS = {".svg": "svg", ".png": "png", ".pdf": "pdf", ".dot": "dot"}
"""Output suffixes :func:`render_to` understands, and the Graphviz format of each."""

INSTALL_HINT = ("install Graphviz to render diagrams: `apt-get install graphviz` on Debian/Ubuntu, "
                "`brew install graphviz` on macOS (https://graphviz.org/download/)")

MAX_DEPTH = 4
"""How many levels of nested HFAs ``expand=True`` draws inside each other."""

LAYOUT_WIDTH = 5
"""How many children of a unit a layout diagram shows before ``… N more``."""

MAX_NODES = 20_000
"""The largest graph a diagram is built from unless ``max_nodes`` says otherwise: a layout's
units, an HFA's states (the expanded ones inside included), the library's definitions. Past
it a drawing is unreadable, and building it would take memory and minutes: it is refused
first (:class:`DiagramTooLarge`)."""

LAYOUT_ROUNDS = 5
"""At most this many layouts of one HFA diagram while labels are found on top of others."""

LABEL_WIDTH = 44
"""Edge labels longer than this many characters are wrapped at spaces."""

FONT = "Helvetica"
_RETURN_COLOR = "gray40"
_ANY_COLOR = "gray30"
_LEARNED_COLOR = "#1f5fa8"


class DiagramTooLarge(ValueError):
    """A diagram refused before its graph is built: ``size`` nodes, more than ``limit``."""

    def __init__(self, what: str, size: int, limit: int, hint: str):
        super().__init__(f"{what} has {size:,} nodes to draw, more than the limit of "
                         f"{limit:,}; not drawn")
        self.size, self.limit, self.hint = size, limit, hint


def diagram_size(library: m.Library, *, hfa: str | None = None, layout: str | None = None,
                 expand: bool = False, limit: int = MAX_NODES) -> int:
    """The nodes the diagram would be built from, counted without building it (a count past
    ``limit`` stops early): a layout's units, an HFA's states with, when ``expand``, those of
    the HFAs they run (to :data:`MAX_DEPTH`), or the library's definitions."""
    if layout is not None:
        return sum(library.layouts[layout].units_per_level().values()) \
            if layout in library.layouts else 0
    if hfa is None:
        return len(library.all_hfas()) + len(library.behaviors)
    hfas = library.all_hfas()

    def count(qualified: str, depth: int, budget: int) -> int:
        definition = hfas.get(qualified)
        if definition is None:
            return 1
        total = 0
        for state in definition.states.values():
            total += 1
            runs = next(iter(state.directs.values()), state.behavior) \
                if state.behavior_kind == "direct" else state.behavior
            if expand and depth < MAX_DEPTH and state.behavior_kind in ("hfa", "direct") \
                    and runs in hfas:
                total += count(runs, depth + 1, budget - total)
            if total > budget:
                break
        return total

    try:
        qualified = library.hfa(hfa).qualified
    except KeyError:
        return 0
    return count(qualified, 0, limit)


def _refuse_if_large(size: int, limit: int, what: str, hint: str) -> None:
    if size > limit:
        raise DiagramTooLarge(what, size, limit, hint)


# ---- labels and identifiers -----------------------------------------------------------------


def _escape(text: str) -> str:
    """One line of label text as a DOT escString: backslashes doubled, no raw newlines."""
    return text.replace("\\", "\\\\").replace("\r", " ").replace("\n", " ")


def _label(*lines: str) -> str:
    """A plain-text, centred, multi-line label. The python graphviz package then quotes it and
    escapes its double quotes; ``nohtml`` stops ``<...>`` from being read as an HTML label."""
    return graphviz.nohtml("\\n".join(_escape(line) for line in lines if line))


def _wrap(text: str, width: int = LABEL_WIDTH) -> list[str]:
    """Split a long label into lines before `` or ``/`` and ``, then at spaces if a part is
    still too long; joining the lines with single spaces gives the text back."""
    if len(text) <= width:
        return [text]
    lines: list[str] = []
    for part in re.split(r" (?=(?:or|and) )", text):
        if lines and len(lines[-1]) + 1 + len(part) <= width:
            lines[-1] += " " + part
        elif len(part) <= width:
            lines.append(part)
        else:
            lines.extend(textwrap.wrap(part, width, break_long_words=False,
                                       break_on_hyphens=False) or [part])
    return lines


_UNSAFE = re.compile(r"[^A-Za-z0-9_.#/]")


def _id(text: str) -> str:
    """A node id that is safe in edge statements (``:`` would start a port, ``<...>`` HTML)."""
    return graphviz.nohtml(_UNSAFE.sub("_", text))


def _probability(value: float) -> str:
    return f"{value:.3g}"


def _state_of(node_id: str) -> str:
    """The state a node id of an expanded diagram stands for: ``A/B/#start`` -> ``B``."""
    parts = [p for p in str(node_id).split("/") if p and not p.startswith("#")]
    return parts[-1] if parts else str(node_id)


def _plain(qualified: str) -> str:
    return qualified.split(".")[-1]


# ---- HFAs as state machines -----------------------------------------------------------------


def _runs(data: dict) -> str:
    """The HFA a state node runs; a ``direct`` state over several subordinate kinds is drawn
    with the first kind's behavior."""
    if data["kind"] == "direct" and data["directs"]:
        return next(iter(data["directs"].values()))
    return data["behavior"]


def hfa_dot(library: m.Library, name: str, expand: bool = False,
            stay: bool = False, max_nodes: int = MAX_NODES) -> graphviz.Digraph:
    """The HFA ``name`` (qualified or a unique plain name) drawn as a state machine.

    Raises KeyError (with close matches) for an unknown name. With ``expand`` a state that runs
    another HFA is drawn as a cluster containing that HFA, recursively to :data:`MAX_DEPTH`;
    with ``stay`` the learned edges from a state to itself are drawn too.
    """
    hfa = library.hfa(name)
    _refuse_if_large(diagram_size(library, hfa=name, expand=expand, limit=max_nodes), max_nodes,
                     f"hfa {hfa.qualified}" + (" expanded" if expand else ""),
                     "draw it without --expand, or raise --max-nodes" if expand else
                     "raise --max-nodes to draw it anyway")
    title = f"hfa {hfa.qualified}"
    if hfa.params:
        title += "(" + ", ".join(p.signature() for p in hfa.params) + ")"
    if hfa.scope is not None and hfa.scope in library.controllers:
        controller = library.controllers[hfa.scope]
        title += f"  (controller {controller.name} over {' | '.join(controller.subordinates)})"
    # The diagram is laid out, and any edge label that still lands on another text is drawn
    # as a numbered reference, "[1]", its condition listed in the legend; a few more layouts
    # settle what each change moved (one layout is 0.05-0.3 s of `dot`; most diagrams need
    # one). Without `dot` nothing is laid out and every label is drawn in full.
    referenced: set[int] = set()
    silent: set[int] = set()  # referenced, and drawn without the mark (listed by their ends)
    rounds = LAYOUT_ROUNDS if shutil.which("dot") is not None else 1
    for _ in range(rounds):
        dot = graphviz.Digraph(name=_id(hfa.qualified), comment=_escape(title))
        dot.attr("graph", label=_label(title), labelloc="t", rankdir="LR", fontname=FONT,
                 compound="true" if expand else None, nodesep="0.4", ranksep="0.6")
        dot.attr("node", fontname=FONT, fontsize="12")
        dot.attr("edge", fontname=FONT, fontsize="10")
        if expand:  # room for the labels of edges between clusters
            dot.attr("graph", nodesep="0.6", ranksep="1.1", forcelabels="true")
        drawer = _HfaDrawer(library, expand, stay, referenced, silent)
        drawer.draw(dot, hfa.qualified, prefix="", depth=0)
        drawer.legend(dot)
        if rounds == 1:
            break
        svg = _svg(dot)
        clashing = clashing_labels(svg) if svg else set()
        if not clashing or clashing <= silent:
            break
        if clashing <= referenced:  # even "[n]" lands on something: no mark on the edge
            silent |= clashing
        referenced |= clashing
    return dot


def _text_boxes(svg: str) -> list[tuple[str, float, float, float, float]]:
    """(group id, x0, y0, x1, y1) of every text of a Graphviz SVG, with a margin of 1.5
    points; widths estimated from the font size (0.6 of it per character: Helvetica's wider
    letters, so that "touching" counts as overlapping)."""
    import html

    out = []
    for group in re.finditer(r'<g id="([^"]*)" class="(?:node|edge|cluster)">(.*?)</g>', svg,
                             re.S):
        for text in re.finditer(r'<text text-anchor="(\w+)" x="([-\d.]+)" y="([-\d.]+)"[^>]*'
                                r'font-size="([\d.]+)"[^>]*>(.*?)</text>', group.group(2)):
            anchor, x, y, size = (text.group(1), float(text.group(2)), float(text.group(3)),
                                  float(text.group(4)))
            width = 0.6 * size * len(html.unescape(text.group(5)))
            x0 = x - width / 2 if anchor == "middle" else x - width if anchor == "end" else x
            out.append((group.group(1), x0 - 1.5, y - 0.8 * size - 1.5, x0 + width + 1.5,
                        y + 0.2 * size + 1.5))
    return out


def _edge_points(svg: str) -> dict[str, list[tuple[float, float]]]:
    """{edge group id: points along its line and its arrowhead}: the cubic Béziers of each
    edge's path sampled (Graphviz writes ``M x,y C x1,y1 x2,y2 x3,y3 ...``) and the corners
    and middle of its arrowhead's polygon."""
    out: dict[str, list[tuple[float, float]]] = {}
    for group in re.finditer(r'<g id="(edge\d+)" class="edge">(.*?)</g>', svg, re.S):
        points: list[tuple[float, float]] = []
        for path in re.finditer(r'<path[^>]* d="([^"]*)"', group.group(2)):
            numbers = [float(v) for v in re.findall(r"-?\d+(?:\.\d+)?", path.group(1))]
            xy = list(zip(numbers[0::2], numbers[1::2]))
            for start in range(0, len(xy) - 3, 3):
                (x0, y0), (x1, y1), (x2, y2), (x3, y3) = xy[start:start + 4]
                for step in range(25):
                    t = step / 24
                    a, b, c, d = (1 - t) ** 3, 3 * t * (1 - t) ** 2, 3 * t * t * (1 - t), t ** 3
                    points.append((a * x0 + b * x1 + c * x2 + d * x3,
                                   a * y0 + b * y1 + c * y2 + d * y3))
        for polygon in re.finditer(r'<polygon[^>]* points="([^"]*)"', group.group(2)):
            corners = [tuple(float(v) for v in pair.split(","))
                       for pair in polygon.group(1).split()]
            for (ax, ay), (bx, by) in zip(corners, corners[1:] + corners[:1]):
                points += [(ax + (bx - ax) * k / 4, ay + (by - ay) * k / 4) for k in range(4)]
            if corners:
                points.append((sum(x for x, _ in corners) / len(corners),
                               sum(y for _, y in corners) / len(corners)))
        out[group.group(1)] = points
    return out


def clashing_labels(svg: str) -> set[int]:
    """The edges (1-based, in the order of the DOT text) whose label overlaps another text, or
    has another edge's line or arrowhead drawn across it."""
    boxes = _text_boxes(svg)
    out: set[int] = set()
    for i, (a, ax0, ay0, ax1, ay1) in enumerate(boxes):
        for b, bx0, by0, bx1, by1 in boxes[i + 1:]:
            if a == b or not (ax0 < bx1 and bx0 < ax1 and ay0 < by1 and by0 < ay1):
                continue
            for group in (a, b):
                if group.startswith("edge"):
                    out.add(int(group[4:]))
    lines = _edge_points(svg)
    for group, x0, y0, x1, y1 in boxes:
        if not group.startswith("edge"):
            continue
        # Inside the text itself (the margin left out): an edge may pass close by.
        inner = (x0 + 1.5, y0 + 1.5, x1 - 1.5, y1 - 1.5)
        if any(inner[0] < x < inner[2] and inner[1] < y < inner[3]
               for other, points in lines.items() if other != group for x, y in points):
            out.add(int(group[4:]))
    return out


class _HfaDrawer:
    """Draws one HFA's states into a graph or cluster; nested HFAs get path-prefixed ids."""

    def __init__(self, library: m.Library, expand: bool, stay: bool = False,
                 referenced: set[int] | None = None, silent: set[int] | None = None) -> None:
        self.library = library
        self.expand = expand
        self.stay = stay
        self.referenced = referenced or set()  # edges (1-based) drawn as "[n]"
        self.silent = silent or set()  # ... or with no mark at all (the legend names the ends)
        self.references: list[str] = []  # the conditions behind them, in order
        self.referenced_ends: dict[frozenset[str], int] = {}  # {tail, head} -> its reference
        self.unmarked: list[str] = []  # conditions of edges drawn with no label at all
        self.edges = 0
        self.hfas = library.all_hfas()
        self.seen: set[str] = set()  # kinds of edges drawn, for the legend
        self.hidden_stays = 0
        self.uncertain = False  # a learned edge shown with p < 1

    def draw(self, dot: graphviz.Digraph, qualified: str, prefix: str, depth: int) -> str:
        """Draw the states of ``qualified``; returns the id of its entry point."""
        graph = hfa_graph(self.library, qualified)
        hfa = self.hfas[graph.graph["qualified"]]
        anchors: dict[str, str] = {}  # state -> node id that edges attach to
        clusters: dict[str, str] = {}  # state -> cluster name, for expanded states
        for state, data in graph.nodes(data=True):
            node_id = _id(prefix + state)
            if self._expandable(data, depth):
                cluster = _id("cluster_" + prefix + state)
                with dot.subgraph(name=cluster) as sub:
                    sub.attr("graph", label=_label(*self._state_lines(state, data)),
                             style=self._cluster_style(data), penwidth="2.5" if data["start"]
                             else "1", color="black", labeljust="l")
                    anchors[state] = self.draw(sub, _runs(data), prefix + state + "/",
                                               depth + 1)
                clusters[state] = cluster
            else:
                dot.node(node_id, _label(*self._state_lines(state, data)),
                         **self._state_style(data))
                anchors[state] = node_id
        start = graph.graph["start"]
        entry = _id(prefix + "#start")
        dot.node(entry, "", shape="point", width="0.12")
        if start in anchors:
            self._edge(dot, entry, anchors[start], lhead=clusters.get(start), penwidth="1.5")
        self._any_rules(dot, hfa, prefix, anchors, clusters)
        for source, target, key, data in graph.edges(keys=True, data=True):
            kind = data["kind"]
            if kind == "any":
                continue  # drawn once, from the `any` node
            if data.get("stay") and not self.stay:
                self.hidden_stays += 1
                continue
            self.seen.add(kind)
            if kind == "learned" and data["probability"] < 1.0:
                self.uncertain = True
            # An edge that ends at a cluster's border: dot places a plain label where the edge
            # would have gone before clipping, on top of the cluster's own label; an external
            # label is placed after the layout, clear of the others.
            compound = source in clusters or target in clusters
            attributes = self._edge_style(kind, data, "xlabel" if compound else "label")
            if source == target:
                # A loop on an expanded state is drawn on its entry point, inside the cluster.
                self._edge(dot, anchors[source], anchors[target], **attributes)
                continue
            self._edge(dot, anchors[source], anchors[target], ltail=clusters.get(source),
                       lhead=clusters.get(target), **attributes)
        return entry

    def _expandable(self, data: dict, depth: int) -> bool:
        return (self.expand and depth < MAX_DEPTH and data["kind"] in ("hfa", "direct")
                and _runs(data) in self.hfas)

    @staticmethod
    def _binding(data: dict) -> str:
        binding = data["binding"]
        return f"⇒ {binding}" if data["kind"] == "direct" else binding

    def _state_lines(self, state: str, data: dict) -> list[str]:
        lines = [state, self._binding(data)]
        if data["flags"]:
            lines.append("raises " + ", ".join(data["flags"]))
        return lines

    @staticmethod
    def _state_style(data: dict) -> dict[str, str]:
        style = ["filled"]
        if data["start"]:
            style.append("bold")
        attributes = {
            "shape": "doubleoctagon" if data["flags"] else "ellipse",
            "style": ",".join(style),
            "fillcolor": "#eef3fb" if data["kind"] in ("hfa", "direct") else "white",
            "tooltip": f"line {data['line']}",
        }
        if data["start"]:
            attributes["penwidth"] = "2.5"
        return attributes

    @staticmethod
    def _cluster_style(data: dict) -> str:
        return "rounded,dashed" if data["kind"] == "direct" else "rounded"

    @staticmethod
    def _edge_style(kind: str, data: dict, key: str = "label") -> dict[str, str]:
        condition = data.get("label", data.get("condition", ""))
        if kind == "learned":
            text = condition
            if data["probability"] < 1.0:
                text += f" (p≤{_probability(data['probability'])})"
            return {key: _label(*_wrap(text)), "color": _LEARNED_COLOR,
                    "fontcolor": _LEARNED_COLOR}
        if kind == "return":
            return {key: _label(condition), "style": "dotted", "color": _RETURN_COLOR,
                    "fontcolor": _RETURN_COLOR, "arrowhead": "empty", "constraint": "false"}
        return {key: _label(*_wrap(condition))}

    def legend(self, dot: graphviz.Digraph) -> None:
        """A note under the diagram saying what its kinds of edges mean."""
        lines = []
        if "rule" in self.seen:
            lines.append("black: a hand-written rule, tried in order")
        if "any" in self.seen:
            lines.append("dashed, from any: a rule tried from every state first")
        if "learned" in self.seen:
            lines.append("blue: learned; where the state's tree most likely chooses it "
                         "(thresholds rounded)")
        if self.uncertain:
            lines.append("(p≤x): even there it is chosen with probability at most x")
        if "return" in self.seen:
            lines.append("dotted: a flag state raises its flags, back to the start state")
        lines.extend(f"[{n}] {text}" for n, text in enumerate(self.references, start=1))
        lines.extend(f"(unlabelled) {text}" for text in self.unmarked)
        if self.hidden_stays:
            lines.append(f"not drawn: {self.hidden_stays} learned stay-in-state edge"
                         f"{'s' if self.hidden_stays != 1 else ''} (render with --stay)")
        if not lines:
            return
        label = "".join(_escape(line) + "\\l" for line in lines)
        dot.node(_id("#legend"), graphviz.nohtml(label), shape="note", fontsize="9",
                 color="gray60", fontcolor="gray25", margin="0.12,0.06")

    def _any_rules(self, dot: graphviz.Digraph, hfa: m.HfaDef, prefix: str,
                   anchors: dict[str, str], clusters: dict[str, str]) -> None:
        rules = [r for r in hfa.any_rules if r.target in anchors]
        if not rules:
            return
        node = _id(prefix + "#any")
        dot.node(node, "any", shape="circle", style="dashed", fontsize="9", width="0.3",
                 margin="0.02", color=_ANY_COLOR, fontcolor=_ANY_COLOR,
                 tooltip="rules tried from every state, before its own rules")
        self.seen.add("any")
        for rule in rules:
            key = "xlabel" if rule.target in clusters else "label"
            self._edge(dot, node, anchors[rule.target], lhead=clusters.get(rule.target),
                       style="dashed", color=_ANY_COLOR,
                       **{key: _label(*_wrap(expr_text(rule.condition)))})

    def _edge(self, dot: graphviz.Digraph, tail: str, head: str, **attributes: str | None) -> None:
        self.edges += 1
        if self.edges in self.referenced:
            for key in ("label", "xlabel"):
                if not attributes.get(key):
                    continue
                ends = f"{_state_of(tail)} → {_state_of(head)}"
                text = f"{ends}: " + str(attributes[key]).replace("\\n", " ")
                pair = frozenset((tail, head))
                earlier = self.referenced_ends.get(pair)
                if self.edges in self.silent:
                    self.unmarked.append(text)
                    attributes[key] = None
                elif earlier is not None:  # the same two ends, side by side: one number
                    self.references[earlier] += "; " + text
                    attributes[key] = None
                else:
                    self.referenced_ends[pair] = len(self.references)
                    self.references.append(text)
                    attributes[key] = f"[{len(self.references)}]"
        dot.edge(tail, head, **attributes)


# ---- hierarchy layouts ----------------------------------------------------------------------


def layout_dot(library: m.Library, name: str, width: int = LAYOUT_WIDTH, *,
               max_nodes: int = MAX_NODES, summary: bool = False) -> graphviz.Digraph:
    """The hierarchy layout ``name``: one legend node per level (kind, count, what it runs) beside
    a compact tree of units. The first root is expanded along its first child at every level;
    up to ``width`` children of an expanded unit are shown, the rest collapse into ``… N more``.

    ``summary``: the legend nodes only, one per level with its count, built from the counts
    alone (any size). A layout of more than ``max_nodes`` units is otherwise refused with
    :class:`DiagramTooLarge` before its tree is built. Raises KeyError (with close matches)
    for an unknown layout.
    """
    if name not in library.layouts:
        layout_tree(library, name)  # the KeyError with close matches
    layout = library.layouts[name]
    counts = layout.units_per_level()
    if not summary:
        _refuse_if_large(sum(counts.values()), max_nodes, f"layout {name}",
                         "--summary draws one node per level with its count, or raise "
                         "--max-nodes to draw the tree anyway")
        tree = layout_tree(library, name)
    title = (f"layout {layout.name}: {sum(counts.values())} units "
             f"({layout.agents} agents, {layout.controllers} controllers)")
    dot = graphviz.Digraph(name=_id("layout_" + layout.name), comment=_escape(title))
    dot.attr("graph", label=_label(title), labelloc="t", rankdir="TB", fontname=FONT,
             nodesep="0.25", ranksep="0.5")
    dot.attr("node", fontname=FONT, fontsize="11")
    dot.attr("edge", arrowhead="none", color="gray40")

    ranks: dict[int, list[str]] = {level.level: [] for level in layout.levels}
    previous: str | None = None
    for level in layout.levels:
        legend = _id(f"#level{level.level}")
        runs = m.call_text(_plain(level.runs), level.arguments)
        lines = [f"Level {level.level}: {level.kind} ×{counts.get(level.level, 0)}",
                 f"runs {runs}"]
        if level.group:
            lines.append(f"each over {level.group}")
        dot.node(legend, _label(*lines), shape="box", style="rounded,filled",
                 fillcolor="#f4f4f4")
        ranks.setdefault(level.level, []).append(legend)
        if previous is not None:
            dot.edge(previous, legend, style="invis" if not summary else "solid")
        previous = legend
    if summary:
        return dot

    def unit_id(node: str) -> str:
        return _id("unit#" + node.replace(":", "#"))

    def unit_label(node: str, below: int = 0) -> str:
        data = tree.nodes[node]
        lines = [f"{data['kind']} #{node.split(':', 1)[1]}"]
        if below:
            lines.append(f"(+{below} below)")
        return _label(*lines)

    def add_unit(node: str, collapsed: bool) -> str:
        below = len(nx.descendants(tree, node)) if collapsed else 0
        node_id = unit_id(node)
        dot.node(node_id, unit_label(node, below), shape="box",
                 style="dashed" if collapsed and below else "solid")
        ranks.setdefault(tree.nodes[node]["level"], []).append(node_id)
        return node_id

    def more(parent: str, hidden: list[str]) -> str:
        data = tree.nodes[hidden[0]]
        below = sum(len(nx.descendants(tree, h)) for h in hidden)
        node_id = _id(f"more#{parent}".replace(":", "#"))
        lines = [f"… {len(hidden)} more {data['kind']}"]
        if below:
            lines.append(f"(+{below} below)")
        dot.node(node_id, _label(*lines), shape="plaintext")
        ranks.setdefault(data["level"], []).append(node_id)
        return node_id

    def expand(node: str) -> str:
        node_id = add_unit(node, collapsed=False)
        children = list(tree.successors(node))
        for index, child in enumerate(children[:width]):
            child_id = expand(child) if index == 0 else add_unit(child, collapsed=True)
            dot.edge(node_id, child_id)
        if len(children) > width:
            dot.edge(node_id, more(node, children[width:]), style="dashed")
        return node_id

    roots = [n for n in tree.nodes if tree.in_degree(n) == 0]
    if roots:
        expand(roots[0])
        if len(roots) > 1:
            more("roots", roots[1:])
    for level, members in sorted(ranks.items(), reverse=True):
        with dot.subgraph(name=f"rank_{level}") as same:
            same.attr("graph", rank="same")
            for member in members:
                same.node(member)
    return dot


# ---- the library's uses-graph ---------------------------------------------------------------


def library_dot(library: m.Library, max_nodes: int = MAX_NODES) -> graphviz.Digraph:
    """The uses-graph: which HFA runs or directs which HFA or behavior. Each controller's HFAs
    sit in a cluster; basic behaviors in another. ``direct`` edges are dashed."""
    _refuse_if_large(diagram_size(library), max_nodes, "the library's uses-graph",
                     "draw one HFA (--hfa) or raise --max-nodes")
    graph = uses_graph(library)
    title = "library" + (f" (world {library.world})" if library.world else "")
    dot = graphviz.Digraph(name="library", comment=_escape(title))
    dot.attr("graph", label=_label(title), labelloc="t", rankdir="TB", fontname=FONT,
             nodesep="0.3", ranksep="0.6")
    dot.attr("node", fontname=FONT, fontsize="11")
    dot.attr("edge", fontname=FONT, fontsize="9")
    hfas = library.all_hfas()

    def hfa_node(container: graphviz.Digraph, qualified: str) -> None:
        hfa = hfas[qualified]
        head = hfa.name
        if hfa.params:
            head += "(" + ", ".join(p.signature() for p in hfa.params) + ")"
        container.node(_id(qualified), _label(head, f"{len(hfa.states)} states"),
                       shape="box", style="rounded,filled", fillcolor="#eef3fb")

    scopes: dict[str | None, list[str]] = {}
    behaviors: list[str] = []
    for node, data in graph.nodes(data=True):
        if data["type"] == "hfa":
            scopes.setdefault(data["scope"], []).append(node)
        else:
            behaviors.append(node)
    for qualified in scopes.get(None, []):
        hfa_node(dot, qualified)
    for controller in library.controllers.values():
        members = scopes.get(controller.name, [])
        with dot.subgraph(name=_id("cluster_controller_" + controller.name)) as cluster:
            cluster.attr("graph", label=_label(f"controller {controller.name} over "
                                               + " | ".join(controller.subordinates)),
                         style="rounded", color="gray40", labeljust="l")
            for qualified in members:
                hfa_node(cluster, qualified)
            if not members:
                cluster.node(_id(f"#empty_{controller.name}"), "(no HFA)", shape="plaintext")
    if behaviors:
        with dot.subgraph(name="cluster_behaviors") as cluster:
            cluster.attr("graph", label=_label("basic behaviors"), style="rounded",
                         color="gray60", labeljust="l")
            for name in behaviors:
                behavior = library.behaviors[name]
                head = name
                if behavior.params:
                    head += "(" + ", ".join(p.signature() for p in behavior.params) + ")"
                notes = (["once"] if behavior.once else []) + (
                    ["raises " + ", ".join(behavior.raises)] if behavior.raises else [])
                cluster.node(_id(name), _label(head, ", ".join(notes)), shape="ellipse")
    for source, target, data in graph.edges(data=True):
        states = data["states"]
        shown = ", ".join(states[:3]) + (f", … (+{len(states) - 3})" if len(states) > 3 else "")
        if data["kind"] == "directs":
            dot.edge(_id(source), _id(target), label=_label("⇒ " + shown), style="dashed")
        else:
            dot.edge(_id(source), _id(target), label=_label(shown))
    return dot


# ---- output ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Rendered:
    """What :func:`render_to` wrote: ``path`` in ``format``. When the Graphviz ``dot`` program
    was missing, ``format`` is ``"dot"`` although ``requested`` was another one (``fallback``)."""

    path: Path
    format: str
    requested: str

    @property
    def fallback(self) -> bool:
        return self.format != self.requested

    @property
    def hint(self) -> str | None:
        """How to install Graphviz, when it was missing."""
        return INSTALL_HINT if self.fallback else None

    @property
    def message(self) -> str:
        if not self.fallback:
            return f"wrote {self.path}"
        wanted = self.path.with_suffix("." + self.requested)
        return (f"Graphviz `dot` not found: wrote the DOT text to {self.path} instead of "
                f"{wanted}; {INSTALL_HINT}, then run "
                f"`dot -T{self.requested} {self.path} -o {wanted}`")

    def __str__(self) -> str:
        return self.message


def render_to(dot: graphviz.Digraph, path: str | Path,
              write: Callable[[Path, bytes], None] | None = None) -> Rendered:
    """Render ``dot`` to ``path``; the suffix picks the format (see :data:`FORMATS`).

    Without the Graphviz ``dot`` program the DOT text goes to ``path`` with a ``.dot`` suffix and
    the result says how to install Graphviz. Writes are atomic; ``write(path, data)`` replaces the
    writer. Raises ValueError for an unknown suffix.
    """
    target = Path(path)
    suffix = target.suffix.lower()
    if suffix not in FORMATS:
        got = f"`{suffix}`" if suffix else "no suffix"
        raise ValueError(f"cannot render to `{target.name}`: the output must end in "
                         + ", ".join(FORMATS) + f" (got {got})")
    writer = write or atomic_write
    fmt = FORMATS[suffix]
    source = dot.source.encode("utf-8")
    if fmt != "dot" and shutil.which("dot") is not None:
        try:
            data = dot.pipe(format=fmt)
        except graphviz.ExecutableNotFound:
            pass
        else:
            writer(target, data)
            return Rendered(target, fmt, fmt)
    target = target if fmt == "dot" else target.with_suffix(".dot")
    writer(target, source)
    return Rendered(target, "dot", fmt)


def _svg(dot: graphviz.Digraph) -> str | None:
    if shutil.which("dot") is None:
        return None
    try:
        return dot.pipe(format="svg", encoding="utf-8")
    except graphviz.ExecutableNotFound:
        return None


def hfa_svg(library: m.Library, name: str, expand: bool = False) -> str | None:
    """SVG text of :func:`hfa_dot`, or None when the Graphviz ``dot`` program is missing."""
    return _svg(hfa_dot(library, name, expand=expand))


def library_svg(library: m.Library) -> str | None:
    """SVG text of :func:`library_dot`, or None when the Graphviz ``dot`` program is missing."""
    return _svg(library_dot(library))


# ---- Jupyter --------------------------------------------------------------------------------


class HfaDiagram:
    """An HFA diagram for notebooks: shows as SVG (``_repr_svg_``), or as its DOT text when
    Graphviz is missing. ``source`` is the DOT text; :meth:`save` renders it to a file."""

    def __init__(self, library: m.Library, name: str, expand: bool = False,
                 stay: bool = False) -> None:
        self.library = library
        self.name = name
        self.expand = expand
        self.stay = stay

    @property
    def dot(self) -> graphviz.Digraph:
        return hfa_dot(self.library, self.name, expand=self.expand, stay=self.stay)

    @property
    def source(self) -> str:
        return self.dot.source

    def save(self, path: str | Path) -> Rendered:
        return render_to(self.dot, path)

    def _repr_svg_(self) -> str | None:
        return _svg(self.dot)

    def __repr__(self) -> str:
        text = f"<HfaDiagram {self.name}{' expanded' if self.expand else ''}>"
        if shutil.which("dot") is None:
            text += f"\n{INSTALL_HINT}\n{self.source}"
        return text


class LayoutDiagram:
    """A hierarchy layout's diagram for notebooks, as :class:`HfaDiagram` is an HFA's. A layout
    of more than ``max_nodes`` units shows as its summary (one node per level with its count):
    a notebook cell should show something rather than refuse."""

    def __init__(self, library: m.Library, name: str, max_nodes: int = MAX_NODES) -> None:
        if name not in library.layouts:
            layout_tree(library, name)  # the KeyError with close matches, here and now
        self.library = library
        self.name = name
        self.max_nodes = max_nodes

    @property
    def summary(self) -> bool:
        """Whether the layout is too large to draw unit by unit."""
        return diagram_size(self.library, layout=self.name) > self.max_nodes

    @property
    def dot(self) -> graphviz.Digraph:
        return layout_dot(self.library, self.name, max_nodes=self.max_nodes,
                          summary=self.summary)

    @property
    def source(self) -> str:
        return self.dot.source

    def save(self, path: str | Path) -> Rendered:
        return render_to(self.dot, path)

    def _repr_svg_(self) -> str | None:
        return _svg(self.dot)

    def __repr__(self) -> str:
        text = f"<LayoutDiagram {self.name}{' (summary)' if self.summary else ''}>"
        if shutil.which("dot") is None:
            text += f"\n{INSTALL_HINT}\n{self.source}"
        return text


def show(library: m.Library, name: str, expand: bool = False, stay: bool = False) -> HfaDiagram:
    """The diagram of HFA ``name``, for the last line of a notebook cell."""
    library.hfa(name)  # fail here, with close matches, rather than when Jupyter draws it
    return HfaDiagram(library, name, expand=expand, stay=stay)
