"""Typed syntax tree of a .hfa file.

Nodes are frozen dataclasses built by :mod:`hitab_dsl.language.transformer`; they hold what was
written and where (``span``), never a judgement about it: checking happens in
:mod:`hitab_dsl.model`. Equality ignores spans, so two parses of differently formatted text
compare equal exactly when they say the same thing (the ``hitab fmt`` round-trip contract).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any, Iterator, TypeVar, Union

from hitab_dsl.diagnostics import NOWHERE, Span


def _span() -> Span:
    return field(default=NOWHERE, compare=False, repr=False)  # type: ignore[return-value]


class Node:
    """What every node shares: equality, hashing and repr over the fields that take part
    (``span`` and comments do not), written once here rather than generated per class. The
    dataclass machinery compiles each generated method separately, and for fifty node classes
    that was a fifth of the ``hitab validate`` start-up."""

    __slots__ = ()
    _compared: tuple[str, ...] = ()
    _shown: tuple[str, ...] = ()

    def __eq__(self, other: object) -> bool:
        if other.__class__ is not self.__class__:
            return NotImplemented
        return all(getattr(self, n) == getattr(other, n) for n in self._compared)

    def __hash__(self) -> int:
        return hash((self.__class__.__name__, *(getattr(self, n) for n in self._compared)))

    def __repr__(self) -> str:
        shown = ", ".join(f"{n}={getattr(self, n)!r}" for n in self._shown)
        return f"{self.__class__.__qualname__}({shown})"


_N = TypeVar("_N", bound=type)


def node(cls: _N) -> _N:
    """``@dataclass(frozen=True, slots=True)`` with :class:`Node`'s equality, hash and repr."""
    made: Any = dataclass(frozen=True, slots=True, eq=False, repr=False)(cls)
    made._compared = tuple(f.name for f in fields(made) if f.compare)
    made._shown = tuple(f.name for f in fields(made) if f.repr)
    return made  # type: ignore[no-any-return]


@node
class Name(Node):
    """An identifier as written, with its place."""

    text: str
    span: Span = _span()

    def __str__(self) -> str:
        return self.text


# ---- values and calls ---------------------------------------------------------------------


@node
class NumberValue(Node):
    text: str  # as written, so formatting keeps it and overflow can point at it
    value: float
    span: Span = _span()


@node
class NameValue(Node):
    name: Name
    span: Span = _span()


Value = Union[NumberValue, "Constant", NameValue]


@node
class Argument(Node):
    """``value`` or ``name = value`` in a call."""

    value: Value
    keyword: Name | None = None
    span: Span = _span()


@node
class Call(Node):
    """``Name`` or ``Name(arguments)``: a behavior, feature or HFA reference."""

    name: Name
    arguments: tuple[Argument, ...] = ()
    has_parentheses: bool = False
    span: Span = _span()


# ---- expressions --------------------------------------------------------------------------


@node
class FeatureTest(Node):
    """A boolean feature used as a condition: ``ICanSeeABox``."""

    feature: Call
    span: Span = _span()


@node
class Comparison(Node):
    feature: Call
    operator: str
    value: Value
    span: Span = _span()


@node
class Membership(Node):
    """``Feature in {a, b}`` for categorical features."""

    feature: Call
    values: tuple[Name, ...]
    span: Span = _span()


@node
class Raised(Node):
    """``raised(flag)``: the current sub-behavior raised ``flag`` on the previous tick."""

    flag: Name
    span: Span = _span()


@node
class Constant(Node):
    value: bool
    span: Span = _span()


@node
class Not(Node):
    operand: "Expr"
    span: Span = _span()


@node
class And(Node):
    operands: tuple["Expr", ...]
    span: Span = _span()


@node
class Or(Node):
    operands: tuple["Expr", ...]
    span: Span = _span()


Expr = Union[FeatureTest, Comparison, Membership, Raised, Constant, Not, And, Or]


# ---- declarations -------------------------------------------------------------------------


@node
class Range(Node):
    low: NumberValue
    high: NumberValue
    span: Span = _span()


@node
class ParamType(Node):
    """``target``, ``int [lo, hi]``, ``float [lo, hi]`` or ``bool``."""

    kind: str
    range: Range | None = None
    span: Span = _span()


@node
class Param(Node):
    name: Name
    type: ParamType
    span: Span = _span()


@node
class FeatureType(Node):
    """``boolean``, ``categorical {values}``, ``continuous [lo, hi]`` or ``angle``."""

    kind: str
    values: tuple[Name, ...] = ()
    range: Range | None = None
    span: Span = _span()


@node
class FlagSource(Node):
    """``= raised(flag)``: a feature that reads a flag of the current sub-behavior."""

    flag: Name
    span: Span = _span()


@node
class AggregateSource(Node):
    """``= any(expr) within N``: a controller feature computed over its subordinates."""

    function: Name
    argument: Expr
    window: NumberValue | None = None
    span: Span = _span()


FeatureSource = Union[FlagSource, AggregateSource]


@node
class FormatDecl(Node):
    """``format N;``: the version of the .hfa format a file is written in."""

    version: int
    span: Span = _span()


@node
class Import(Node):
    path: str
    path_span: Span = _span()
    span: Span = _span()


@node
class WorldDecl(Node):
    name: Name
    span: Span = _span()


@node
class AgentDecl(Node):
    name: Name
    span: Span = _span()


@node
class FlagDecl(Node):
    names: tuple[Name, ...]
    span: Span = _span()


@node
class Derivation(Node):
    """``closest(cond)``, ``argmax(feature)`` ...: a controller target picked among subordinates."""

    function: Name
    argument: Expr
    span: Span = _span()


@node
class TargetDecl(Node):
    name: Name
    derivation: Derivation | None = None
    span: Span = _span()


@node
class BehaviorDecl(Node):
    name: Name
    params: tuple[Param, ...] = ()
    once: bool = False
    raises: tuple[Name, ...] = ()
    span: Span = _span()


@node
class FeatureDecl(Node):
    name: Name
    params: tuple[Param, ...] = ()
    type: FeatureType | None = None
    source: FeatureSource | None = None
    span: Span = _span()


@node
class FeatureUse(Node):
    """One column of an HFA's feature vector: ``[alias =] Feature(args)``."""

    call: Call
    alias: Name | None = None
    span: Span = _span()


@node
class FeaturesDecl(Node):
    uses: tuple[FeatureUse, ...]
    span: Span = _span()


@node
class Binding(Node):
    """What a state runs: a behavior or HFA call; ``direct`` marks a subordinate behavior."""

    call: Call
    direct: bool = False
    span: Span = _span()


@node
class StateDecl(Node):
    name: Name
    binding: Binding
    start: bool = False
    raises: tuple[Name, ...] = ()
    span: Span = _span()


@node
class Rule(Node):
    condition: Expr
    target: Name
    span: Span = _span()


@node
class AnyBlock(Node):
    rules: tuple[Rule, ...]
    span: Span = _span()


@node
class RulesBlock(Node):
    state: Name
    rules: tuple[Rule, ...]
    span: Span = _span()


@node
class StringLiteral(Node):
    value: str
    span: Span = _span()


Literal = Union[StringLiteral, NumberValue, NameValue]


@node
class ProvenanceEntry(Node):
    key: Name
    values: tuple[Literal, ...]
    span: Span = _span()


@node
class Probability(Node):
    state: Name
    probability: NumberValue
    span: Span = _span()


@node
class Leaf(Node):
    distribution: tuple[Probability, ...]
    single: bool = False  # written ``-> S`` rather than ``-> {S: 1}``
    samples: int | None = None
    span: Span = _span()


@node
class Split(Node):
    """``if feature <= threshold { left } else { right }`` (scikit-learn's convention)."""

    feature: Call
    threshold: NumberValue
    left: "TreeNode"
    right: "TreeNode"
    span: Span = _span()


TreeNode = Union[Split, Leaf]


@node
class LearnedBlock(Node):
    state: Name
    provenance: tuple[ProvenanceEntry, ...]
    tree: TreeNode
    span: Span = _span()


@node
class AwaitsTraining(Node):
    """``from State learned;``: the state's transitions are to be learned from demonstration;
    until then it has none (it stays in itself), and no check warns about that."""

    state: Name
    span: Span = _span()


HfaItem = Union[FeaturesDecl, StateDecl, AnyBlock, RulesBlock, LearnedBlock, AwaitsTraining]


@node
class HfaDecl(Node):
    name: Name
    params: tuple[Param, ...] = ()
    items: tuple[HfaItem, ...] = ()
    span: Span = _span()


ControllerItem = Union[FeatureDecl, TargetDecl, HfaDecl]


@node
class ControllerDecl(Node):
    name: Name
    subordinates: tuple[Name, ...]
    items: tuple[ControllerItem, ...] = ()
    span: Span = _span()


@node
class RootsDecl(Node):
    count: int
    count_span: Span = _span()
    span: Span = _span()


@node
class CountDecl(Node):
    """``agents N;`` or ``controllers N;``: a total the layout must add up to."""

    kind: str
    count: int
    count_span: Span = _span()
    span: Span = _span()


@node
class LevelDecl(Node):
    level: int
    kind: Name
    runs: Call
    group: int | None = None
    level_span: Span = _span()
    group_span: Span = _span()
    span: Span = _span()


LayoutItem = Union[RootsDecl, CountDecl, LevelDecl]


@node
class LayoutDecl(Node):
    name: Name
    items: tuple[LayoutItem, ...] = ()
    span: Span = _span()


Item = Union[
    FormatDecl, Import, WorldDecl, AgentDecl, FlagDecl, TargetDecl, BehaviorDecl, FeatureDecl, HfaDecl,
    ControllerDecl, LayoutDecl,
]


@node
class Comment(Node):
    """A comment, kept so that ``hitab fmt`` can put it back."""

    text: str
    span: Span


@node
class FileAst(Node):
    items: tuple[Item, ...]
    comments: tuple[Comment, ...] = field(default=(), compare=False)


# ---- walking (iterative: trees and conditions nest up to the language's nesting limit) -------


def walk_expr(expr: Expr) -> Iterator[Expr]:
    """Every node of a condition, parents before children, left to right."""
    stack = [expr]
    while stack:
        node = stack.pop()
        yield node
        if isinstance(node, Not):
            stack.append(node.operand)
        elif isinstance(node, (And, Or)):
            stack.extend(reversed(node.operands))


def tree_leaves(root: TreeNode) -> Iterator[Leaf]:
    """The leaves of a learned tree, left to right."""
    for node in tree_nodes(root):
        if isinstance(node, Leaf):
            yield node


def tree_splits(root: TreeNode) -> Iterator[Split]:
    """The tests of a learned tree, in pre-order."""
    for node in tree_nodes(root):
        if isinstance(node, Split):
            yield node


def tree_nodes(root: TreeNode) -> Iterator[TreeNode]:
    """Every node of a learned tree in pre-order (the order scikit-learn numbers them)."""
    stack: list[TreeNode] = [root]
    while stack:
        node = stack.pop()
        yield node
        if isinstance(node, Split):
            stack.extend((node.right, node.left))
