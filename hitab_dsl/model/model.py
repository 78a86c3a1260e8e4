"""The resolved semantic model of a behavior library.

Everything here has been looked up: a state knows which behavior or HFA it runs and how each
parameter is bound, an HFA knows its feature columns in order, a layout knows its kinds. Defs
keep ``path`` and ``span`` so that later stages (training, runtime) can point into the source.
Conditions stay as AST expressions; :func:`column_of` maps their feature calls to columns.

Qualified names: a top-level HFA or behavior is ``Name``; an HFA, feature or target of a
controller is ``Controller.Name``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from hitab_dsl.diagnostics import NOWHERE, Diagnostic, Span
from hitab_dsl.language import ast

BUILTIN_FLAGS = ("done", "failed")
AGGREGATES = ("any", "all", "count", "fraction", "mean", "min", "max")
CONDITION_AGGREGATES = ("any", "all", "count", "fraction")
DERIVATIONS = ("closest", "argmax", "argmin")


@dataclass
class ParamDef:
    name: str
    kind: str  # "target" | "int" | "float" | "bool"
    low: float | None = None
    high: float | None = None
    span: Span = NOWHERE

    def signature(self) -> str:
        text = f"{self.name}: {self.kind}"
        if self.low is not None:
            text += f" [{_num(self.low)}, {_num(self.high)}]"
        return text


@dataclass
class FlagDef:
    name: str
    path: str = ""
    span: Span = NOWHERE
    builtin: bool = False


@dataclass
class TargetDef:
    name: str
    scope: str | None  # controller name, or None at top level
    path: str = ""
    span: Span = NOWHERE
    derivation: str | None = None  # "closest" | "argmax" | "argmin"
    argument: ast.Expr | None = None

    @property
    def qualified(self) -> str:
        return f"{self.scope}.{self.name}" if self.scope else self.name


@dataclass
class BehaviorDef:
    """A basic behavior a world implements."""

    name: str
    params: list[ParamDef]
    once: bool = False
    raises: tuple[str, ...] = ()
    path: str = ""
    span: Span = NOWHERE


@dataclass
class FeatureDef:
    name: str
    params: list[ParamDef]
    kind: str  # "boolean" | "categorical" | "continuous" | "angle"
    values: tuple[str, ...] = ()
    low: float | None = None
    high: float | None = None
    scope: str | None = None
    source: str = "world"  # "world" | "flag" | "aggregate"
    flag: str | None = None
    aggregate: str | None = None
    argument: ast.Expr | None = None
    window: int | None = None
    path: str = ""
    span: Span = NOWHERE

    @property
    def qualified(self) -> str:
        return f"{self.scope}.{self.name}" if self.scope else self.name


@dataclass
class Bound:
    """How one parameter of a called behavior/feature/HFA is bound."""

    kind: str  # "target" | "param" | "literal"
    value: str | float | bool
    span: Span = NOWHERE

    def text(self) -> str:
        """The binding as written: a target's plain name (``ClosestAttachedAgent``, not
        ``ForageL1.ClosestAttachedAgent``), a parameter name, or the literal."""
        if self.kind == "literal":
            if isinstance(self.value, bool):
                return "true" if self.value else "false"
            return _num(float(self.value))
        return str(self.value).split(".")[-1]


@dataclass
class Column:
    """One entry of an HFA's feature vector."""

    index: int
    feature: str  # qualified feature name
    arguments: dict[str, Bound]
    alias: str | None
    kind: str
    values: tuple[str, ...] = ()
    span: Span = NOWHERE

    @property
    def key(self) -> str:
        """The column's name in traces and bundles: the alias, or ``Feature(arg, ...)``."""
        if self.alias:
            return self.alias
        return call_text(self.feature.split(".")[-1], self.arguments)


@dataclass
class StateDef:
    name: str
    behavior: str  # qualified name of the basic behavior or HFA it runs; plain for "direct"
    behavior_kind: str  # "basic" | "hfa" (own or top-level) | "direct" (subordinates')
    arguments: dict[str, Bound] = field(default_factory=dict)
    # For "direct": what each subordinate kind runs, by kind (``{"ForageL1":
    # "ForageL1.ControlForage", "ForageLN": "ForageLN.ControlForage"}``).
    directs: dict[str, str] = field(default_factory=dict)
    start: bool = False
    raises: tuple[str, ...] = ()  # flags raised on entry: from the behavior or the state
    once: bool = False
    span: Span = NOWHERE

    @property
    def is_flag_state(self) -> bool:
        return bool(self.raises)


@dataclass
class RuleDef:
    condition: ast.Expr
    target: str
    span: Span = NOWHERE


@dataclass
class LearnedTree:
    provenance: dict[str, list[str | float]]
    root: ast.TreeNode
    span: Span = NOWHERE


@dataclass
class HfaDef:
    name: str
    scope: str | None
    params: list[ParamDef]
    columns: list[Column] = field(default_factory=list)
    states: dict[str, StateDef] = field(default_factory=dict)
    start: str | None = None
    any_rules: list[RuleDef] = field(default_factory=list)
    rules: dict[str, list[RuleDef]] = field(default_factory=dict)
    learned: dict[str, LearnedTree] = field(default_factory=dict)
    # States written `from S learned;`: their transitions are still to be learned.
    awaiting: set[str] = field(default_factory=set)
    path: str = ""
    span: Span = NOWHERE
    # The library it belongs to, so a notebook can draw it; set when the library is resolved.
    library: "Library | None" = field(default=None, repr=False, compare=False)

    @property
    def qualified(self) -> str:
        return f"{self.scope}.{self.name}" if self.scope else self.name

    # Jupyter shows an HFA as its state-machine diagram.
    def _repr_svg_(self) -> str | None:
        if self.library is None:
            return None
        from hitab_dsl.viz.render import hfa_svg
        return hfa_svg(self.library, self.qualified)

    @property
    def flags(self) -> tuple[str, ...]:
        """Flags this HFA can raise for its parent: those of its flag states."""
        seen: dict[str, None] = {}
        for state in self.states.values():
            for flag in state.raises:
                seen[flag] = None
        return tuple(seen)


@dataclass
class AgentKindDef:
    name: str
    path: str = ""
    span: Span = NOWHERE


@dataclass
class ControllerDef:
    name: str
    subordinates: tuple[str, ...]
    features: dict[str, FeatureDef] = field(default_factory=dict)
    targets: dict[str, TargetDef] = field(default_factory=dict)
    hfas: dict[str, HfaDef] = field(default_factory=dict)
    path: str = ""
    span: Span = NOWHERE


@dataclass
class LevelDef:
    level: int
    kind: str
    runs: str  # qualified name of the behavior units of this level perform when not directed
    arguments: dict[str, Bound] = field(default_factory=dict)
    group: int | None = None
    span: Span = NOWHERE


@dataclass
class LayoutDef:
    name: str
    roots: int
    levels: list[LevelDef]  # top level first
    declared_agents: int | None = None
    declared_controllers: int | None = None
    path: str = ""
    span: Span = NOWHERE

    def units_per_level(self) -> dict[int, int]:
        """How many units run at each level: roots at the top, times each group size below."""
        counts: dict[int, int] = {}
        units = self.roots
        for level in self.levels:
            counts[level.level] = units
            units *= level.group or 1
        return counts

    @property
    def agents(self) -> int:
        return self.units_per_level().get(0, 0)

    @property
    def controllers(self) -> int:
        return sum(n for level, n in self.units_per_level().items() if level > 0)


@dataclass
class Library:
    """A checked library: definitions by namespace, plus every diagnostic of the load."""

    files: dict[str, str]  # path -> normalized text
    world: str | None = None
    flags: dict[str, FlagDef] = field(default_factory=dict)
    targets: dict[str, TargetDef] = field(default_factory=dict)
    behaviors: dict[str, BehaviorDef] = field(default_factory=dict)
    features: dict[str, FeatureDef] = field(default_factory=dict)
    hfas: dict[str, HfaDef] = field(default_factory=dict)
    agents: dict[str, AgentKindDef] = field(default_factory=dict)
    controllers: dict[str, ControllerDef] = field(default_factory=dict)
    layouts: dict[str, LayoutDef] = field(default_factory=dict)
    diagnostics: list[Diagnostic] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not any(d.is_error for d in self.diagnostics)

    @property
    def errors(self) -> list[Diagnostic]:
        return [d for d in self.diagnostics if d.is_error]

    @property
    def warnings(self) -> list[Diagnostic]:
        return [d for d in self.diagnostics if not d.is_error]

    def all_hfas(self) -> dict[str, HfaDef]:
        """Every HFA by qualified name: top-level ones, then each controller's."""
        out = dict(self.hfas)
        for controller in self.controllers.values():
            for hfa in controller.hfas.values():
                out[hfa.qualified] = hfa
        return out

    def hfa(self, name: str) -> HfaDef:
        """Look an HFA up by qualified name (``Goto``, ``ForageL1.ControlForage``) or a unique
        plain name; raises KeyError with close matches."""
        every = self.all_hfas()
        if name in every:
            return every[name]
        plain = [h for h in every.values() if h.name == name]
        if len(plain) == 1:
            return plain[0]
        from hitab_dsl.diagnostics import did_you_mean
        if len(plain) > 1:
            raise KeyError(f"`{name}` is ambiguous: " + ", ".join(sorted(h.qualified for h in plain)))
        hint = did_you_mean(name, every)
        raise KeyError(f"no HFA `{name}` in the library" + (f"; {hint}" if hint else ""))

    # Jupyter shows a library as the diagram of its uses-graph.
    def _repr_svg_(self) -> str | None:
        from hitab_dsl.viz.render import library_svg
        return library_svg(self)

    def __repr__(self) -> str:
        return (f"<Library {len(self.files)} files, {len(self.all_hfas())} HFAs, "
                f"{len(self.controllers)} controllers, {len(self.layouts)} layouts, "
                f"{len(self.errors)} errors, {len(self.warnings)} warnings>")


def call_text(name: str, arguments: dict[str, Bound]) -> str:
    if not arguments:
        return name
    return f"{name}(" + ", ".join(b.text() for b in arguments.values()) + ")"


def column_of(hfa: HfaDef, call: ast.Call) -> Column | None:
    """The column a condition's feature reference names: an alias, a feature name that occurs
    once in the feature list, or the full call with the same arguments."""
    name = call.name.text
    if not call.has_parentheses:
        for column in hfa.columns:
            if column.alias == name:
                return column
        matches = [c for c in hfa.columns if c.feature.split(".")[-1] == name]
        if len(matches) == 1 and (not matches[0].arguments or True):
            return matches[0]
        return None
    written = [_argument_text(a) for a in call.arguments]
    for column in hfa.columns:
        if column.feature.split(".")[-1] != name:
            continue
        values = [b.text() for b in column.arguments.values()]
        if values == written:
            return column
        keyed = {k: b.text() for k, b in column.arguments.items()}
        if all(a.keyword is not None for a in call.arguments) and keyed == {
                a.keyword.text: _argument_text(a) for a in call.arguments if a.keyword}:
            return column
    return None


def _argument_text(argument: ast.Argument) -> str:
    value = argument.value
    if isinstance(value, ast.NumberValue):
        return _num(value.value)
    if isinstance(value, ast.Constant):
        return "true" if value.value else "false"
    return value.name.text


def _num(value: float | None) -> str:
    if value is None:
        return ""
    if float(value).is_integer() and abs(value) < 1e15:
        return str(int(value))
    return repr(float(value))
