"""Grammar rules -> typed AST. One method per grammar rule; it builds and never validates.

The methods run inside the LALR parser as it reduces each rule (lark's inline transformer), so
no parse tree is built and nothing here recurses: the whole file is one pass. Lark gives inline
callbacks no positions, so the parser keeps every token (``keep_all_tokens``) and
:func:`callbacks` wraps each method: it computes the rule's span from its first and last token,
drops the punctuation and keywords, and calls ``method(span, children)``.

The only things noted here are lexical facts the tree no longer shows once built: numbers
that overflow to infinity and reserved words used as names (lark's contextual lexer lets a
keyword through as a NAME where no keyword is expected). They go to ``self.problems`` and
become diagnostics in :mod:`hitab_dsl.language.parser`.
"""

from __future__ import annotations

import math
from typing import Any

from types import SimpleNamespace
from typing import Callable

from lark import Token

from hitab_dsl.diagnostics import Span, shorten
from hitab_dsl.language import ast

# Words of the language; lark may still hand one over as a NAME, so they are checked here.
MAX_WHOLE_DIGITS = 18
"""Whole numbers (format, roots, counts, levels, group sizes, samples) fit a signed 64-bit
integer: more digits are E110, before Python's own limit on int() (4,300 digits) is reached."""

RESERVED_WORDS = frozenset(
    """format import world agent flag target behavior once raises feature boolean categorical
    continuous angle within int float bool hfa features start state direct any from learned
    provenance if else samples not and or in raised true false controller over layout roots
    agents controllers level runs""".split()
)


# Terminals that carry content; every other token is punctuation or a keyword.
MEANINGFUL_TOKENS = frozenset(
    {"NAME", "STRING", "SIGNED_NUMBER", "INT", "COMPARE", "START", "DIRECT", "COUNT_KIND"})

Meta = Span  # what each builder method receives as the rule's place


def span_of(meta: Span | Token) -> Span:
    if isinstance(meta, Token):
        return Span(meta.line or 0, meta.column or 0, meta.end_line or 0, meta.end_column or 0)
    return meta


def _first(child: Any) -> tuple[int, int] | None:
    if isinstance(child, Token):
        return (child.line, child.column)
    if isinstance(child, tuple):
        for item in child:
            found = _first(item)
            if found:
                return found
        return None
    span = getattr(child, "span", None)
    if span is not None and span.line:
        return (span.line, span.column)
    return None


def _last(child: Any) -> tuple[int, int] | None:
    if isinstance(child, Token):
        return (child.end_line, child.end_column)
    if isinstance(child, tuple):
        for item in reversed(child):
            found = _last(item)
            if found:
                return found
        return None
    span = getattr(child, "span", None)
    if span is not None and span.line:
        return (span.end_line, span.end_column)
    return None


def _rule_span(children: list[Any]) -> Span:
    start = end = None
    for child in children:
        start = _first(child)
        if start:
            break
    for child in reversed(children):
        end = _last(child)
        if end:
            break
    if start is None or end is None:
        return ast.NOWHERE
    return Span(start[0], start[1], end[0], end[1])


def callbacks(builder: "AstBuilder") -> SimpleNamespace:
    """The inline-transformer object lark calls: one function per rule of the builder."""
    def adapt(method: Callable[[Span, list[Any]], Any]) -> Callable[[list[Any]], Any]:
        def callback(children: list[Any]) -> Any:
            kept = [c for c in children
                    if not isinstance(c, Token) or c.type in MEANINGFUL_TOKENS]
            return method(_rule_span(children), kept)
        return callback

    names = [n for n in vars(AstBuilder) if not n.startswith("_") and n != "problems"]
    return SimpleNamespace(**{n: adapt(getattr(builder, n)) for n in names})


def _name(token: Token) -> ast.Name:
    return ast.Name(str(token), span_of(token))


def _names(children: list[Any]) -> tuple[ast.Name, ...]:
    return tuple(_name(c) for c in children if isinstance(c, Token) and c.type == "NAME")


class AstBuilder:
    def __init__(self) -> None:
        self.problems: list[tuple[str, str, Span, str | None]] = []

    # ---- tokens that need a second look ---------------------------------------------------

    def _check_name(self, token: Token) -> None:
        if str(token) in RESERVED_WORDS:
            self.problems.append((
                "E105", f"`{token}` is a reserved word and cannot be used as a name",
                span_of(token), "choose another name, e.g. by adding a suffix",
            ))

    def _collect_names(self, children: list[Any]) -> None:
        for child in children:
            if isinstance(child, Token) and child.type == "NAME":
                self._check_name(child)

    # ---- file ----------------------------------------------------------------------------

    def start(self, meta: Meta, children: list[Any]) -> ast.FileAst:
        return ast.FileAst(tuple(children))

    def _whole(self, token: Token, instead: Any) -> Any:
        """A whole number as written. One too long for a 64-bit integer is E110 and reads as
        ``instead``: a value no later check complains about, so the one error is the only one
        (and no check sees a number that Python's int() would refuse to convert)."""
        text = str(token)
        if len(text.lstrip("0")) <= MAX_WHOLE_DIGITS:
            return int(text)
        self.problems.append((
            "E110", f"whole number `{shorten(text)}` is too large", span_of(token),
            f"whole numbers in .hfa files have at most {MAX_WHOLE_DIGITS} digits",
        ))
        return instead

    def format_decl(self, meta: Meta, children: list[Any]) -> ast.FormatDecl:
        return ast.FormatDecl(self._whole(children[0], 1), span_of(meta))

    def import_decl(self, meta: Meta, children: list[Any]) -> ast.Import:
        (token,) = children
        return ast.Import(_unquote(str(token)), span_of(token), span_of(meta))

    def world_decl(self, meta: Meta, children: list[Any]) -> ast.WorldDecl:
        self._collect_names(children)
        return ast.WorldDecl(_name(children[0]), span_of(meta))

    def agent_decl(self, meta: Meta, children: list[Any]) -> ast.AgentDecl:
        self._collect_names(children)
        return ast.AgentDecl(_name(children[0]), span_of(meta))

    def flag_decl(self, meta: Meta, children: list[Any]) -> ast.FlagDecl:
        self._collect_names(children)
        return ast.FlagDecl(_names(children), span_of(meta))

    # ---- primitives ----------------------------------------------------------------------

    def target_decl(self, meta: Meta, children: list[Any]) -> ast.TargetDecl:
        self._collect_names(children[:1])
        derivation = children[1] if len(children) > 1 else None  # optional parts are absent
        return ast.TargetDecl(_name(children[0]), derivation, span_of(meta))

    def derivation(self, meta: Meta, children: list[Any]) -> ast.Derivation:
        return ast.Derivation(_name(children[0]), children[1], span_of(meta))

    def behavior_decl(self, meta: Meta, children: list[Any]) -> ast.BehaviorDecl:
        self._collect_names(children[:1])
        params: tuple[ast.Param, ...] = ()
        once = False
        raises: tuple[ast.Name, ...] = ()
        for child in children[1:]:
            if child is None:
                continue
            if isinstance(child, tuple) and child and isinstance(child[0], ast.Param):
                params = child
            elif child == "once":
                once = True
            elif isinstance(child, tuple):
                raises = raises + child
        return ast.BehaviorDecl(_name(children[0]), params, once, raises, span_of(meta))

    def once_option(self, meta: Meta, children: list[Any]) -> str:
        return "once"

    def raises_option(self, meta: Meta, children: list[Any]) -> tuple[ast.Name, ...]:
        self._collect_names(children)
        return _names(children)

    def feature_decl(self, meta: Meta, children: list[Any]) -> ast.FeatureDecl:
        self._collect_names(children[:1])
        name, rest = children[0], children[1:]
        params = next((c for c in rest if isinstance(c, tuple)), ())
        ftype = next((c for c in rest if isinstance(c, ast.FeatureType)), None)
        source = next((c for c in rest if isinstance(c, (ast.FlagSource, ast.AggregateSource))),
                      None)
        return ast.FeatureDecl(_name(name), params, ftype, source, span_of(meta))

    def boolean_type(self, meta: Meta, children: list[Any]) -> ast.FeatureType:
        return ast.FeatureType("boolean", span=span_of(meta))

    def categorical_type(self, meta: Meta, children: list[Any]) -> ast.FeatureType:
        self._collect_names(children)
        return ast.FeatureType("categorical", values=_names(children), span=span_of(meta))

    def continuous_type(self, meta: Meta, children: list[Any]) -> ast.FeatureType:
        return ast.FeatureType("continuous", range=_optional(children, 0), span=span_of(meta))

    def angle_type(self, meta: Meta, children: list[Any]) -> ast.FeatureType:
        return ast.FeatureType("angle", span=span_of(meta))

    def flag_source(self, meta: Meta, children: list[Any]) -> ast.FlagSource:
        return ast.FlagSource(_name(children[0]), span_of(meta))

    def aggregate_source(self, meta: Meta, children: list[Any]) -> ast.AggregateSource:
        function, argument, window = children[0], children[1], _optional(children, 2)
        return ast.AggregateSource(_name(function), argument, window, span_of(meta))

    def window(self, meta: Meta, children: list[Any]) -> ast.NumberValue:
        return children[0]

    def params(self, meta: Meta, children: list[Any]) -> tuple[ast.Param, ...]:
        return tuple(children)

    def param(self, meta: Meta, children: list[Any]) -> ast.Param:
        self._collect_names(children[:1])
        return ast.Param(_name(children[0]), children[1], span_of(meta))

    def target_param(self, meta: Meta, children: list[Any]) -> ast.ParamType:
        return ast.ParamType("target", span=span_of(meta))

    def int_param(self, meta: Meta, children: list[Any]) -> ast.ParamType:
        return ast.ParamType("int", _optional(children, 0), span_of(meta))

    def float_param(self, meta: Meta, children: list[Any]) -> ast.ParamType:
        return ast.ParamType("float", _optional(children, 0), span_of(meta))

    def bool_param(self, meta: Meta, children: list[Any]) -> ast.ParamType:
        return ast.ParamType("bool", span=span_of(meta))

    def range(self, meta: Meta, children: list[Any]) -> ast.Range:
        return ast.Range(children[0], children[1], span_of(meta))

    # ---- automata ------------------------------------------------------------------------

    def hfa_decl(self, meta: Meta, children: list[Any]) -> ast.HfaDecl:
        self._collect_names(children[:1])
        has_params = len(children) > 1 and isinstance(children[1], tuple)
        params = children[1] if has_params else ()
        items = tuple(children[2:] if has_params else children[1:])
        return ast.HfaDecl(_name(children[0]), params, items, span_of(meta))

    def features_decl(self, meta: Meta, children: list[Any]) -> ast.FeaturesDecl:
        return ast.FeaturesDecl(tuple(children), span_of(meta))

    def feature_use(self, meta: Meta, children: list[Any]) -> ast.FeatureUse:
        alias, call = (children[0], children[1]) if len(children) == 2 else (None, children[0])
        if alias is not None:
            self._check_name(alias)
        return ast.FeatureUse(call, _name(alias) if alias is not None else None, span_of(meta))

    def state_decl(self, meta: Meta, children: list[Any]) -> ast.StateDecl:
        start = children[0] if isinstance(children[0], Token) and children[0].type == "START" \
            else None
        name, binding, *rest = children[1:] if start is not None else children
        raises = rest[0] if rest else ()
        self._check_name(name)
        return ast.StateDecl(_name(name), binding, start is not None, raises or (), span_of(meta))

    def binding(self, meta: Meta, children: list[Any]) -> ast.Binding:
        return ast.Binding(children[-1], len(children) == 2, span_of(meta))

    def state_raises(self, meta: Meta, children: list[Any]) -> tuple[ast.Name, ...]:
        self._collect_names(children)
        return _names(children)

    def any_block(self, meta: Meta, children: list[Any]) -> ast.AnyBlock:
        return ast.AnyBlock(tuple(children), span_of(meta))

    def rules_block(self, meta: Meta, children: list[Any]) -> ast.RulesBlock:
        return ast.RulesBlock(_name(children[0]), tuple(children[1:]), span_of(meta))

    def rule(self, meta: Meta, children: list[Any]) -> ast.Rule:
        return ast.Rule(children[0], _name(children[1]), span_of(meta))

    def learned_block(self, meta: Meta, children: list[Any]) -> ast.LearnedBlock:
        state, provenance, tree = children
        return ast.LearnedBlock(_name(state), provenance, tree, span_of(meta))

    def awaits_block(self, meta: Meta, children: list[Any]) -> ast.AwaitsTraining:
        return ast.AwaitsTraining(_name(children[0]), span_of(meta))

    def provenance(self, meta: Meta, children: list[Any]) -> tuple[ast.ProvenanceEntry, ...]:
        return tuple(children)

    def provenance_entry(self, meta: Meta, children: list[Any]) -> ast.ProvenanceEntry:
        return ast.ProvenanceEntry(_name(children[0]), tuple(children[1:]), span_of(meta))

    def literal(self, meta: Meta, children: list[Any]) -> ast.Literal:
        (child,) = children
        if isinstance(child, Token) and child.type == "STRING":
            return ast.StringLiteral(_unquote(str(child)), span_of(child))
        if isinstance(child, Token):
            return ast.NameValue(_name(child), span_of(child))
        return child

    def split(self, meta: Meta, children: list[Any]) -> ast.Split:
        feature, operator, threshold, left, right = children
        if str(operator) != "<=":
            # One comparison terminal serves rules and trees (a separate `<=` keyword would
            # collide with it in LALR's merged states); trees only ever test `<=`.
            self.problems.append((
                "E114", f"a learned tree tests `feature <= threshold`, not `{operator}`",
                span_of(operator), "write `if feature <= threshold { ... } else { ... }`",
            ))
        return ast.Split(feature, threshold, left, right, span_of(meta))

    def leaf_node(self, meta: Meta, children: list[Any]) -> ast.Leaf:
        leaf, samples = children[0], _optional(children, 1)
        return ast.Leaf(leaf.distribution, leaf.single, samples, span_of(meta))

    def single_leaf(self, meta: Meta, children: list[Any]) -> ast.Leaf:
        name = _name(children[0])
        one = ast.NumberValue("1", 1.0, name.span)
        return ast.Leaf((ast.Probability(name, one, name.span),), True, None, span_of(meta))

    def distribution_leaf(self, meta: Meta, children: list[Any]) -> ast.Leaf:
        return ast.Leaf(tuple(children), False, None, span_of(meta))

    def probability(self, meta: Meta, children: list[Any]) -> ast.Probability:
        return ast.Probability(_name(children[0]), children[1], span_of(meta))

    def samples(self, meta: Meta, children: list[Any]) -> int | None:
        return self._whole(children[0], None)

    # ---- expressions ---------------------------------------------------------------------

    def or_(self, meta: Meta, children: list[Any]) -> ast.Or:
        return ast.Or(tuple(children), span_of(meta))

    def and_(self, meta: Meta, children: list[Any]) -> ast.And:
        return ast.And(tuple(children), span_of(meta))

    def not_(self, meta: Meta, children: list[Any]) -> ast.Not:
        return ast.Not(children[0], span_of(meta))

    def atom(self, meta: Meta, children: list[Any]) -> ast.Expr:
        """``( expr )``: with every token kept, lark no longer inlines the parenthesized form."""
        return children[0]

    def feature_test(self, meta: Meta, children: list[Any]) -> ast.FeatureTest:
        return ast.FeatureTest(children[0], span_of(meta))

    def comparison(self, meta: Meta, children: list[Any]) -> ast.Comparison:
        feature, operator, value = children
        return ast.Comparison(feature, str(operator), value, span_of(meta))

    def membership(self, meta: Meta, children: list[Any]) -> ast.Membership:
        return ast.Membership(children[0], _names(children[1:]), span_of(meta))

    def raised(self, meta: Meta, children: list[Any]) -> ast.Raised:
        return ast.Raised(_name(children[0]), span_of(meta))

    def true_(self, meta: Meta, children: list[Any]) -> ast.Constant:
        return ast.Constant(True, span_of(meta))

    def false_(self, meta: Meta, children: list[Any]) -> ast.Constant:
        return ast.Constant(False, span_of(meta))

    def call(self, meta: Meta, children: list[Any]) -> ast.Call:
        name, arguments = children[0], _optional(children, 1)
        args = arguments if arguments is not None else ()
        return ast.Call(_name(name), args, arguments is not None, span_of(meta))

    def arguments(self, meta: Meta, children: list[Any]) -> tuple[ast.Argument, ...]:
        return tuple(c for c in children if c is not None)

    def named_argument(self, meta: Meta, children: list[Any]) -> ast.Argument:
        return ast.Argument(_value(children[1]), _name(children[0]), span_of(meta))

    def positional_argument(self, meta: Meta, children: list[Any]) -> ast.Argument:
        return ast.Argument(_value(children[0]), None, span_of(meta))

    def name_value(self, meta: Meta, children: list[Any]) -> ast.NameValue:
        return ast.NameValue(_name(children[0]), span_of(meta))

    def number(self, meta: Meta, children: list[Any]) -> ast.NumberValue:
        (token,) = children
        value = float(str(token))  # any length: Python's float() has no digit limit
        if not math.isfinite(value):
            self.problems.append((
                "E110", f"number `{shorten(str(token))}` is too large to represent",
                span_of(token),
                "numbers must be finite 64-bit floats (at most about 1.8e308)",
            ))
        return ast.NumberValue(str(token), value, span_of(token))

    # ---- controllers and layouts ---------------------------------------------------------

    def controller_decl(self, meta: Meta, children: list[Any]) -> ast.ControllerDecl:
        name = children[0]
        self._check_name(name)
        subordinates = tuple(_name(c) for c in children[1:] if isinstance(c, Token))
        items = tuple(c for c in children[1:] if not isinstance(c, Token))
        return ast.ControllerDecl(_name(name), subordinates, items, span_of(meta))

    def layout_decl(self, meta: Meta, children: list[Any]) -> ast.LayoutDecl:
        self._check_name(children[0])
        return ast.LayoutDecl(_name(children[0]), tuple(c for c in children[1:] if c is not None),
                              span_of(meta))

    def roots_decl(self, meta: Meta, children: list[Any]) -> ast.RootsDecl:
        return ast.RootsDecl(self._whole(children[0], 1), span_of(children[0]), span_of(meta))

    def count_decl(self, meta: Meta, children: list[Any]) -> ast.CountDecl:
        kind, count = children
        value = self._whole(count, None)
        if value is None:  # reported; an optional total left out
            return None  # type: ignore[return-value]
        return ast.CountDecl(str(kind), value, span_of(count), span_of(meta))

    def level_decl(self, meta: Meta, children: list[Any]) -> ast.LevelDecl:
        level, kind, runs, group = children[0], children[1], children[2], _optional(children, 3)
        return ast.LevelDecl(
            self._whole(level, 0), _name(kind), runs,
            self._whole(group, 1) if group is not None else None,
            span_of(level), span_of(group) if group is not None else ast.NOWHERE, span_of(meta),
        )


def _optional(children: list[Any], index: int) -> Any:
    """An optional part of a rule: absent parts leave no child (no placeholders)."""
    return children[index] if index < len(children) else None


def _value(child: Any) -> ast.Value:
    return child  # values are already built by name_value / number / true_ / false_


def _unquote(text: str) -> str:
    body = text[1:-1]
    out = []
    i = 0
    while i < len(body):
        ch = body[i]
        if ch == "\\" and i + 1 < len(body):
            nxt = body[i + 1]
            out.append({"n": "\n", "t": "\t"}.get(nxt, nxt))
            i += 2
        else:
            out.append(ch)
            i += 1
    return "".join(out)
