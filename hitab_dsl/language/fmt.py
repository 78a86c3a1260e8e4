"""Typed AST -> canonical .hfa text: the formatter behind ``hitab fmt``.

The canonical style: 4-space indentation, one declaration, state, rule or provenance entry per
line, a blank line between declarations except in runs of one-line declarations of the same kind,
items in the order written (order matters for rules), expressions with the fewest parentheses
that keep the tree, numbers exactly as written and empty blocks as ``{ }``.

Comments are put back by position. Each goes to the first place, in output order, that it
precedes in the source:

- on the line of an item, a block's opening line or its closing brace, when it starts on that
  item's last line (or inside the item) and before whatever comes next (``  // ...`` at the end
  of the line); a ``//`` comment or one spanning lines ends that line, and the comments after
  it go on;
- otherwise on its own lines before the next item at any depth (top-level declaration, HFA
  item, rule, provenance entry, tree node, controller or layout item);
- otherwise, when nothing follows in its block, before that block's closing brace.

Source spans do not record where ``provenance {`` and ``} else {`` are, so comments around them
go to the next item (the first entry, the tree, the else branch). Nodes built by a program (no
span, e.g. a learned block written by training) take no comments; those of the text they
replace go to the next item. Because comments only ever move forward to the next place that can
hold them, their order is kept, and formatting is idempotent.

Contracts (checked by ``tests/test_fmt.py``): ``format_text(format_text(x)) == format_text(x)``;
``parse(format_text(x)).ast == parse(x).ast``; the comments of the output are those of the input,
verbatim and in order.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Sequence, Union

from hitab_dsl.diagnostics import NOWHERE, HitabError, Span
from hitab_dsl.language import ast
from hitab_dsl.language.parser import parse_text

INDENT = "    "
"""One level of indentation in canonical text."""

__all__ = ["INDENT", "call_text", "declaration_text", "expr_text", "format_ast", "format_text"]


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
    rest = printer.take(lambda c: True)
    if rest and printer.lines:
        printer.lines.append("")
    printer.own_lines(rest, 0)
    if not printer.lines:
        return ""
    return "\n".join(printer.lines) + "\n"


# ---- the layout tree -----------------------------------------------------------------------
#
# The AST is first turned into lines and blocks that know their text and source span; the
# printer then walks them in output order, placing comments as it goes.


@dataclass
class _Line:
    """An item printed on one line: a declaration, state, rule, entry or leaf.

    ``span`` is None for text with no place in the source (an AST built by a program, such
    as a learned block written by training); comments then go to the items around it.
    """

    text: str
    span: Span | None
    kind: str


@dataclass
class _Block:
    """``header {`` sections separated by ``separators`` ``}``.

    A block without a span (``provenance``, or built by a program) has no comment places of
    its own; its comments go to its children or to what follows it.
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
    if isinstance(node, _Line):
        return None
    return _first_start([child for section in node.sections for child in section], None)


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
        """Comments from the front of the queue while ``wanted``.

        For the end of a line (``same_line``), stop after a ``//`` comment, which nothing can
        follow, or a comment spanning lines, after which the text is no longer on the item's
        line; the rest goes to the next place, on lines of its own.
        """
        taken: list[ast.Comment] = []
        while self.queue and wanted(self.queue[0]):
            comment = self.queue.popleft()
            taken.append(comment)
            if same_line and (comment.text.startswith("//") or "\n" in comment.text):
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
        """Print ``node`` with the comments that belong before, inside and after it."""
        indent = INDENT * depth
        span = node.span
        if span is not None:
            before = self.take_before(_start(span))
            self.own_lines(before, depth)
            # A blank line between a comment block and the item stays: it says the comment is
            # about the section, not about the item.
            if before and before[-1].span.end_line < span.line - 1:
                self.lines.append("")
        if isinstance(node, _Line):
            trailing = self.take_on_line(span.end_line, limit) if span is not None else []
            self.lines.append(self.with_trailing(indent + node.text, trailing))
            return
        # Without a span, a block has no comment places of its own: what follows it bounds them.
        end = _end(span) if span is not None else limit
        children = [child for section in node.sections for child in section]
        opening = (self.take_on_line(span.line, _first_start(children, end))
                   if span is not None else [])
        opening_line = len(self.lines)
        self.lines.append(self.with_trailing(indent + node.header + " {", opening))
        for i, section in enumerate(node.sections):
            if i:
                self.lines.append(indent + node.separators[i - 1])
            later = [child for rest in node.sections[i + 1:] for child in rest]
            self.section(section, depth + 1, _first_start(later, end), node.spaced)
        if span is not None:
            self.own_lines(self.take_before(end), depth + 1)
        closing = self.take_on_line(span.end_line, limit) if span is not None else []
        if len(self.lines) == opening_line + 1 and not opening:  # nothing inside
            self.lines[opening_line] = self.with_trailing(indent + node.header + " { }", closing)
        else:
            self.lines.append(self.with_trailing(indent + "}", closing))


# ---- AST -> layout -------------------------------------------------------------------------


def _place(span: Span) -> Span | None:
    """A node's span, or None for a node made by a program rather than read from a file."""
    return None if span == NOWHERE else span


def _item(item: ast.Item | ast.HfaItem | ast.ControllerItem | ast.LayoutItem) -> _Node:
    kind = type(item).__name__
    if isinstance(item, ast.HfaDecl):
        return _Block(f"hfa {item.name}{_params(item.params)}", _place(item.span), kind,
                      [[_item(i) for i in item.items]], spaced=True)
    if isinstance(item, ast.ControllerDecl):
        over = " | ".join(str(n) for n in item.subordinates)
        return _Block(f"controller {item.name} over {over}", _place(item.span), kind,
                      [[_item(i) for i in item.items]], spaced=True)
    if isinstance(item, ast.LayoutDecl):
        return _Block(f"layout {item.name}", _place(item.span), kind,
                      [[_item(i) for i in item.items]])
    if isinstance(item, ast.AnyBlock):
        return _Block("any", _place(item.span), kind, [[_rule(r) for r in item.rules]])
    if isinstance(item, ast.RulesBlock):
        return _Block(f"from {item.state}", _place(item.span), kind,
                      [[_rule(r) for r in item.rules]])
    if isinstance(item, ast.AwaitsTraining):
        return _Line(f"from {item.state} learned;", _place(item.span), kind)
    if isinstance(item, ast.LearnedBlock):
        provenance = _Block("provenance", None, "provenance",
                            [[_Line(_entry(e), _place(e.span), "entry") for e in item.provenance]])
        return _Block(f"from {item.state} learned", _place(item.span), kind,
                      [[provenance, _tree(item.tree)]])
    return _Line(_declaration(item), _place(item.span), kind)


def _rule(rule: ast.Rule) -> _Line:
    return _Line(f"{expr_text(rule.condition)} -> {rule.target};", _place(rule.span), "rule")


def _tree(node: ast.TreeNode) -> _Node:
    if isinstance(node, ast.Leaf):
        return _Line(_leaf(node), _place(node.span), "leaf")
    header = f"if {call_text(node.feature)} <= {node.threshold.text}"
    return _Block(header, _place(node.span), "split", [[_tree(node.left)], [_tree(node.right)]],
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


def declaration_text(item: object) -> str:
    """A one-line item (a top-level declaration, an HFA's ``features`` line or state, a layout
    item) in canonical form: what the language server shows on hover."""
    return _declaration(item)


def _declaration(item: object) -> str:
    """One-line items: top-level declarations, HFA items and layout items."""
    if isinstance(item, ast.FormatDecl):
        return f"format {item.version};"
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
            derivation = f" = {item.derivation.function}({expr_text(item.derivation.argument)})"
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
        uses = ", ".join((f"{u.alias} = " if u.alias is not None else "") + call_text(u.call)
                         for u in item.uses)
        return f"features {uses};"
    if isinstance(item, ast.StateDecl):
        start = "start " if item.start else ""
        direct = "direct " if item.binding.direct else ""
        raises = f" raises {_names(item.raises)}" if item.raises else ""
        return f"{start}state {item.name}: {direct}{call_text(item.binding.call)}{raises};"
    if isinstance(item, ast.RootsDecl):
        return f"roots {item.count};"
    if isinstance(item, ast.CountDecl):
        return f"{item.kind} {item.count};"
    if isinstance(item, ast.LevelDecl):
        group = f" over {item.group}" if item.group is not None else ""
        return f"level {item.level}: {item.kind} runs {call_text(item.runs)}{group};"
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
    return f"{source.function}({expr_text(source.argument)}){window}"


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


def call_text(call: ast.Call) -> str:
    """``Name`` or ``Name(args)`` as canonical text (also used for diagram labels)."""
    if not call.has_parentheses and not call.arguments:
        return str(call.name)
    arguments = ", ".join((f"{a.keyword} = " if a.keyword is not None else "") + _value(a.value)
                          for a in call.arguments)
    return f"{call.name}({arguments})"


def expr_text(expr: ast.Expr) -> str:
    """A condition as canonical text, with the fewest parentheses that parse back to the same tree.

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
        return call_text(expr.feature)
    if isinstance(expr, ast.Comparison):
        return f"{call_text(expr.feature)} {expr.operator} {_value(expr.value)}"
    if isinstance(expr, ast.Membership):
        return f"{call_text(expr.feature)} in {{{_names(expr.values)}}}"
    if isinstance(expr, ast.Raised):
        return f"raised({expr.flag})"
    if isinstance(expr, ast.Constant):
        return "true" if expr.value else "false"
    raise TypeError(f"cannot format expression {type(expr).__name__}")


def _operand(expr: ast.Expr, grouped: tuple[type, ...]) -> str:
    text = expr_text(expr)
    return f"({text})" if isinstance(expr, grouped) else text
