"""A library compiled for the batched engine: every automaton an agent or a controller can run,
unfolded with its parameter bindings into flat integer and float tables.

The reference interpreter keeps one object per running automaton; the batched engine keeps, per
agent (and per controller unit), one integer per stack level naming a **node**, and one naming
its current state. A node is an HFA together with how each of its parameters is bound — to a
constant target or number, or to a parameter of the **root** the agent was started with (its
layout level's HFA, or what a controller directed). The same HFA bound two ways (``Goto`` to the
deposit and to the nearest box) is two nodes, so every feature column, behavior argument and
child of a node is known when the plan is built, except the root parameters, which are numbers
per agent (``params``).

Everything the kernels read is here: nodes, states, feature columns, rules as postfix code,
learned trees as flat node arrays with their leaves' distributions, controllers' features,
windows and directives, derived targets. Constructs the engine cannot run are refused with
:class:`~hitab_dsl.runtime.interpreter.RuntimeFault` naming them, before anything runs.

Target codes: the world's named targets are ``0 .. len(targets) - 1``; the agent with
run-local index ``i`` (a controller's derived target) is ``len(targets) + i``. Numbers are
themselves; booleans are 0 and 1. Flags are bits of an int64 mask, in ``library.flags`` order.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, NamedTuple

import numpy as np

from hitab_dsl.language import ast
from hitab_dsl.model import model as m
from hitab_dsl.runtime.interpreter import Program, RuntimeFault, top_bindings

# How an argument of a feature, behavior or child HFA is given.
ARG_TARGET = 0  # a constant target code
ARG_NUMBER = 1  # a constant number (booleans 0/1)
ARG_PARAM = 2  # the root's parameter number ``value``
ARG_DERIVED = 3  # directives only: derived target number ``value`` of the directing unit

# What a state runs.
KIND_BASIC = 0
KIND_CHILD = 1  # an HFA: the node below
KIND_DIRECT = 2  # controllers: a directive to every immediate subordinate

# Where a value of a feature vector comes from.
REF_SLOT = 0  # the agent's world feature slot ``ref`` (this tick)
REF_FLAG = 1  # bit ``ref`` of the flags the current state's behavior raised last tick (S2)
REF_LASTFLAG = 2  # bit ``ref`` of the flags the agent raised anywhere in its stack last tick
REF_CFEAT = 3  # feature ``ref`` of the controller unit's kind (this tick, H1)

# Condition code (postfix): op, a, b, f.
OP_CONST = 0  # push a
OP_RAISED = 1  # push bit a of the flags
OP_TEST = 2  # push x[a] != 0
OP_MEMBER = 3  # push int(x[a]) in the set of bits of b
OP_CMP = 4  # push x[a] <op b> f
OP_NOT = 5
OP_AND = 6  # pop a values, push all
OP_OR = 7  # pop a values, push any
CMP_CODES = {"<": 0, "<=": 1, ">": 2, ">=": 3, "==": 4, "!=": 5}

# Controller features (H1).
AGG_CODES = {"any": 0, "all": 1, "count": 2, "fraction": 3, "mean": 4, "min": 5, "max": 6}
SOURCE_AGGREGATE = 0
SOURCE_WORLD = 1

# Derived targets (H3).
DERIVE_CLOSEST = 0
DERIVE_ARGMAX = 1
DERIVE_ARGMIN = 2

SAMPLE = 0
ARGMAX = 1

#: Limits of what the engine compiles; beyond them it refuses (the reference still runs it).
MAX_DEPTH = 64
MAX_NODES = 200_000
MAX_FLAGS = 63
MAX_CATEGORIES = 63


@dataclass(frozen=True)
class Slot:
    """One world feature the agents read: a feature and how each argument is given."""

    feature: str
    arguments: tuple[tuple[int, float], ...]  # (ARG_*, value) per declared parameter
    kinds: tuple[str, ...]  # the parameters' kinds (target, int, float, bool)

    @property
    def constant(self) -> bool:
        return all(kind != ARG_PARAM for kind, _ in self.arguments)


@dataclass
class _Node:
    hfa: m.HfaDef
    key: tuple
    pattern: dict[str, tuple[int, float]]
    states: list[int] = field(default_factory=list)  # global state rows
    columns: list[tuple[int, int]] = field(default_factory=list)  # (REF_*, ref)
    any_rules: list[int] = field(default_factory=list)  # rule rows
    record_name: str = ""  # LevelRecord.hfa (a wrapper's is rebuilt per agent)
    wrapper: str | None = None  # the basic behavior of a directed-behavior wrapper


@dataclass
class _Tables:
    """Growing lists of rows; packed into arrays once the plan is complete."""

    nodes: list[_Node] = field(default_factory=list)
    states: list[list[int]] = field(default_factory=list)
    state_names: list[str] = field(default_factory=list)
    args: list[tuple[int, float]] = field(default_factory=list)
    columns: list[tuple[int, int]] = field(default_factory=list)
    rules: list[tuple[int, int, int]] = field(default_factory=list)  # code start, length, target
    code: list[tuple[int, int, int, float]] = field(default_factory=list)
    tree_nodes: list[tuple[int, int, int, int]] = field(default_factory=list)  # feat, left, right, leaf
    thresholds: list[float] = field(default_factory=list)
    leaf_values: list[float] = field(default_factory=list)
    leaf_cumulative: list[float] = field(default_factory=list)
    trees: list[tuple[int, int]] = field(default_factory=list)  # first tree node, states
    index: dict[tuple, int] = field(default_factory=dict)


# State row columns.
S_KIND, S_BEHAVIOR, S_CHILD, S_ONCE, S_BRAISES, S_RAISES, S_FLAG, S_RULES, S_NRULES, S_TREE, \
    S_ARGS, S_NARGS, S_NODE = range(13)
# Node row columns.
N_STATES, N_NSTATES, N_START, N_COLS, N_NCOLS, N_ANY, N_NANY = range(7)


@dataclass
class Level:
    """One controller level of a layout, as the kernels see it (top level first)."""

    number: int  # the layout's level number
    kind: str  # the controller
    units: int  # per run
    group: int  # subordinates per unit
    span: int  # agents below one unit
    features: list[m.FeatureDef]
    root: int  # node every unit starts with (H4)


@dataclass
class Plan:
    """Everything the kernels need, as arrays, plus the names to decode records with."""

    program: Program
    targets: tuple[str, ...]
    flags: tuple[str, ...]
    behaviors: tuple[str, ...]
    behavior_kinds: tuple[tuple[str, ...], ...]  # parameter kinds per behavior
    slots: tuple[Slot, ...]
    agents: int  # per run
    agent_root: int  # node the agents start with
    agent_root_kinds: tuple[str, ...]  # its parameters' kinds (root params)
    agent_params: np.ndarray  # (P,) the start root's parameter values
    agent_depth: int
    max_params: int
    max_behavior_args: int
    max_columns: int
    levels: list[Level]
    tables: tuple[np.ndarray, ...]
    controller: "ControllerTables"
    node_names: tuple[str, ...]
    node_wrappers: tuple[str | None, ...]
    node_param_kinds: tuple[tuple[tuple[str, str], ...], ...]  # (name, kind) per node param
    # Per node, how each parameter is given: (name, ARG_*, value, text of a constant).
    node_patterns: tuple[tuple[tuple[str, int, float, str], ...], ...]
    state_names: tuple[str, ...]
    controller_depth: int
    controller_max_params: int
    window_slots: int
    window_length: int
    uses_positions: bool
    world_controller_features: tuple[tuple[int, int, str], ...]  # (level, feature, name)
    draws_per_tick: int

    @property
    def constant_slots(self) -> np.ndarray:
        return np.array([i for i, s in enumerate(self.slots) if s.constant], dtype=np.int64)

    @property
    def dynamic_slots(self) -> np.ndarray:
        return np.array([i for i, s in enumerate(self.slots) if not s.constant], dtype=np.int64)

    @property
    def units(self) -> int:
        """Controller units per run."""
        return sum(level.units for level in self.levels)

    def digest(self) -> str:
        """A hash of everything the kernels run: every table and every name. Two plans with
        the same digest make the same runs from the same seeds in the same world (an
        experiment's results stay valid when unrelated parts of a library change)."""
        import hashlib

        h = hashlib.sha256()
        for array in (*self.tables, *self.controller, self.agent_params):
            h.update(str(array.shape).encode() + np.ascontiguousarray(array).tobytes())
        names = (self.targets, self.flags, self.behaviors, self.behavior_kinds, self.slots,
                 self.node_names, self.node_wrappers, self.node_patterns, self.state_names,
                 [(lv.number, lv.kind, lv.units, lv.group, lv.span, lv.root) for lv in
                  self.levels], self.agent_root, self.agent_depth, self.world_controller_features)
        h.update(repr(names).encode())
        h.update(repr(self.program.stack_depths()).encode())  # S9's block
        return h.hexdigest()


class _Builder:
    def __init__(self, program: Program):
        self.program = program
        lib = program.library
        self.library = lib
        self.t = _Tables()
        self.targets: list[str] = list(lib.targets)
        for controller in lib.controllers.values():
            for target in controller.targets.values():
                if target.derivation is None and target.name not in self.targets:
                    self.targets.append(target.name)
        self.flags = list(lib.flags)
        if len(self.flags) > MAX_FLAGS:
            raise RuntimeFault(f"the batched engine handles at most {MAX_FLAGS} flags; the "
                               f"library declares {len(self.flags)}")
        self.behaviors = list(lib.behaviors)
        self.slots: list[Slot] = []
        self.slot_index: dict[tuple, int] = {}
        # Controllers (layouts only): the kinds of the controller levels, top first, and the
        # agents' kind; directives, derived targets and what they need.
        self.layout_kinds: list[str] = []
        self.agent_kind: str | None = None
        self.directives: list[tuple[int, list[tuple[int, float]]]] = []
        self.derived_targets: list[tuple[int, list]] = []
        self.derived_index: dict[tuple, int] = {}
        self.uses_positions = False
        self.agent_root_params = 0
        self.controller_params = 0
        # How a constant reads in a directed behavior's wrapper name (``direct:Move(X=TA)``).
        self.text_of: dict[tuple[int, float], str] = {}

    # ---- vocabulary --------------------------------------------------------------------------

    def flag_mask(self, names) -> int:
        mask = 0
        for name in names:
            mask |= 1 << self.flags.index(name)
        return mask

    def target_code(self, name: str) -> int:
        plain = name.split(".")[-1]
        if plain not in self.targets:
            raise RuntimeFault(f"target `{name}` is not known to the batched engine")
        return self.targets.index(plain)

    def slot(self, feature: m.FeatureDef, arguments: tuple[tuple[int, float], ...]) -> int:
        key = (feature.name, arguments)
        if key not in self.slot_index:
            self.slot_index[key] = len(self.slots)
            self.slots.append(Slot(feature.name, arguments, tuple(p.kind for p in feature.params)))
        return self.slot_index[key]

    def constant(self, bound: m.Bound) -> tuple[int, float]:
        if bound.kind == "target":
            given = (ARG_TARGET, float(self.target_code(str(bound.value))))
            self.text_of.setdefault(given, str(bound.value).split(".")[-1])
        elif bound.kind == "literal":
            given = (ARG_NUMBER, float(bound.value))
            self.text_of.setdefault(given, str(bound.value))
        else:
            raise AssertionError(bound)
        return given

    def argument(self, bound: m.Bound, pattern: Mapping[str, tuple[int, float]],
                 where: str) -> tuple[int, float]:
        if bound.kind == "param":
            if bound.value not in pattern:
                raise RuntimeFault(f"{where}: parameter `{bound.value}` is not bound (a "
                                   "substitute must take the same parameter names)")
            return pattern[str(bound.value)]
        return self.constant(bound)

    # ---- nodes -------------------------------------------------------------------------------

    def node(self, name: str, pattern: dict[str, tuple[int, float]], controller: bool,
             level: int = -1, below: str | None = None) -> int:
        """The node of HFA ``name`` (through substitutes) bound by ``pattern``; built once."""
        code = self.program.compiled(name)
        hfa = code.hfa
        key = (hfa.qualified, tuple(sorted(pattern.items())), level)
        found = self.t.index.get(key)
        if found is not None:
            return found
        if len(self.t.nodes) >= MAX_NODES:
            raise RuntimeFault(f"unfolding `{hfa.qualified}` makes more than {MAX_NODES} "
                               "automaton instances; the batched engine cannot run it")
        node_id = len(self.t.nodes)
        node = _Node(hfa, key, dict(pattern), record_name=hfa.qualified)
        self.t.nodes.append(node)
        self.t.index[key] = node_id
        for column in hfa.columns:
            node.columns.append(self.column_ref(hfa, column, pattern, controller, level))
        node.any_rules = [self.rule(hfa, rule) for rule in hfa.any_rules]
        order = list(hfa.states)
        # A node's states are consecutive rows (the kernels index first row + state), so the
        # rows are taken before the children, which take rows of their own, are built.
        first = len(self.t.states)
        self.t.states.extend([[]] * len(order))
        self.t.state_names.extend(order)
        for i, state in enumerate(hfa.states.values()):
            self.t.states[first + i] = self.state(node_id, code, state, order, pattern,
                                                  controller, level, below)
            node.states.append(first + i)
        return node_id

    def wrapper(self, behavior: str, pattern: dict[str, tuple[int, float]]) -> int:
        """A one-state HFA running a directed basic behavior (the reference's wrapper)."""
        key = ("direct:" + behavior, tuple(sorted(pattern.items())), -1)
        found = self.t.index.get(key)
        if found is not None:
            return found
        definition = self.library.behaviors[behavior]
        state = m.StateDef("Run", behavior, "basic",
                           arguments={p.name: m.Bound("param", p.name) for p in
                                      definition.params},
                           start=True, raises=definition.raises, once=definition.once)
        hfa = m.HfaDef("direct:" + behavior, None, list(definition.params),
                       states={"Run": state}, start="Run")
        node_id = len(self.t.nodes)
        node = _Node(hfa, key, dict(pattern), record_name=hfa.qualified, wrapper=behavior)
        self.t.nodes.append(node)
        self.t.index[key] = node_id
        from hitab_dsl.runtime.interpreter import _Compiled

        self.t.states.append(self.state(node_id, _Compiled(hfa, {}, ["Run"]), state, ["Run"],
                                        pattern, False, -1, None))
        self.t.state_names.append("Run")
        node.states.append(len(self.t.states) - 1)
        return node_id

    def column_ref(self, hfa: m.HfaDef, column: m.Column, pattern, controller: bool,
                   level: int) -> tuple[int, int]:
        if controller:
            kind = hfa.scope
            assert kind is not None
            names = list(self.library.controllers[kind].features)
            return (REF_CFEAT, names.index(column.feature.split(".")[-1]))
        feature = self.library.features[column.feature]
        if feature.source == "flag":
            return (REF_FLAG, self.flags.index(feature.flag or ""))
        arguments = tuple(self.argument(column.arguments[p.name], pattern,
                                        f"feature `{column.key}` of `{hfa.qualified}`")
                          for p in feature.params)
        return (REF_SLOT, self.slot(feature, arguments))

    def state(self, node_id: int, code, state: m.StateDef, order: list[str], pattern,
              controller: bool, level: int, below: str | None) -> list[int]:
        """The row of one state (S_* columns); builds what it runs."""
        hfa = code.hfa
        row = [0] * 13
        row[S_NODE] = node_id
        row[S_RAISES] = self.flag_mask(state.raises)
        row[S_FLAG] = int(state.is_flag_state)
        row[S_ONCE] = int(state.once)
        row[S_CHILD] = -1
        row[S_BEHAVIOR] = -1
        where = f"state `{state.name}` of `{hfa.qualified}`"
        if state.behavior_kind == "basic":
            if controller:
                raise RuntimeFault(f"{where}: a controller state runs a basic behavior")
            behavior = self.library.behaviors[state.behavior]
            row[S_KIND] = KIND_BASIC
            row[S_BEHAVIOR] = self.behaviors.index(state.behavior)
            row[S_BRAISES] = self.flag_mask(behavior.raises)
            row[S_ARGS] = len(self.t.args)
            row[S_NARGS] = len(behavior.params)
            for p in behavior.params:
                self.t.args.append(self.argument(state.arguments[p.name], pattern, where))
        elif state.behavior_kind == "hfa":
            row[S_KIND] = KIND_CHILD
            if controller:  # a controller's own HFA: a target may be a derived one (H3)
                owner = self.library.controllers[self.layout_kinds[level]]
                child_pattern = {k: self.directive_argument(b, pattern, owner, level, where)
                                 for k, b in state.arguments.items()}
            else:
                child_pattern = {k: self.argument(b, pattern, where)
                                 for k, b in state.arguments.items()}
            row[S_CHILD] = self.node(state.behavior, child_pattern, controller, level, below)
        else:
            if not controller:
                raise RuntimeFault(f"{where} directs subordinates, but runs on an agent")
            row[S_KIND] = KIND_DIRECT
            row[S_CHILD] = self.directive(state, pattern, level, below, where)
        rules = hfa.rules.get(state.name, [])
        row[S_RULES] = len(self.t.rules)
        row[S_NRULES] = len(rules)
        # Rules are appended contiguously for this state (the any block's are the node's).
        for rule in rules:
            self.rule(hfa, rule)
        tree = code.trees.get(state.name)
        row[S_TREE] = self.tree(tree, len(order)) if tree is not None else -1
        return row

    # ---- rules and conditions ----------------------------------------------------------------

    def rule(self, hfa: m.HfaDef, rule: m.RuleDef) -> int:
        """A rule over the HFA's feature vector: its condition's code and its target state."""
        start = len(self.t.code)
        self.condition(rule.condition, lambda call: self.hfa_column(hfa, call))
        order = list(hfa.states)
        self.t.rules.append((start, len(self.t.code) - start, order.index(rule.target)))
        return len(self.t.rules) - 1

    @staticmethod
    def hfa_column(hfa: m.HfaDef, call: ast.Call) -> tuple[int, m.Column]:
        column = m.column_of(hfa, call)
        assert column is not None  # resolved when the library loaded
        return column.index, column

    def condition(self, expr: ast.Expr, locate) -> None:
        """Append ``expr`` as postfix code; ``locate(call)`` gives (x index, Column-like)."""
        code = self.t.code
        if isinstance(expr, (ast.Or, ast.And)):
            for operand in expr.operands:
                self.condition(operand, locate)
            code.append((OP_OR if isinstance(expr, ast.Or) else OP_AND, len(expr.operands), 0,
                         0.0))
            return
        if isinstance(expr, ast.Not):
            self.condition(expr.operand, locate)
            code.append((OP_NOT, 0, 0, 0.0))
            return
        if isinstance(expr, ast.Constant):
            code.append((OP_CONST, int(expr.value), 0, 0.0))
            return
        if isinstance(expr, ast.Raised):
            code.append((OP_RAISED, self.flags.index(expr.flag.text), 0, 0.0))
            return
        index, column = locate(expr.feature)  # type: ignore[union-attr]
        if isinstance(expr, ast.FeatureTest):
            code.append((OP_TEST, index, 0, 0.0))
            return
        if isinstance(expr, ast.Membership):
            mask = 0
            for value in expr.values:
                position = column.values.index(value.text)
                if position >= MAX_CATEGORIES:
                    raise RuntimeFault(f"the batched engine tests at most {MAX_CATEGORIES} "
                                       "categorical values")
                mask |= 1 << position
            code.append((OP_MEMBER, index, mask, 0.0))
            return
        assert isinstance(expr, ast.Comparison)
        from hitab_dsl.runtime.interpreter import _operand

        code.append((OP_CMP, index, CMP_CODES[expr.operator], _operand(expr.value, column)))

    # ---- trees ---------------------------------------------------------------------------------

    def tree(self, arrays, states: int) -> int:
        first = len(self.t.tree_nodes)
        for i in range(arrays.node_count):
            leaf = -1
            if arrays.left[i] == -1:
                leaf = len(self.t.leaf_values)
                self.t.leaf_values.extend(float(v) for v in arrays.value[i])
                # S9 uses numpy's cumulative sum of the row: the same numbers, computed once.
                self.t.leaf_cumulative.extend(float(v) for v in np.cumsum(arrays.value[i]))
            left = int(arrays.left[i]) + first if arrays.left[i] >= 0 else -1
            right = int(arrays.right[i]) + first if arrays.right[i] >= 0 else -1
            self.t.tree_nodes.append((int(arrays.feature[i]), left, right, leaf))
            self.t.thresholds.append(float(arrays.threshold[i]))
        self.t.trees.append((first, states))
        return len(self.t.trees) - 1

    # ---- controllers ---------------------------------------------------------------------------

    def directive(self, state: m.StateDef, pattern, level: int, below: str | None,
                  where: str) -> int:
        """A direct state at layout-level index ``level``: what the level below starts, and how
        each of its parameters is given (constant, the unit's parameter, or derived, H3)."""
        assert below is not None
        directed = state.directs.get(below)
        if directed is None:
            raise RuntimeFault(f"{where}: subordinates of kind `{below}` have no "
                               f"`{state.behavior}`")
        hfa = self.library.controllers[self.layout_kinds[level]]
        arguments: list[tuple[int, float]] = []
        sub_pattern: dict[str, tuple[int, float]] = {}
        dynamic = 0
        for name, bound in state.arguments.items():
            given = self.directive_argument(bound, pattern, hfa, level, where)
            if given[0] in (ARG_PARAM, ARG_DERIVED):
                sub_pattern[name] = (ARG_PARAM, float(dynamic))
                arguments.append(given)
                dynamic += 1
            else:
                sub_pattern[name] = given
        agents_below = level == len(self.layout_kinds) - 1
        if agents_below:
            if directed in self.library.behaviors:
                root = self.wrapper(directed, sub_pattern)
            else:
                root = self.node(directed, sub_pattern, False)
            self.agent_root_params = max(self.agent_root_params, dynamic)
        else:
            root = self.node(directed, sub_pattern, True, level + 1,
                             self.layout_kinds[level + 2] if level + 2 < len(self.layout_kinds)
                             else self.agent_kind)
            self.controller_params = max(self.controller_params, dynamic)
        self.directives.append((root, arguments))
        return len(self.directives) - 1

    def directive_argument(self, bound: m.Bound, pattern, controller: m.ControllerDef,
                           level: int, where: str) -> tuple[int, float]:
        if bound.kind == "param":
            return self.argument(bound, pattern, where)
        if bound.kind == "target" and "." in str(bound.value):
            name = str(bound.value).split(".")[-1]
            target = controller.targets.get(name)
            if target is not None and target.derivation is not None:
                return (ARG_DERIVED, float(self.derived(target, level)))
            return (ARG_TARGET, float(self.target_code(name)))
        return self.constant(bound)

    def derived(self, target: m.TargetDef, level: int) -> int:
        key = (target.qualified, level)
        if key in self.derived_index:
            return self.derived_index[key]
        assert target.argument is not None
        agents_below = level == len(self.layout_kinds) - 1
        derivation = {"closest": DERIVE_CLOSEST, "argmax": DERIVE_ARGMAX,
                      "argmin": DERIVE_ARGMIN}[target.derivation or ""]
        if derivation == DERIVE_CLOSEST and not agents_below:
            raise RuntimeFault(f"derived target `{target.qualified}`: `closest` over subordinate "
                               "controllers is not supported (they have no position)")
        # The argument, compiled for each level from the one below this unit down to the
        # agents (argmax/argmin descend level by level, H3).
        chain = []
        for below in range(level + 1, len(self.layout_kinds) + 1):
            chain.append(self.subordinate_expression(target.argument, below))
            if derivation == DERIVE_CLOSEST:
                break
        if derivation == DERIVE_CLOSEST:
            self.uses_positions = True
        self.derived_targets.append((derivation, chain))
        self.derived_index[key] = len(self.derived_targets) - 1
        return self.derived_index[key]

    def subordinate_expression(self, expr: ast.Expr, below: int) -> tuple[int, int, list]:
        """``expr`` (an aggregate's or a derived target's argument) evaluated on a subordinate
        at layout-level index ``below`` (``len(levels)``: the agents). Returns (code start,
        code length, refs): refs say where each x value of the code comes from."""
        refs: list[tuple[int, int]] = []

        def locate(call: ast.Call):
            name = call.name.text
            if below == len(self.layout_kinds):
                feature = self.library.features.get(name)
                if feature is None:
                    raise RuntimeFault(f"the agents have no feature `{name}`")
                if feature.source == "flag":
                    ref = (REF_LASTFLAG, self.flags.index(feature.flag or ""))
                else:
                    from hitab_dsl.runtime.hierarchy import _argument_value

                    values = [_argument_value(a) for a in call.arguments]
                    arguments = tuple(
                        (ARG_TARGET, float(self.target_code(str(v)))) if p.kind == "target"
                        else (ARG_NUMBER, float(v)) for p, v in zip(feature.params, values))
                    ref = (REF_SLOT, self.slot(feature, arguments))
                column = m.Column(0, feature.qualified, {}, None, feature.kind, feature.values)
            else:
                controller = self.library.controllers[self.layout_kinds[below]]
                feature = controller.features.get(name)
                if feature is None:
                    raise RuntimeFault(f"controller `{controller.name}` has no feature `{name}`")
                ref = (REF_CFEAT, list(controller.features).index(name))
                column = m.Column(0, feature.qualified, {}, None, feature.kind, feature.values)
            if ref not in refs:
                refs.append(ref)
            return refs.index(ref), column

        start = len(self.t.code)
        self.condition(expr, locate)
        return (start, len(self.t.code) - start, refs)


def build_plan(program: Program, agents: int, *, hfa: str | None = None,
               arguments: Mapping[str, str | float | bool] | None = None,
               layout: str | None = None, runs: Mapping[int, str] | None = None,
               leaves: str = "sample") -> Plan:
    """Compile ``hfa`` (every agent runs it, with ``arguments``) or ``layout`` (controllers over
    the agents; ``runs`` overrides what a controller level runs, H4) for worlds of ``agents``
    agents."""
    if (hfa is None) == (layout is None):
        raise ValueError("give exactly one of hfa and layout")
    b = _Builder(program)
    lib = program.library
    levels: list[Level] = []
    level_roots: list[int] = []
    if hfa is not None:
        top = lib.hfa(hfa)
        if top.scope is not None:
            raise RuntimeFault(f"`{top.qualified}` is a controller HFA; run it with a layout")
        bound = top_bindings(program, top, arguments or {})
        pattern = {name: b.constant(value) for name, value in bound.items()}
        agent_root = b.node(top.qualified, pattern, False)
    else:
        from hitab_dsl.runtime.hierarchy import checked_runs

        if layout not in lib.layouts:
            from hitab_dsl.diagnostics import did_you_mean

            hint = did_you_mean(str(layout), lib.layouts)
            raise RuntimeFault(f"no layout `{layout}`" + (f"; {hint}" if hint else ""))
        definition = lib.layouts[layout]
        if definition.agents != agents:
            raise RuntimeFault(f"layout `{layout}` has {definition.agents} agents but the world "
                               f"has {agents}")
        chosen = {level.level: level.runs for level in definition.levels[:-1]}
        for number, name in (runs or {}).items():
            chosen[number] = checked_runs(lib, definition, number, name)
        b.layout_kinds = [level.kind for level in definition.levels[:-1]]
        b.agent_kind = definition.levels[-1].kind
        agent_level = definition.levels[-1]
        pattern = {name: b.constant(value) for name, value in agent_level.arguments.items()}
        agent_root = b.node(agent_level.runs, pattern, False)
        units = definition.roots
        spans = []
        span = agents
        for level in definition.levels[:-1]:
            spans.append(span // units if units else 0)
            units *= level.group or 1
        units = definition.roots
        for index, level in enumerate(definition.levels[:-1]):
            controller = lib.controllers[level.kind]
            below = (definition.levels[index + 1].kind)
            root_pattern = {name: b.constant(value) for name, value in level.arguments.items()}
            root = b.node(chosen[level.level], root_pattern, True, index, below)
            levels.append(Level(level.level, level.kind, units, level.group or 1, spans[index],
                                list(controller.features.values()), root))
            level_roots.append(root)
            units *= level.group or 1
    return _pack(b, program, agents, agent_root, levels, leaves)


def _pack(b: _Builder, program: Program, agents: int, agent_root: int, levels: list[Level],
          leaves: str) -> Plan:
    t = b.t
    lib = program.library
    # Stack depths: the longest chain of child nodes from a root.
    depth_of: dict[int, int] = {}

    def depth(node_id: int, seen: tuple[int, ...] = ()) -> int:
        if node_id in depth_of:
            return depth_of[node_id]
        if len(seen) > MAX_DEPTH:
            raise RuntimeFault(f"automata nested deeper than {MAX_DEPTH} levels; the batched "
                               "engine cannot run them")
        deepest = 1
        for row in t.nodes[node_id].states:
            state = t.states[row]
            if state[S_KIND] == KIND_CHILD:
                deepest = max(deepest, 1 + depth(state[S_CHILD], seen + (node_id,)))
        depth_of[node_id] = deepest
        return deepest

    agent_roots = [agent_root] + [root for root, _ in b.directives if not _is_controller(b, root)]
    controller_roots = [level.root for level in levels] + [root for root, _ in b.directives
                                                           if _is_controller(b, root)]
    agent_depth = max(depth(r) for r in agent_roots)
    controller_depth = max((depth(r) for r in controller_roots), default=1)

    # Controller features add condition code: compile them before the code is packed.
    controller = _pack_controllers(b, levels)
    nodes = np.zeros((len(t.nodes), 7), dtype=np.int64)
    columns: list[tuple[int, int]] = []
    rules_any: list[int] = []
    for i, node in enumerate(t.nodes):
        start_name = node.hfa.start or next(iter(node.hfa.states))
        nodes[i] = (node.states[0], len(node.states), list(node.hfa.states).index(start_name),
                    len(columns), len(node.columns), 0, 0)
        columns.extend(node.columns)
        if node.any_rules:
            # Any-block rules were appended before the states' rules, contiguously.
            nodes[i, N_ANY] = node.any_rules[0]
            nodes[i, N_NANY] = len(node.any_rules)
    states = np.array(t.states, dtype=np.int64).reshape(-1, 13)
    args = np.array(t.args, dtype=np.float64).reshape(-1, 2)
    cols = np.array(columns, dtype=np.int64).reshape(-1, 2)
    rules = np.array(t.rules, dtype=np.int64).reshape(-1, 3)
    code_i = np.array([c[:3] for c in t.code], dtype=np.int64).reshape(-1, 3)
    code_f = np.array([c[3] for c in t.code], dtype=np.float64)
    tree_nodes = np.array(t.tree_nodes, dtype=np.int64).reshape(-1, 4)
    thresholds = np.array(t.thresholds, dtype=np.float64)
    trees = np.array(t.trees, dtype=np.int64).reshape(-1, 2)
    leaf_values = np.array(t.leaf_values, dtype=np.float64)
    leaf_cumulative = np.array(t.leaf_cumulative, dtype=np.float64)
    tables = (nodes, states, args, cols, rules, code_i, code_f, tree_nodes, thresholds, trees,
              leaf_values, leaf_cumulative)

    root_node = t.nodes[agent_root]
    root_kinds = tuple(p.kind for p in root_node.hfa.params)
    max_params = max([b.agent_root_params, 1])
    agent_params = np.zeros(max_params)
    draws = agents * agent_depth + sum(level.units for level in levels) * controller_depth
    return Plan(
        program=program, targets=tuple(b.targets), flags=tuple(b.flags),
        behaviors=tuple(b.behaviors),
        behavior_kinds=tuple(tuple(p.kind for p in lib.behaviors[n].params) for n in b.behaviors),
        slots=tuple(b.slots), agents=agents, agent_root=agent_root,
        agent_root_kinds=root_kinds, agent_params=agent_params, agent_depth=agent_depth,
        max_params=max_params,
        max_behavior_args=max([len(x.params) for x in lib.behaviors.values()] + [1]),
        max_columns=max([len(n.columns) for n in t.nodes] + [1]),
        levels=levels, tables=tables, controller=controller,
        node_names=tuple(n.record_name for n in t.nodes),
        node_wrappers=tuple(n.wrapper for n in t.nodes),
        node_param_kinds=tuple(tuple((p.name, p.kind) for p in n.hfa.params) for n in t.nodes),
        node_patterns=tuple(tuple((name, kind, value, b.text_of.get((kind, value), ""))
                                  for name, (kind, value) in n.pattern.items())
                            for n in t.nodes),
        state_names=tuple(t.state_names), controller_depth=controller_depth,
        controller_max_params=max(b.controller_params, 1),
        window_slots=max([sum(1 for f in level.features if f.window) for level in levels]
                         + [1]),
        window_length=max([f.window or 1 for level in levels for f in level.features] + [1]),
        uses_positions=b.uses_positions,
        world_controller_features=tuple(
            (li, fi, f.name) for li, level in enumerate(levels)
            for fi, f in enumerate(level.features) if f.source != "aggregate"),
        draws_per_tick=max(draws, 1),
    )


def _is_controller(b: _Builder, node_id: int) -> bool:
    return b.t.nodes[node_id].hfa.scope is not None


class ControllerTables(NamedTuple):
    """The controllers' part of a plan (rows as _pack_controllers describes them)."""

    features: np.ndarray  # (level, feature) rows
    feature_offsets: np.ndarray  # first feature row of each level
    refs: np.ndarray  # where an aggregate's or derived target's x values come from
    derived: np.ndarray  # derived targets: derivation, first chain row, chain rows
    chains: np.ndarray  # per level below: code start, length, refs start, refs count
    directives: np.ndarray  # root node, first argument, arguments
    directive_args: np.ndarray  # (ARG_*, value)


def _pack_controllers(b: _Builder, levels: list[Level]) -> ControllerTables:
    """Controller features, windows, directives and derived targets as arrays.

    Features, per level: one row per (level, feature): source, aggregate, code start, code
    length, refs start, refs count, window slot (-1 none), window length, is-condition.
    """
    feature_rows: list[list[int]] = []
    refs: list[tuple[int, int]] = []
    for li, level in enumerate(levels):
        window = 0
        for feature in level.features:
            row = [SOURCE_WORLD, 0, 0, 0, 0, 0, -1, 0, 0]
            if feature.source == "aggregate":
                assert feature.argument is not None and feature.aggregate is not None
                start, length, used = b.subordinate_expression(feature.argument, li + 1)
                row = [SOURCE_AGGREGATE, AGG_CODES[feature.aggregate], start, length,
                       len(refs), len(used), -1, 0,
                       int(feature.aggregate in m.CONDITION_AGGREGATES)]
                refs.extend(used)
                if feature.window is not None:
                    row[6], row[7] = window, feature.window
                    window += 1
            feature_rows.append(row)
    # Derived targets: (derivation, chain start, chain length); chain rows: code start, length,
    # refs start, refs count.
    derived_rows: list[list[int]] = []
    chain_rows: list[list[int]] = []
    for derivation, chain in b.derived_targets:
        derived_rows.append([derivation, len(chain_rows), len(chain)])
        for start, length, used in chain:
            chain_rows.append([start, length, len(refs), len(used)])
            refs.extend(used)
    # Directives: root node, first argument row, argument count.
    directive_rows: list[list[int]] = []
    directive_args: list[tuple[int, float]] = []
    for root, arguments in b.directives:
        directive_rows.append([root, len(directive_args), len(arguments)])
        directive_args.extend(arguments)
    offsets = np.cumsum([0] + [len(level.features) for level in levels])
    return ControllerTables(np.array(feature_rows, dtype=np.int64).reshape(-1, 9),
                            offsets.astype(np.int64),
                            np.array(refs, dtype=np.int64).reshape(-1, 2),
                            np.array(derived_rows, dtype=np.int64).reshape(-1, 3),
                            np.array(chain_rows, dtype=np.int64).reshape(-1, 4),
                            np.array(directive_rows, dtype=np.int64).reshape(-1, 3),
                            np.array(directive_args, dtype=np.float64).reshape(-1, 2))
