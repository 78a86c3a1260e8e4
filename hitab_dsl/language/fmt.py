"""Typed AST -> canonical .hfa text: the formatter behind ``hitab fmt``.

The canonical style: 4-space indentation, one declaration, state, rule or provenance entry per
line, a blank line between declarations except in runs of one-line declarations of the same kind,
items in the order written (order matters for rules), expressions with the fewest parentheses
that keep the tree, numbers exactly as written and empty blocks as ``{ }``.

Comments are put back by position. Each goes to the first place, in output order, that it
precedes in the source:

- on the line of an item, a block's opening line or its closing brace, when it starts on that
  item's last line (or inside the item) and before whatever comes next (``  // ...`` at the end
  of the line);
- otherwise on its own lines before the next item at any depth (top-level declaration, HFA
  item, rule, provenance entry, tree node, controller or layout item);
- otherwise, when nothing follows in its block, before that block's closing brace.

Source spans do not record where ``provenance {`` and ``} else {`` are, so comments around them
go to the next item (the first entry, the tree, the else branch). Because comments only ever move
forward to the next place that can hold them, their order is kept, and formatting is idempotent.

Contracts (checked by ``tests/test_fmt.py``): ``format_text(format_text(x)) == format_text(x)``;
``parse(format_text(x)).ast == parse(x).ast``; the comments of the output are those of the input,
verbatim and in order.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Sequence, Union

from hitab_dsl.diagnostics import HitabError, Span
from hitab_dsl.language import ast
from hitab_dsl.language.parser import parse_text

INDENT = "    "
"""One level of indentation in canonical text."""

__all__ = ["INDENT", "format_ast", "format_text"]


def format_text(text: str, path: str = "<text>") -> str:
    """Parse ``text`` and return its canonical form.

    Raises :class:`~hitab_dsl.diagnostics.HitabError` with the parser's diagnostics when the
    text does not parse cleanly (a formatter must never guess at broken code).
    """
    result = parse_text(text, path)
    if not result.ok or result.ast is None:
        raise HitabError(result.diagnostics)
    return format_ast(result.ast)


def format_ast(file_ast: ast.FileAst) -> str:
    """The canonical text of ``file_ast``, with its comments, ending in one newline."""
    printer = _Printer(file_ast.comments)
    printer.section([_item(item) for item in file_ast.items], 0, None, spaced=True)
    printer.own_lines(printer.take(lambda c: True), 0)
    if not printer.lines:
        return ""
    return "\n".join(printer.lines) + "\n"


# ---- the layout tree -----------------------------------------------------------------------
#
# The AST is first turned into lines and blocks that know their text and source span; the
# printer then walks them in output order, placing comments as it goes.


@dataclass
class _Line:
    """An item printed on one line: a declaration, state, rule, entry or leaf."""

    text: str
    span: Span
    kind: str


@dataclass
class _Block:
    """``header {`` sections separated by ``separators`` ``}``.

    A block without a span (``provenance``) has no comment places of its own; its comments go
    to its entries or to what follows it.
    """

    header: str
    span: Span | None
    kind: str
    sections: list[list["_Node"]]
    separators: list[str] = field(default_factory=list)
    spaced: bool = False  # blank lines between children (see _needs_blank)

    @property
    def empty(self) -> bool:
        return not any(self.sections)


_Node = Union[_Line, _Block]
_Position = tuple[int, int]


def _start(span: Span) -> _Position:
    return (span.line, span.column)


def _end(span: Span) -> _Position:
    return (span.end_line, span.end_column)


def _node_start(node: _Node) -> _Position | None:
    if node.span is not None:
        return _start(node.span)
    for section in node.sections:  # type: ignore[union-attr]
        for child in section:
            found = _node_start(child)
            if found is not None:
                return found
    return None


def _first_start(nodes: Sequence[_Node], default: _Position | None) -> _Position | None:
    """Where the first of ``nodes`` that has a place in the source starts."""
    for node in nodes:
        found = _node_start(node)
        if found is not None:
            return found
    return default


def _one_line(node: _Node) -> bool:
    return isinstance(node, _Line) or node.empty


def _needs_blank(previous: _Node, node: _Node) -> bool:
    """Blank lines separate declarations, except runs of one-liners of one kind."""
    return not (_one_line(previous) and _one_line(node) and previous.kind == node.kind)


class _Printer:
    def __init__(self, comments: Sequence[ast.Comment]) -> None:
        self.queue: deque[ast.Comment] = deque(sorted(comments, key=lambda c: _start(c.span)))
        self.lines: list[str] = []

    # ---- comments ------------------------------------------------------------------------

    def take(self, wanted: Callable[[ast.Comment], bool],
             same_line: bool = False) -> list[ast.Comment]:
        """Comments from the front of the queue while ``wanted``; on one line, stop after a
        ``//`` comment, since nothing can follow it on that line."""
        taken: list[ast.Comment] = []
        while self.queue and wanted(self.queue[0]):
            comment = self.queue.popleft()
            taken.append(comment)
            if same_line and comment.text.startswith("//"):
                break
        return taken

    def take_before(self, position: _Position | None) -> list[ast.Comment]:
        return self.take(lambda c: position is None or _start(c.span) < position)

    def take_on_line(self, line: int, limit: _Position | None) -> list[ast.Comment]:
        return self.take(
            lambda c: c.span.line <= line and (limit is None or _start(c.span) < limit),
            same_line=True,
        )

    def own_lines(self, comments: list[ast.Comment], depth: int) -> None:
        for comment in comments:
            self.lines.append(INDENT * depth + comment.text)

    @staticmethod
    def with_trailing(text: str, comments: list[ast.Comment]) -> str:
        if not comments:
            return text
        return text + "  " + " ".join(c.text for c in comments)

    # ---- layout --------------------------------------------------------------------------

    def section(self, nodes: list[_Node], depth: int, limit: _Position | None,
                spaced: bool) -> None:
        """Print ``nodes``; ``limit`` is where the text after the last one starts."""
        for index, node in enumerate(nodes):
            if index and spaced and _needs_blank(nodes[index - 1], node):
                self.lines.append("")
            self.node(node, depth, _first_start(nodes[index + 1:], limit))

    def node(self, node: _Node, depth: int, limit: _Position | None) -> None:
        indent = INDENT * depth
        if isinstance(node, _Line):
            self.own_lines(self.take_before(_start(node.span)), depth)
            trailing = self.take_on_line(node.span.end_line, limit)
            self.lines.append(self.with_trailing(indent + node.text, trailing))
            return
        span = node.span
        if span is None:  # a block without comment places: only its children have them
            self.lines.append(indent + node.header + " {")
            for i, section in enumerate(node.sections):
                self.section(section, depth + 1, limit, node.spaced)
                if i < len(node.separators):
                    self.lines.append(indent + node.separators[i])
            self.lines.append(indent + "}")
            if node.empty:
                self.lines[-2:] = [indent + node.header + " { }"]
            return
        self.own_lines(self.take_before(_start(span)), depth)
        first = _first_start([n for section in node.sections for n in section], _end(span))
        opening = self.take_on_line(span.line, first)
        opening_line = len(self.lines)
        self.lines.append(self.with_trailing(indent + node.header + " {", opening))
        for i, section in enumerate(node.sections):
            last = i == len(node.sections) - 1
            later = [n for s in node.sections[i + 1:] for n in s]
            section_limit = _first_start(later, _end(span))
            self.section(section, depth + 1, section_limit, node.spaced)
            if last:
                self.own_lines(self.take_before(_end(span)), depth + 1)
            else:
                self.lines.append(indent + node.separators[i])
        closing = self.take_on_line(span.end_line, limit)
        if node.empty and len(self.lines) == opening_line + 1 and not opening:
            self.lines[opening_line] = self.with_trailing(indent + node.header + " { }", closing)
        else:
            self.lines.append(self.with_trailing(indent + "}", closing))


# ---- AST -> layout -------------------------------------------------------------------------


def _item(item: ast.Item | ast.HfaItem | ast.ControllerItem | ast.LayoutItem) -> _Node:
    kind = type(item).__name__
    if isinstance(item, ast.HfaDecl):
        return _Block(f"hfa {item.name}{_params(item.params)}", item.span, kind,
                      [[_item(i) for i in item.items]], spaced=True)
    if isinstance(item, ast.ControllerDecl):
        over = " | ".join(str(n) for n in item.subordinates)
        return _Block(f"controller {item.name} over {over}", item.span, kind,
                      [[_item(i) for i in item.items]], spaced=True)
    if isinstance(item, ast.LayoutDecl):
        return _Block(f"layout {item.name}", item.span, kind, [[_item(i) for i in item.items]])
    if isinstance(item, ast.AnyBlock):
        return _Block("any", item.span, kind, [[_rule(r) for r in item.rules]])
    if isinstance(item, ast.RulesBlock):
        return _Block(f"from {item.state}", item.span, kind, [[_rule(r) for r in item.rules]])
    if isinstance(item, ast.LearnedBlock):
        provenance = _Block("provenance", None, "provenance",
                            [[_Line(_entry(e), e.span, "entry") for e in item.provenance]])
        return _Block(f"from {item.state} learned", item.span, kind,
                      [[provenance, _tree(item.tree)]])
    return _Line(_declaration(item), item.span, kind)


def _rule(rule: ast.Rule) -> _Line:
    return _Line(f"{_expr(rule.condition)} -> {rule.target};", rule.span, "rule")


def _tree(node: ast.TreeNode) -> _Node:
    if isinstance(node, ast.Leaf):
        return _Line(_leaf(node), node.span, "leaf")
    header = f"if {_call(node.feature)} <= {node.threshold.text}"
    return _Block(header, node.span, "split", [[_tree(node.left)], [_tree(node.right)]],
                  ["} else {"])


def _leaf(leaf: ast.Leaf) -> str:
    if leaf.single and len(leaf.distribution) == 1:
        target = str(leaf.distribution[0].state)
    else:
        target = "{" + ", ".join(f"{p.state}: {p.probability.text}"
                                 for p in leaf.distribution) + "}"
    samples = f" samples {leaf.samples}" if leaf.samples is not None else ""
    return f"-> {target}{samples};"


def _entry(entry: ast.ProvenanceEntry) -> str:
    return f"{entry.key} " + ", ".join(_literal(v) for v in entry.values) + ";"


def _declaration(item: object) -> str:
    """One-line items: top-level declarations, HFA items and layout items."""
    if isinstance(item, ast.Import):
        return f"import {_string(item.path)};"
    if isinstance(item, ast.WorldDecl):
        return f"world {item.name};"
    if isinstance(item, ast.AgentDecl):
        return f"agent {item.name};"
    if isinstance(item, ast.FlagDecl):
        return f"flag {_names(item.names)};"
    if isinstance(item, ast.TargetDecl):
        derivation = ""
        if item.derivation is not None:
            derivation = f" = {item.derivation.function}({_expr(item.derivation.argument)})"
        return f"target {item.name}{derivation};"
    if isinstance(item, ast.BehaviorDecl):
        once = " once" if item.once else ""
        raises = f" raises {_names(item.raises)}" if item.raises else ""
        return f"behavior {item.name}{_params(item.params)}{once}{raises};"
    if isinstance(item, ast.FeatureDecl):
        ftype = f": {_feature_type(item.type)}" if item.type is not None else ""
        source = f" = {_source(item.source)}" if item.source is not None else ""
        return f"feature {item.name}{_params(item.params)}{ftype}{source};"
    if isinstance(item, ast.FeaturesDecl):
        uses = ", ".join((f"{u.alias} = " if u.alias is not None else "") + _call(u.call)
                         for u in item.uses)
        return f"features {uses};"
    if isinstance(item, ast.StateDecl):
        start = "start " if item.start else ""
        direct = "direct " if item.binding.direct else ""
        raises = f" raises {_names(item.raises)}" if item.raises else ""
        return f"{start}state {item.name}: {direct}{_call(item.binding.call)}{raises};"
    if isinstance(item, ast.RootsDecl):
        return f"roots {item.count};"
    if isinstance(item, ast.CountDecl):
        return f"{item.kind} {item.count};"
    if isinstance(item, ast.LevelDecl):
        group = f" over {item.group}" if item.group is not None else ""
        return f"level {item.level}: {item.kind} runs {_call(item.runs)}{group};"
    raise TypeError(f"cannot format {type(item).__name__}")  # an AST/formatter mismatch


# ---- pieces --------------------------------------------------------------------------------


def _names(names: Sequence[ast.Name]) -> str:
    return ", ".join(str(n) for n in names)


def _string(value: str) -> str:
    escaped = (value.replace("\\", "\\\\").replace('"', '\\"')
               .replace("\n", "\\n").replace("\t", "\\t"))
    return f'"{escaped}"'


def _range(r: ast.Range | None) -> str:
    return f" [{r.low.text}, {r.high.text}]" if r is not None else ""


def _params(params: Sequence[ast.Param]) -> str:
    if not params:
        return ""
    return "(" + ", ".join(f"{p.name}: {p.type.kind}{_range(p.type.range)}" for p in params) + ")"


def _feature_type(ftype: ast.FeatureType) -> str:
    if ftype.kind == "categorical":
        return "categorical {" + _names(ftype.values) + "}"
    return ftype.kind + _range(ftype.range)


def _source(source: ast.FeatureSource) -> str:
    if isinstance(source, ast.FlagSource):
        return f"raised({source.flag})"
    window = f" within {source.window.text}" if source.window is not None else ""
    return f"{source.function}({_expr(source.argument)}){window}"


def _value(value: ast.Value) -> str:
    if isinstance(value, ast.NumberValue):
        return value.text
    if isinstance(value, ast.Constant):
        return "true" if value.value else "false"
    return str(value.name)


def _literal(literal: ast.Literal) -> str:
    if isinstance(literal, ast.StringLiteral):
        return _string(literal.value)
    return _value(literal)


def _call(call: ast.Call) -> str:
    if not call.has_parentheses and not call.arguments:
        return str(call.name)
    arguments = ", ".join((f"{a.keyword} = " if a.keyword is not None else "") + _value(a.value)
                          for a in call.arguments)
    return f"{call.name}({arguments})"


def _expr(expr: ast.Expr) -> str:
    """An expression with the fewest parentheses that parse back to the same tree.

    ``not`` binds tighter than ``and``, which binds tighter than ``or``; a chain of one operator
    parses flat, so an operand of the same operator (written with parentheses) keeps them.
    """
    if isinstance(expr, ast.Or):
        return " or ".join(_operand(o, (ast.Or,)) for o in expr.operands)
    if isinstance(expr, ast.And):
        return " and ".join(_operand(o, (ast.Or, ast.And)) for o in expr.operands)
    if isinstance(expr, ast.Not):
        return "not " + _operand(expr.operand, (ast.Or, ast.And))
    if isinstance(expr, ast.FeatureTest):
        return _call(expr.feature)
    if isinstance(expr, ast.Comparison):
        return f"{_call(expr.feature)} {expr.operator} {_value(expr.value)}"
    if isinstance(expr, ast.Membership):
        return f"{_call(expr.feature)} in {{{_names(expr.values)}}}"
    if isinstance(expr, ast.Raised):
        return f"raised({expr.flag})"
    if isinstance(expr, ast.Constant):
        return "true" if expr.value else "false"
    raise TypeError(f"cannot format expression {type(expr).__name__}")


def _operand(expr: ast.Expr, grouped: tuple[type, ...]) -> str:
    text = _expr(expr)
    return f"({text})" if isinstance(expr, grouped) else text
