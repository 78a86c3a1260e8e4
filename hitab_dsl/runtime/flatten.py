"""The product machine of a hierarchical automaton: every configuration, every input, tabulated.

For an agent HFA whose world features are all boolean and whose transitions are all hand-written
rules, one agent's whole future is a finite-state machine. Its **configuration** is what
docs/semantics.md says an instance keeps from one tick to the next, at every level of the stack:

- the current state (the stack below follows from it: each state that runs an HFA has one
  running instance of it, with parameter bindings that follow from the states above, S8);
- the flags the current state's behavior raised on the previous tick (what ``raised(flag)`` and
  flag features read, S2, S6);
- for a ``once`` basic behavior, whether it already ran in this visit of its state (S7).

Its **input** is the vector of the world's boolean features, one bit per distinct feature call
(``Near``, ``Near(Home)``) that some level of some reachable stack evaluates.

:func:`flatten` enumerates the configurations reachable from the start and tabulates, for each
and for each of the 2^k inputs, the next configuration and what the tick shows: the stack as
recorded (top to leaf, flag states included on their tick), the basic behavior performed (call
text with its arguments, None when a once behavior already ran), the flags raised anywhere in
the stack, and which levels entered their state this tick.

This is an independent implementation of the rules S2-S8, written from docs/semantics.md and
not from the interpreter, so tests can hold the two against each other
(tests/test_flatten.py). It reads only the resolved model (:mod:`hitab_dsl.model`).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Iterable, Mapping, Sequence

import numpy as np

from hitab_dsl.language import ast
from hitab_dsl.model import model as m
from hitab_dsl.runtime.scripted import call_text

Binding = tuple[str, "str | float | bool"]  # ("target" | "literal", value)


class NotFlattenable(ValueError):
    """The HFA uses something the product machine does not cover; the message says what."""


@dataclass(frozen=True)
class Frame:
    """One level of a configuration."""

    hfa: str  # qualified name
    state: str
    flags: tuple[str, ...] = ()  # raised by the current state's behavior last tick, sorted
    pulsed: bool = False  # the state's once behavior already ran (kept only for once states)
    new: bool = True  # the visit of this state has not been shown yet: entered on the next tick


Config = tuple[Frame, ...]


@dataclass(frozen=True)
class Output:
    """What one tick shows for the agent."""

    stack: tuple[str, ...]
    behavior: str | None  # call text, e.g. "Move(A)"; None: a once behavior already ran
    flags: tuple[str, ...]  # sorted
    entered: tuple[bool, ...]


@dataclass
class FlatMachine:
    """The tabulated product machine. Configuration 0 is the start of the run."""

    top: str
    features: tuple[str, ...]  # bit i of an input vector is features[i]
    configs: list[Config]
    outputs: list[Output]
    next_config: np.ndarray  # (configs, 2**k) int: configuration after the tick
    output: np.ndarray  # (configs, 2**k) int: index into outputs

    @property
    def size(self) -> int:
        return len(self.configs)

    def vector(self, values: Mapping[str, bool | int | float]) -> int:
        """The input index of a feature assignment (missing features read 0)."""
        unknown = set(values) - set(self.features)
        if unknown:
            raise KeyError(f"not an input of this machine: {sorted(unknown)}; inputs: "
                           f"{list(self.features)}")
        return sum(1 << i for i, name in enumerate(self.features) if values.get(name))

    def assignment(self, vector: int) -> dict[str, int]:
        """The feature values of an input index."""
        return {name: (vector >> i) & 1 for i, name in enumerate(self.features)}

    def run(self, vectors: Iterable[int], start: int = 0) -> list[Output]:
        out = []
        config = start
        for v in vectors:
            out.append(self.outputs[self.output[config, v]])
            config = int(self.next_config[config, v])
        return out


# ---- the rules, independently --------------------------------------------------------------


class _Semantics:
    """One tick of one agent's stack as a pure function of (configuration, input)."""

    def __init__(self, library: m.Library, top: str, arguments: Mapping[str, str | float | bool]):
        self.library = library
        self.top = library.hfa(top)
        if self.top.scope is not None:
            raise NotFlattenable(f"`{self.top.qualified}` is a controller HFA")
        self.top_bindings: dict[str, Binding] = {}
        for param in self.top.params:
            if param.name not in arguments:
                raise NotFlattenable(f"`{top}` needs an argument for `{param.name}`")
            kind = "target" if param.kind == "target" else "literal"
            self.top_bindings[param.name] = (kind, arguments[param.name])
        self.features: tuple[str, ...] = ()
        self._bit: dict[str, int] = {}

    # ---- static structure ---------------------------------------------------------------------

    def bind(self, arguments: Mapping[str, m.Bound], params: Sequence[m.ParamDef],
             scope: Mapping[str, Binding]) -> dict[str, Binding]:
        """S8: a binding to an enclosing parameter takes that parameter's binding."""
        out: dict[str, Binding] = {}
        for param in params:
            bound = arguments[param.name]
            if bound.kind == "param":
                out[param.name] = scope[str(bound.value)]
            else:
                out[param.name] = (bound.kind, bound.value)
        return out

    def column_text(self, column: m.Column, scope: Mapping[str, Binding]) -> str | None:
        """The world call a column makes, or None for a flag feature."""
        feature = self.library.features[column.feature]
        if feature.source == "flag":
            return None
        if feature.source != "world":
            raise NotFlattenable(f"feature `{feature.name}` is an aggregate")
        if feature.kind != "boolean":
            raise NotFlattenable(f"feature `{feature.name}` is {feature.kind}; the product "
                                 "machine takes boolean features only")
        values = self.bind(column.arguments, feature.params, scope)
        return call_text(feature.name, tuple(v for _, v in values.values()))

    def collect_features(self, max_features: int) -> None:
        """Every world feature call of every HFA instance the top can reach."""
        seen: dict[str, None] = {}
        todo: list[tuple[m.HfaDef, dict[str, Binding]]] = [(self.top, self.top_bindings)]
        while todo:
            hfa, scope = todo.pop()
            if hfa.learned:
                raise NotFlattenable(f"`{hfa.qualified}` has learned trees; the product machine "
                                     "covers hand-written rules only")
            for column in hfa.columns:
                text = self.column_text(column, scope)
                if text is not None:
                    seen.setdefault(text, None)
            for state in hfa.states.values():
                if state.behavior_kind == "hfa":
                    child = self.library.hfa(state.behavior)
                    todo.append((child, self.bind(state.arguments, child.params, scope)))
                elif state.behavior_kind != "basic":
                    raise NotFlattenable(f"state `{state.name}` of `{hfa.qualified}` directs "
                                         "subordinates")
        self.features = tuple(sorted(seen))
        if len(self.features) > max_features:
            raise NotFlattenable(f"{len(self.features)} boolean inputs "
                                 f"({', '.join(self.features)}); at most {max_features}")
        self._bit = {text: i for i, text in enumerate(self.features)}

    def fresh(self, hfa: m.HfaDef, state: str | None = None) -> list[Frame]:
        """S4: an instance just started (or entered ``state``), with its sub-HFAs afresh."""
        name = state if state is not None else hfa.start
        assert name is not None
        frames = [Frame(hfa.qualified, name)]
        s = hfa.states[name]
        if s.behavior_kind == "hfa":
            frames += self.fresh(self.library.hfa(s.behavior))
        return frames

    def initial(self) -> Config:
        return tuple(self.fresh(self.top))

    # ---- one tick -----------------------------------------------------------------------------

    def tick(self, config: Config, vector: int) -> tuple[Config, Output]:
        stack: list[str] = []
        entered: list[bool] = []
        raised_anywhere: set[str] = set()
        behavior: list[str | None] = []
        after = self._level(list(config), self.top_bindings, vector, stack=stack,
                            entered=entered, raised_anywhere=raised_anywhere, behavior=behavior)
        return tuple(after[0]), Output(tuple(stack), behavior[0], tuple(sorted(raised_anywhere)),
                                       tuple(entered))

    def _level(self, frames: list[Frame], scope: dict[str, Binding], vector: int, *,
               stack: list[str], entered: list[bool], raised_anywhere: set[str],
               behavior: list[str | None]) -> tuple[list[Frame], tuple[str, ...]]:
        """Decide and pulse the level ``frames[0]``; returns (frames from here down after the
        tick, flags raised for the parent)."""
        frame = frames[0]
        hfa = self.library.hfa(frame.hfa)
        # S2: the feature vector of this level, before deciding.
        values = self._columns(hfa, scope, vector, frame.flags)
        # S3: any-rules, then the state's rules; no match: stay.
        target = frame.state
        for rule in [*hfa.any_rules, *hfa.rules.get(frame.state, [])]:
            if self._holds(rule.condition, hfa, values, frame.flags):
                target = rule.target
                break
        below = frames[1:]
        if target != frame.state:  # S4 (S5: naming the current state is staying)
            started = self.fresh(hfa, target)
            frame, below = started[0], started[1:]
        state = hfa.states[frame.state]
        stack.append(frame.state)
        entered.append(frame.new)
        # S6: pulse the current state.
        if state.behavior_kind == "basic":
            definition = self.library.behaviors[state.behavior]
            if state.once and frame.pulsed:  # S7: already ran in this visit
                behavior.append(None)
            else:
                values_ = self.bind(state.arguments, definition.params, scope)
                behavior.append(call_text(state.behavior, tuple(v for _, v in values_.values())))
            frame = Frame(frame.hfa, frame.state, (), state.once, False)
            below_after: list[Frame] = []
            child_raised: tuple[str, ...] = ()
        else:
            child = self.library.hfa(state.behavior)
            child_scope = self.bind(state.arguments, child.params, scope)
            below_after, child_raised = self._level(
                below, child_scope, vector, stack=stack, entered=entered,
                raised_anywhere=raised_anywhere, behavior=behavior)
            frame = Frame(frame.hfa, frame.state, child_raised, False, False)  # read next tick
        if state.raises:  # a flag state: raise for the parent, return to the start state
            raised_anywhere.update(state.raises)
            restart = self.fresh(hfa)  # start state current from next tick, sub-HFA afresh
            return restart, tuple(sorted(set(state.raises)))
        return [frame, *below_after], ()

    def _columns(self, hfa: m.HfaDef, scope: Mapping[str, Binding], vector: int,
                 flags: tuple[str, ...]) -> list[bool]:
        out = []
        for column in hfa.columns:
            feature = self.library.features[column.feature]
            if feature.source == "flag":
                out.append(feature.flag in flags)
            else:
                text = self.column_text(column, scope)
                assert text is not None
                out.append(bool((vector >> self._bit[text]) & 1))
        return out

    def _holds(self, expr: ast.Expr, hfa: m.HfaDef, values: list[bool],
               flags: tuple[str, ...]) -> bool:
        if isinstance(expr, ast.Constant):
            return expr.value
        if isinstance(expr, ast.Raised):
            return expr.flag.text in flags
        if isinstance(expr, ast.Not):
            return not self._holds(expr.operand, hfa, values, flags)
        if isinstance(expr, ast.And):
            return all(self._holds(e, hfa, values, flags) for e in expr.operands)
        if isinstance(expr, ast.Or):
            return any(self._holds(e, hfa, values, flags) for e in expr.operands)
        column = m.column_of(hfa, expr.feature)
        if column is None:
            raise NotFlattenable(f"`{expr.feature.name.text}` is not a column of "
                                 f"`{hfa.qualified}`")
        value = values[column.index]
        if isinstance(expr, ast.FeatureTest):
            return value
        if isinstance(expr, ast.Comparison) and expr.operator in ("==", "!="):
            other = expr.value
            if isinstance(other, ast.Constant):
                wanted = other.value
            elif isinstance(other, ast.NumberValue):
                wanted = other.value != 0.0
                if other.value not in (0.0, 1.0):
                    return expr.operator == "!="
            else:
                raise NotFlattenable(f"comparison of boolean `{expr.feature.name.text}` with "
                                     "a name")
            return (value == wanted) if expr.operator == "==" else (value != wanted)
        raise NotFlattenable(f"condition on `{expr.feature.name.text}` is not boolean")


def flatten(library: m.Library, top: str, *,
            arguments: Mapping[str, str | float | bool] | None = None,
            max_features: int = 6, max_configs: int = 100_000) -> FlatMachine:
    """Enumerate the reachable configurations of ``top`` and tabulate its transition function.

    Raises :class:`NotFlattenable` for learned trees, non-boolean or aggregate features, more
    than ``max_features`` inputs or more than ``max_configs`` configurations.
    """
    if not library.ok:
        raise NotFlattenable("the library has errors")
    semantics = _Semantics(library, top, arguments or {})
    semantics.collect_features(max_features)
    width = 1 << len(semantics.features)
    start = semantics.initial()
    index: dict[Config, int] = {start: 0}
    configs: list[Config] = [start]
    outputs: list[Output] = []
    output_index: dict[Output, int] = {}
    rows_next: list[list[int]] = []
    rows_out: list[list[int]] = []
    queue = deque([start])
    while queue:
        config = queue.popleft()
        nxt_row, out_row = [], []
        for vector in range(width):
            after, shown = semantics.tick(config, vector)
            if after not in index:
                if len(configs) >= max_configs:
                    raise NotFlattenable(f"more than {max_configs} configurations")
                index[after] = len(configs)
                configs.append(after)
                queue.append(after)
            if shown not in output_index:
                output_index[shown] = len(outputs)
                outputs.append(shown)
            nxt_row.append(index[after])
            out_row.append(output_index[shown])
        rows_next.append(nxt_row)
        rows_out.append(out_row)
    return FlatMachine(semantics.top.qualified, semantics.features, configs, outputs,
                       np.array(rows_next, dtype=np.int64).reshape(len(configs), width),
                       np.array(rows_out, dtype=np.int64).reshape(len(configs), width))
