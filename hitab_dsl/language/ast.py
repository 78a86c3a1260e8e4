"""Typed syntax tree of a .hfa file.

Nodes are frozen dataclasses built by :mod:`hitab_dsl.language.transformer`; they hold what was
written and where (``span``), never a judgement about it: checking happens in
:mod:`hitab_dsl.model`. Equality ignores spans, so two parses of differently formatted text
compare equal exactly when they say the same thing (the ``hitab fmt`` round-trip contract).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterator, Union

from hitab_dsl.diagnostics import NOWHERE, Span


def _span() -> Span:
    return field(default=NOWHERE, compare=False, repr=False)  # type: ignore[return-value]


@dataclass(frozen=True, slots=True)
class Name:
    """An identifier as written, with its place."""

    text: str
    span: Span = _span()

    def __str__(self) -> str:
        return self.text


# ---- values and calls ---------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class NumberValue:
    text: str  # as written, so formatting keeps it and overflow can point at it
    value: float
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class NameValue:
    name: Name
    span: Span = _span()


Value = Union[NumberValue, "Constant", NameValue]


@dataclass(frozen=True, slots=True)
class Argument:
    """``value`` or ``name = value`` in a call."""

    value: Value
    keyword: Name | None = None
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class Call:
    """``Name`` or ``Name(arguments)``: a behavior, feature or HFA reference."""

    name: Name
    arguments: tuple[Argument, ...] = ()
    has_parentheses: bool = False
    span: Span = _span()


# ---- expressions --------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class FeatureTest:
    """A boolean feature used as a condition: ``ICanSeeABox``."""

    feature: Call
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class Comparison:
    feature: Call
    operator: str
    value: Value
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class Membership:
    """``Feature in {a, b}`` for categorical features."""

    feature: Call
    values: tuple[Name, ...]
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class Raised:
    """``raised(flag)``: the current sub-behavior raised ``flag`` on the previous tick."""

    flag: Name
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class Constant:
    value: bool
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class Not:
    operand: "Expr"
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class And:
    operands: tuple["Expr", ...]
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class Or:
    operands: tuple["Expr", ...]
    span: Span = _span()


Expr = Union[FeatureTest, Comparison, Membership, Raised, Constant, Not, And, Or]


# ---- declarations -------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Range:
    low: NumberValue
    high: NumberValue
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class ParamType:
    """``target``, ``int [lo, hi]``, ``float [lo, hi]`` or ``bool``."""

    kind: str
    range: Range | None = None
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class Param:
    name: Name
    type: ParamType
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class FeatureType:
    """``boolean``, ``categorical {values}``, ``continuous [lo, hi]`` or ``angle``."""

    kind: str
    values: tuple[Name, ...] = ()
    range: Range | None = None
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class FlagSource:
    """``= raised(flag)``: a feature that reads a flag of the current sub-behavior."""

    flag: Name
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class AggregateSource:
    """``= any(expr) within N``: a controller feature computed over its subordinates."""

    function: Name
    argument: Expr
    window: NumberValue | None = None
    span: Span = _span()


FeatureSource = Union[FlagSource, AggregateSource]


@dataclass(frozen=True, slots=True)
class FormatDecl:
    """``format N;``: the version of the .hfa format a file is written in."""

    version: int
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class Import:
    path: str
    path_span: Span = _span()
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class WorldDecl:
    name: Name
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class AgentDecl:
    name: Name
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class FlagDecl:
    names: tuple[Name, ...]
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class Derivation:
    """``closest(cond)``, ``argmax(feature)`` ...: a controller target picked among subordinates."""

    function: Name
    argument: Expr
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class TargetDecl:
    name: Name
    derivation: Derivation | None = None
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class BehaviorDecl:
    name: Name
    params: tuple[Param, ...] = ()
    once: bool = False
    raises: tuple[Name, ...] = ()
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class FeatureDecl:
    name: Name
    params: tuple[Param, ...] = ()
    type: FeatureType | None = None
    source: FeatureSource | None = None
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class FeatureUse:
    """One column of an HFA's feature vector: ``[alias =] Feature(args)``."""

    call: Call
    alias: Name | None = None
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class FeaturesDecl:
    uses: tuple[FeatureUse, ...]
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class Binding:
    """What a state runs: a behavior or HFA call; ``direct`` marks a subordinate behavior."""

    call: Call
    direct: bool = False
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class StateDecl:
    name: Name
    binding: Binding
    start: bool = False
    raises: tuple[Name, ...] = ()
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class Rule:
    condition: Expr
    target: Name
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class AnyBlock:
    rules: tuple[Rule, ...]
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class RulesBlock:
    state: Name
    rules: tuple[Rule, ...]
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class StringLiteral:
    value: str
    span: Span = _span()


Literal = Union[StringLiteral, NumberValue, NameValue]


@dataclass(frozen=True, slots=True)
class ProvenanceEntry:
    key: Name
    values: tuple[Literal, ...]
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class Probability:
    state: Name
    probability: NumberValue
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class Leaf:
    distribution: tuple[Probability, ...]
    single: bool = False  # written ``-> S`` rather than ``-> {S: 1}``
    samples: int | None = None
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class Split:
    """``if feature <= threshold { left } else { right }`` (scikit-learn's convention)."""

    feature: Call
    threshold: NumberValue
    left: "TreeNode"
    right: "TreeNode"
    span: Span = _span()


TreeNode = Union[Split, Leaf]


@dataclass(frozen=True, slots=True)
class LearnedBlock:
    state: Name
    provenance: tuple[ProvenanceEntry, ...]
    tree: TreeNode
    span: Span = _span()


HfaItem = Union[FeaturesDecl, StateDecl, AnyBlock, RulesBlock, LearnedBlock]


@dataclass(frozen=True, slots=True)
class HfaDecl:
    name: Name
    params: tuple[Param, ...] = ()
    items: tuple[HfaItem, ...] = ()
    span: Span = _span()


ControllerItem = Union[FeatureDecl, TargetDecl, HfaDecl]


@dataclass(frozen=True, slots=True)
class ControllerDecl:
    name: Name
    subordinates: tuple[Name, ...]
    items: tuple[ControllerItem, ...] = ()
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class RootsDecl:
    count: int
    count_span: Span = _span()
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class CountDecl:
    """``agents N;`` or ``controllers N;``: a total the layout must add up to."""

    kind: str
    count: int
    count_span: Span = _span()
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class LevelDecl:
    level: int
    kind: Name
    runs: Call
    group: int | None = None
    level_span: Span = _span()
    group_span: Span = _span()
    span: Span = _span()


LayoutItem = Union[RootsDecl, CountDecl, LevelDecl]


@dataclass(frozen=True, slots=True)
class LayoutDecl:
    name: Name
    items: tuple[LayoutItem, ...] = ()
    span: Span = _span()


Item = Union[
    FormatDecl, Import, WorldDecl, AgentDecl, FlagDecl, TargetDecl, BehaviorDecl, FeatureDecl, HfaDecl,
    ControllerDecl, LayoutDecl,
]


@dataclass(frozen=True, slots=True)
class Comment:
    """A comment, kept so that ``hitab fmt`` can put it back."""

    text: str
    span: Span


@dataclass(frozen=True, slots=True)
class FileAst:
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
