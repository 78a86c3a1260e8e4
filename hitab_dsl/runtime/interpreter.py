"""The reference interpreter: HFAs run exactly as docs/semantics.md says, one agent at a time.

Plain on purpose — it is the oracle the batched engine is checked against. Rule numbers in the
comments (S1, S2, ...) are those of docs/semantics.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Mapping

import numpy as np

from hitab_dsl.language import ast
from hitab_dsl.learning.trees import TreeArrays, from_ast
from hitab_dsl.model import model as m
from hitab_dsl.runtime.protocol import Arguments, World

SAMPLE = "sample"
ARGMAX = "argmax"
# How sampled leaves get their numbers (S9): one block per tick, a number per agent per stack
# level (the default, and the batched engine's), or one draw per consulted tree in turn.
BLOCK = "block"
SEQUENCE = "sequence"


class RuntimeFault(RuntimeError):
    """The library cannot run as asked (e.g. a controller HFA on an agent); says where."""


# ---- records ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class LevelRecord:
    """One level of an agent's automaton stack after a tick's decisions."""

    hfa: str  # qualified name
    state: str
    features: tuple[float, ...]  # the HFA's columns as evaluated this tick (S2)
    entered: bool  # the state was entered this tick (S4)


@dataclass(frozen=True)
class AgentRecord:
    agent: int
    levels: tuple[LevelRecord, ...]  # top first
    behavior: str | None  # the basic behavior performed (None: a once behavior already done)
    arguments: Arguments
    flags: tuple[str, ...]  # flags raised anywhere in the stack this tick, sorted

    @property
    def states(self) -> tuple[str, ...]:
        """The stack from top to leaf, e.g. ``("Fetch", "Haul", "Ahead")``."""
        return tuple(level.state for level in self.levels)


@dataclass(frozen=True)
class StepRecord:
    tick: int
    agents: tuple[AgentRecord, ...]


# ---- compiled HFAs ----------------------------------------------------------------------------


@dataclass
class _Compiled:
    hfa: m.HfaDef
    trees: dict[str, TreeArrays]
    order: list[str]  # state names in declaration order (tree value columns)


class Program:
    """A library prepared for running: learned trees flattened, lookups built once."""

    def __init__(self, library: m.Library, substitute: Mapping[str, str] | None = None):
        if not library.ok:
            first = library.errors[0]
            raise RuntimeFault(f"the library has errors; first: {first.location()}: "
                               f"{first.message}")
        self.library = library
        self._compiled: dict[str, _Compiled] = {}
        for name, hfa in library.all_hfas().items():
            self._compiled[name] = _compile(hfa)
        self.substitute = self._checked_substitutes(substitute or {})
        self._depths: tuple[int, int] | None = None

    def _checked_substitutes(self, substitute: Mapping[str, str]) -> dict[str, str]:
        """``{HFA: replacement}``: wherever HFA would start (a state bound to it, a directive,
        a layout level), the replacement runs instead — a trained behavior standing in for the
        one it was trained from. Both must take the same parameters and belong to the same
        controller (or none)."""
        out: dict[str, str] = {}
        for old_name, new_name in substitute.items():
            old, new = self._hfa_named(old_name), self._hfa_named(new_name)
            if old.scope != new.scope:
                raise RuntimeFault(f"`{new.qualified}` cannot stand in for `{old.qualified}`: "
                                   "they belong to different controllers")
            if [p.kind for p in old.params] != [p.kind for p in new.params]:
                raise RuntimeFault(f"`{new.qualified}` cannot stand in for `{old.qualified}`: "
                                   "their parameters differ")
            out[old.qualified] = new.qualified
        return out

    def _hfa_named(self, name: str) -> m.HfaDef:
        try:
            return self.library.hfa(name)
        except KeyError as missing:
            raise RuntimeFault(f"cannot substitute: {missing.args[0]}") from None

    def stack_depths(self) -> tuple[int, int]:
        """(agents, controllers): the most levels a stack can have, over every HFA of the
        library as it runs here (substitutes included; a directed basic behavior is one
        level). S9's block has this many numbers per agent and per controller."""
        if self._depths is None:
            memo: dict[str, int] = {}

            def depth(name: str) -> int:
                code = self.compiled(name)
                key = code.hfa.qualified
                if key not in memo:
                    memo[key] = 1  # (no recursion: checked when the library loaded)
                    memo[key] = 1 + max((depth(state.behavior) for state in
                                         code.hfa.states.values()
                                         if state.behavior_kind == "hfa"), default=0)
                return memo[key]

            every = self.library.all_hfas()
            agents = [depth(n) for n, h in every.items() if h.scope is None]
            controllers = [depth(n) for n, h in every.items() if h.scope is not None]
            self._depths = (max(agents, default=1), max(controllers, default=1))
        return self._depths

    def fresh(self, name: str) -> _Compiled:
        """HFA ``name`` (after ``substitute``) compiled anew from the library, shared with
        nothing: what :meth:`compiled` returns may be relearned in place by a training session
        (TrainingSession._install), this copy never is."""
        qualified = self.library.hfa(name).qualified
        return _compile(self.library.hfa(self.substitute.get(qualified, qualified)))

    def compiled(self, name: str) -> _Compiled:
        if name not in self._compiled:  # qualified names, and runtime-made wrappers
            name = self.library.hfa(name).qualified
        return self._compiled[self.substitute.get(name, name)]


def _compile(hfa: m.HfaDef) -> _Compiled:
    """An HFA as the interpreter runs it: its learned trees as flat arrays."""
    trees = {state: from_ast(tree.root, hfa) for state, tree in hfa.learned.items()}
    return _Compiled(hfa, trees, list(hfa.states))


# ---- instances --------------------------------------------------------------------------------


@dataclass
class _Instance:
    """An HFA running on one agent: its state, bindings and running child (S3, S5)."""

    code: _Compiled
    bindings: dict[str, m.Bound]  # parameter -> bound value, resolved to targets/literals
    state: str = ""
    child: "_Instance | None" = None
    child_flags: frozenset[str] = frozenset()  # raised by the current state's behavior last tick
    pulsed: bool = False  # a once behavior of the current state has run (S7)
    entered: bool = False
    raised_now: frozenset[str] = frozenset()  # flags raised for the parent this tick (S6)


@dataclass
class Demonstration:
    """What the demonstrator chose this tick, by agent: the next state of the top HFA."""

    choices: Mapping[int, str] = field(default_factory=dict)


class ReferenceInterpreter:
    """Run one top-level HFA on every agent of a world.

    ``seed`` feeds one numpy generator for the run (S9); ``leaves`` is ``"sample"`` (draw the
    next state from a leaf's distribution) or ``"argmax"`` (take the most likely). ``draws``
    says which numbers a sampled leaf uses (S9): ``"block"`` (the default, and the batched
    engine's rule) or ``"sequence"`` (the rule before 0.2: one draw per consulted tree, in
    turn).
    """

    def __init__(self, library: m.Library | Program, top: str, world: World, *,
                 arguments: Mapping[str, str | float | bool] | None = None,
                 seed: int | np.random.SeedSequence = 0, leaves: str = SAMPLE,
                 draws: str = BLOCK):
        self.program = library if isinstance(library, Program) else Program(library)
        self.world = world
        self.top = self.program.library.hfa(top)
        if self.top.scope is not None:
            raise RuntimeFault(f"`{self.top.qualified}` is a controller HFA; the reference "
                               "interpreter runs agent HFAs")
        if leaves not in (SAMPLE, ARGMAX):
            raise ValueError(f"The 'leaves' parameter of ReferenceInterpreter must be "
                             f"'sample' or 'argmax'. Got {leaves!r} instead.")
        self.leaves = leaves
        if draws not in (BLOCK, SEQUENCE):
            raise ValueError(f"The 'draws' parameter of ReferenceInterpreter must be 'block' or "
                             f"'sequence'. Got {draws!r} instead.")
        self.draws = draws
        self.depth = self.program.stack_depths()[0]
        self._block: np.ndarray | None = None  # this tick's numbers (S9, block rule)
        self._base = 0  # where the agents' part of the block starts
        sequence = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
        self.seed_sequence = sequence
        self.rng = np.random.default_rng(sequence)
        bindings = top_bindings(self.program, self.top, arguments or {})
        self.agents = [self._new_instance(self.top.qualified, bindings)
                       for _ in range(world.agent_count)]
        self.tick = 0

    # ---- set-up ------------------------------------------------------------------------------

    def _new_instance(self, name: str, bindings: dict[str, m.Bound]) -> _Instance:
        instance = _Instance(self.program.compiled(name), bindings)
        self._enter(instance, instance.code.hfa.start or "")
        return instance

    def _resolve(self, arguments: dict[str, m.Bound], scope: dict[str, m.Bound]) -> dict[str, m.Bound]:
        """Bindings to parameters of the enclosing HFA become what those are bound to (S8)."""
        return {k: scope[b.value] if b.kind == "param" else b  # type: ignore[index]
                for k, b in arguments.items()}

    def _enter(self, instance: _Instance, state_name: str) -> None:
        """S4: entering a state starts its sub-HFA afresh; flags of the old behavior are gone."""
        instance.state = state_name
        instance.child_flags = frozenset()
        instance.pulsed = False
        instance.entered = True
        state = instance.code.hfa.states[state_name]
        instance.child = None
        if state.behavior_kind == "hfa":
            bindings = self._resolve(state.arguments, instance.bindings)
            instance.child = self._new_instance(state.behavior, bindings)

    # ---- one tick ----------------------------------------------------------------------------

    def step(self, demonstration: Demonstration | None = None, *,
             block: tuple[np.ndarray, int] | None = None) -> StepRecord:
        """S1: every agent decides against the world as it is now; then the world acts.
        ``block``: this tick's S9 numbers and where the agents' part starts, when a hierarchy
        drew them (its controllers come first); otherwise the agents draw their own."""
        choices = demonstration.choices if demonstration else {}
        if self.draws == BLOCK and self.leaves == SAMPLE:
            if block is None:
                block = (self.rng.random(len(self.agents) * self.depth), 0)
            self._block, self._base = block
        commands: dict[tuple[str, Arguments], list[int]] = {}
        records = []
        for agent, root in enumerate(self.agents):
            levels: list[LevelRecord] = []
            flags: set[str] = set()
            command = self._step_instance(agent, root, levels, flags, choices.get(agent))
            if command is not None:
                commands.setdefault(command, []).append(agent)
            records.append(AgentRecord(agent, tuple(levels), command[0] if command else None,
                                       command[1] if command else (), tuple(sorted(flags))))
        for (behavior, arguments), agents in commands.items():
            self.world.act(behavior, arguments, np.array(agents, dtype=np.int64))
        self.world.advance()
        record = StepRecord(self.tick, tuple(records))
        self.tick += 1
        return record

    def run(self, ticks: int) -> list[StepRecord]:
        return [self.step() for _ in range(ticks)]

    def _step_instance(self, agent: int, instance: _Instance, levels: list[LevelRecord],
                       flags: set[str], chosen: str | None) -> tuple[str, Arguments] | None:
        """S2-S7 for one level, then the level below; returns the basic behavior to perform."""
        code = instance.code
        hfa = code.hfa
        x = self._features(agent, instance)
        if chosen is not None:
            if chosen not in hfa.states:
                raise RuntimeFault(f"the demonstrator chose `{chosen}`, not a state of "
                                   f"`{hfa.qualified}`")
            target = chosen
        else:
            target = self._decide(instance, x,
                                  draw=self._base + agent * self.depth + len(levels))
        if target != instance.state:  # S4; a transition to the current state means stay (S5)
            self._enter(instance, target)
        state = hfa.states[instance.state]
        levels.append(LevelRecord(hfa.qualified, instance.state, tuple(float(v) for v in x),
                                  instance.entered))
        # Entered this tick: by the decision above, or as a fresh instance started by the level
        # above on this tick (S4); cleared once recorded, so it holds for one record only.
        instance.entered = False
        command: tuple[str, Arguments] | None = None
        if state.behavior_kind == "basic":
            behavior = self.program.library.behaviors[state.behavior]
            raised = frozenset(behavior.raises)
            if not (state.once and instance.pulsed):  # S7
                arguments = self._resolve(state.arguments, instance.bindings)
                command = (state.behavior, tuple(arguments[p.name].value for p in behavior.params))
            instance.pulsed = True
        elif instance.child is not None:
            command = self._step_instance(agent, instance.child, levels, flags, None)
            raised = instance.child.raised_now
        else:  # pragma: no cover - a direct state cannot reach an agent HFA (checked statically)
            raise RuntimeFault(f"state `{state.name}` of `{hfa.qualified}` directs subordinates")
        instance.child_flags = raised  # S6: read by raised() on the next tick
        instance.raised_now = frozenset(state.raises)
        if state.is_flag_state:  # S6: raise for the parent, return to the start state
            flags.update(state.raises)
            # The start state is current from the next tick: its record then shows it entered.
            self._enter(instance, hfa.start or instance.state)
        return command

    def _features(self, agent: int, instance: _Instance) -> np.ndarray:
        """S2: the HFA's columns, in order, with feature parameters bound through the stack."""
        hfa = instance.code.hfa
        values = np.zeros(len(hfa.columns))
        library = self.program.library
        for column in hfa.columns:
            feature = library.features[column.feature]
            if feature.source == "flag":
                values[column.index] = 1.0 if feature.flag in instance.child_flags else 0.0
                continue
            arguments = self._resolve(column.arguments, instance.bindings)
            args = tuple(arguments[p.name].value for p in feature.params)
            result = self.world.feature(feature.name, args, np.array([agent], dtype=np.int64))
            values[column.index] = float(result[0])
        return values

    def _decide(self, instance: _Instance, x: np.ndarray, leaves: str | None = None,
                draw: int = 0) -> str:
        """S3: any-state rules, then the state's rules, then its learned tree; else stay.
        ``leaves`` overrides how a tree's leaf chooses (``argmax`` draws nothing); ``draw`` is
        the number of the block a sampled leaf uses (S9)."""
        code = instance.code
        by_rule = _rule_target(code.hfa, instance.state, x, instance.child_flags)
        if by_rule is not None:
            return by_rule
        tree = code.trees.get(instance.state)
        if tree is None:
            return instance.state
        distribution = tree.value[tree.leaf_of(x)]
        if (leaves or self.leaves) == ARGMAX:  # S9: ties go to the first state in order
            return code.order[int(np.argmax(distribution))]
        if self.draws == BLOCK:  # S9: this agent's (or controller's) number for this level
            assert self._block is not None
            u = float(self._block[draw])
        else:  # S9, sequence rule: one draw per consulted tree, in agent order, top down
            u = self.rng.random()
        cumulative = np.cumsum(distribution)
        index = int(np.searchsorted(cumulative, u, side="right"))
        index = min(index, len(code.order) - 1)
        while distribution[index] == 0.0 and index > 0:  # u fell past the last mass (rounding)
            index -= 1
        return code.order[index]

    # ---- inspection --------------------------------------------------------------------------

    def observe(self, agent: int) -> dict[str, float]:
        """The top HFA's feature vector for ``agent`` as the next tick will see it (S2), by
        column key; evaluating features changes nothing, so a demonstrator may look first."""
        root = self.agents[agent]
        values = self._features(agent, root)
        return {c.key: float(values[c.index]) for c in root.code.hfa.columns}

    def upcoming(self, agent: int) -> str:
        """The state the top HFA of ``agent`` would choose on the next tick, its most likely one
        where a learned leaf is a distribution. Changes nothing (draws no random number)."""
        root = self.agents[agent]
        return self._decide(root, self._features(agent, root), leaves=ARGMAX)

    def stack(self, agent: int) -> tuple[str, ...]:
        out = []
        instance: _Instance | None = self.agents[agent]
        while instance is not None:
            out.append(instance.state)
            instance = instance.child
        return tuple(out)


def top_bindings(program: Program, top: m.HfaDef,
                 arguments: Mapping[str, str | float | bool]) -> dict[str, m.Bound]:
    """S8: the top HFA's parameters bound to the run's ``arguments``, each checked: every
    parameter given, no unknown name, the parameter's type, its range (RuntimeFault otherwise)."""
    bound: dict[str, m.Bound] = {}
    names = [p.name for p in top.params]
    for name in arguments:
        if name not in names:
            from hitab_dsl.diagnostics import did_you_mean

            hint = did_you_mean(name, names)
            takes = ", ".join(f"`{n}`" for n in names) if names else "no arguments"
            raise RuntimeFault(f"`{top.qualified}` has no parameter `{name}` (it takes "
                               f"{takes})" + (f"; {hint}" if hint else ""))
    for param in top.params:
        if param.name not in arguments:
            raise RuntimeFault(f"`{top.qualified}` needs an argument for `{param.name}`")
        value = arguments[param.name]
        _check_argument(program, top, param, value)
        bound[param.name] = m.Bound("target" if param.kind == "target" else "literal", value)
    return bound


def _check_argument(program: Program, top: m.HfaDef, param: m.ParamDef, value: object) -> None:
    """S8: a top-level argument has the parameter's type and lies in its range."""
    where = f"argument `{param.name}` of `{top.qualified}`"
    if param.kind == "target":
        targets = program.library.targets
        if not isinstance(value, str) or value not in targets:
            from hitab_dsl.diagnostics import did_you_mean

            hint = did_you_mean(str(value), targets)
            raise RuntimeFault(f"{where} must be a target of the library, got {value!r}"
                               + (f"; {hint}" if hint else ""))
        return
    if param.kind == "bool":
        if not isinstance(value, bool):
            raise RuntimeFault(f"{where} is bool, got {value!r}")
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise RuntimeFault(f"{where} is {param.kind}, got {value!r}")
    if param.kind == "int" and not float(value).is_integer():
        raise RuntimeFault(f"{where} is int, got {value!r}")
    if param.low is not None and not (param.low <= value <= param.high):  # type: ignore[operator]
        raise RuntimeFault(f"{where} is {value!r}, outside [{m._num(param.low)}, "
                           f"{m._num(param.high)}]")


# ---- conditions -------------------------------------------------------------------------------


def _rule_target(hfa: m.HfaDef, state: str, x: np.ndarray, flags: frozenset[str]) -> str | None:
    """S3's rules: the any block's, then the state's own, in order; the first that holds."""
    for rule in (*hfa.any_rules, *hfa.rules.get(state, ())):
        if _holds(rule.condition, hfa, x, flags):
            return rule.target
    return None


def rules_decide(hfa: m.HfaDef, state: str, x: np.ndarray,
                 flags: frozenset[str] = frozenset()) -> str | None:
    """S3's rules alone (the ``any`` block's, then the state's): the state the first rule that
    holds chooses, or None when none does."""
    return _rule_target(hfa, state, x, flags)


def most_likely_next(hfa: m.HfaDef, state: str, x: np.ndarray,
                     flags: frozenset[str] = frozenset()) -> str:
    """S3 for an HFA as loaded, a learned leaf taken at its most likely state (S9's argmax):
    the state it chooses from ``state`` on feature vector ``x`` (its columns in order) with
    ``flags`` raised by the current state's behavior. What tests and tools compare learned
    transitions with."""
    by_rule = _rule_target(hfa, state, x, flags)
    if by_rule is not None:
        return by_rule
    tree = hfa.learned.get(state)
    if tree is None:
        return state
    arrays = from_ast(tree.root, hfa)
    return list(hfa.states)[int(np.argmax(arrays.value[arrays.leaf_of(x)]))]


def _holds(expr: ast.Expr, hfa: m.HfaDef, x: np.ndarray, flags: frozenset[str]) -> bool:
    if isinstance(expr, ast.Or):
        return any(_holds(e, hfa, x, flags) for e in expr.operands)
    if isinstance(expr, ast.And):
        return all(_holds(e, hfa, x, flags) for e in expr.operands)
    if isinstance(expr, ast.Not):
        return not _holds(expr.operand, hfa, x, flags)
    if isinstance(expr, ast.Constant):
        return expr.value
    if isinstance(expr, ast.Raised):
        return expr.flag.text in flags
    column = m.column_of(hfa, expr.feature)  # type: ignore[union-attr]
    assert column is not None  # resolved and checked when the library loaded
    value = x[column.index]
    if isinstance(expr, ast.FeatureTest):
        return value != 0.0
    if isinstance(expr, ast.Membership):
        return int(value) in {column.values.index(v.text) for v in expr.values}
    assert isinstance(expr, ast.Comparison)
    other = _operand(expr.value, column)
    return _COMPARE[expr.operator](value, other)


def _operand(value: ast.Value, column: m.Column) -> float:
    if isinstance(value, ast.NumberValue):
        return value.value
    if isinstance(value, ast.Constant):
        return 1.0 if value.value else 0.0
    return float(column.values.index(value.name.text))


_COMPARE: dict[str, Callable[[float, float], bool]] = {
    "<": lambda a, b: a < b, "<=": lambda a, b: a <= b, ">": lambda a, b: a > b,
    ">=": lambda a, b: a >= b, "==": lambda a, b: a == b, "!=": lambda a, b: a != b,
}
