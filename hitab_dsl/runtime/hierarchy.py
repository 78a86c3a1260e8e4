"""Controllers over groups of subordinates, from a hierarchy layout, in the reference interpreter.

A layout says how many units run at each level; every unit of a level runs the same HFA, each
in its own state (paper, section 3). Each tick, controllers decide first, from the top level
down, each against what its immediate subordinates showed at the end of the previous tick;
then the agents decide and act as in :class:`~hitab_dsl.runtime.interpreter.ReferenceInterpreter`
(rules H1-H5 of docs/semantics.md, "Controllers"):

- H1: a controller's features are aggregates over its immediate subordinates (``any``, ``all``,
  ``count``, ``fraction``, ``mean``, ``min``, ``max``; ``within N`` widens them to the last N
  ticks), computed from the subordinates' feature values and the flags they raised anywhere in
  their stacks on the previous tick. World-provided controller features are asked of the world
  with ``world.controller_feature(name, arguments, members)``, if it offers that method.
- H2: entering a state that ``direct``s a behavior makes every immediate subordinate start that
  behavior (an HFA in its start state, or a basic behavior) at once, with its parameters bound;
  while the controller stays, the subordinates run it on their own.
- H3: a derived target is resolved for each subordinate being directed: ``closest(c)`` is the
  nearest other subordinate for which ``c`` holds (by ``world.positions``), ``argmax(f)`` /
  ``argmin(f)`` the subordinate with the largest / smallest ``f``; an agent target reaches the
  world as ``"agent:<index>"``. When no subordinate qualifies, the subordinate itself is the
  target.
- H4: a unit that no superior has directed yet runs the behavior its layout level ``runs``
  (``runs={level: hfa}`` overrides it for a whole level; ``unit_runs={(level, index): hfa}``
  for single units, e.g. the other controllers around one being demonstrated).
- H5: controllers decide top down, then agents; all against the same snapshot of the world.

Over subordinate controllers, ``argmax``/``argmin`` descend level by level to one agent;
``closest`` over controllers is not supported (they have no position): RuntimeFault says so.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from hitab_dsl.language import ast
from hitab_dsl.model import model as m
from hitab_dsl.runtime.interpreter import (
    _COMPARE,
    ARGMAX,
    BLOCK,
    SAMPLE,
    Program,
    ReferenceInterpreter,
    RuntimeFault,
    StepRecord,
    _Compiled,
    _Instance,
    _operand,
)
from hitab_dsl.runtime.protocol import World


@dataclass
class _Unit:
    """One controller of a layout: its level, kind, subordinates and running automaton."""

    level: int
    index: int
    controller: m.ControllerDef
    subordinates: list[int]  # agent indices (level 1) or unit indices of the level below
    instance: _Instance | None = None
    directing: str | None = None  # the direct state whose directive is in force
    raised: frozenset[str] = frozenset()  # flags raised in its stack on the last tick
    history: dict[str, deque] = field(default_factory=dict)  # aggregate -> last N tick values


@dataclass(frozen=True)
class ControllerRecord:
    level: int
    index: int
    states: tuple[str, ...]  # its own stack, top first
    features: tuple[float, ...]


@dataclass(frozen=True)
class HierarchyStep:
    tick: int
    controllers: tuple[ControllerRecord, ...]  # top level first
    agents: StepRecord


class HierarchyInterpreter:
    """Run a hierarchy layout of the library in a world (one agent per world agent)."""

    def __init__(self, library: m.Library | Program, layout: str, world: World, *,
                 seed: int | np.random.SeedSequence = 0, leaves: str = SAMPLE,
                 runs: Mapping[int, str] | None = None, draws: str = BLOCK,
                 unit_runs: Mapping[tuple[int, int], str] | None = None):
        program = library if isinstance(library, Program) else Program(library)
        lib = program.library
        if layout not in lib.layouts:
            from hitab_dsl.diagnostics import did_you_mean

            hint = did_you_mean(layout, lib.layouts)
            raise RuntimeFault(f"no layout `{layout}`" + (f"; {hint}" if hint else ""))
        self.layout = lib.layouts[layout]
        if self.layout.agents != world.agent_count:
            raise RuntimeFault(f"layout `{layout}` has {self.layout.agents} agents but the world "
                               f"has {world.agent_count}")
        agent_level = self.layout.levels[-1]
        self.agents = ReferenceInterpreter(program, agent_level.runs, world, seed=seed,
                                           leaves=leaves, draws=draws,
                                           arguments={k: b.value for k, b in
                                                      agent_level.arguments.items()})
        self.program, self.library, self.world = program, lib, world
        self._last: StepRecord | None = None
        self._peeking = False
        self.levels: list[list[_Unit]] = []  # top level first, controllers only
        count = self.layout.roots
        # ``runs`` overrides what a controller level runs (H4), e.g. the HFA being trained.
        self.runs = {level.level: level.runs for level in self.layout.levels[:-1]}
        for number, name in (runs or {}).items():
            self.runs[number] = checked_runs(lib, self.layout, number, name)
        # ``unit_runs`` overrides it for single units. Each such unit runs its own compiled
        # copy of the HFA as the library defines it, so a training session relearning that HFA
        # in place (TrainingSession._install) does not reach it.
        self.unit_runs = {}
        unit_counts = controllers_per_level(self.layout)
        copies = {}  # one fresh copy per HFA, shared by the units that run it
        for (number, index), name in (unit_runs or {}).items():
            qualified = checked_runs(lib, self.layout, number, name)
            if not 0 <= index < unit_counts[number]:
                raise RuntimeFault(f"level {number} has {unit_counts[number]} controllers; no "
                                   f"controller {index}")
            if qualified not in copies:
                copies[qualified] = program.fresh(qualified)
            self.unit_runs[(number, index)] = copies[qualified]
        for level in self.layout.levels[:-1]:
            controller = lib.controllers[level.kind]
            group = level.group or 1
            units = [_Unit(level.level, i, controller, list(range(i * group, (i + 1) * group)))
                     for i in range(count)]
            for unit in units:
                unit.instance = self._controller_instance(
                    self.runs[level.level], level.arguments, unit,
                    code=self.unit_runs.get((level.level, unit.index)))
            self.levels.append(units)
            count *= group
        self.depth = program.stack_depths()[1]  # S9: numbers per controller per tick
        self.tick = 0

    def unit(self, level: int, index: int) -> _Unit:
        """The controller unit ``index`` (0-based) of layout level ``level``."""
        for units in self.levels:
            if units and units[0].level == level:
                if not 0 <= index < len(units):
                    raise RuntimeFault(f"level {level} has {len(units)} controllers; no "
                                       f"controller {index}")
                return units[index]
        raise RuntimeFault(f"layout `{self.layout.name}` has no controller level {level}")

    def upcoming(self, level: int, index: int) -> str:
        """The state a controller's top HFA would choose on the next tick (the most likely one
        where a learned leaf is a distribution). Changes nothing."""
        unit = self.unit(level, index)
        assert unit.instance is not None
        features = self.observe(level, index)
        x = np.array([features[c.key] for c in unit.instance.code.hfa.columns])
        return self.agents._decide(unit.instance, x, leaves=ARGMAX)

    def observe(self, level: int, index: int) -> dict[str, float]:
        """The top HFA's feature vector of a controller as the next tick will see it (H1), by
        column key. Changes nothing (``within`` windows are read, not advanced), so a
        demonstrator may look before choosing."""
        unit = self.unit(level, index)
        depth = next(d for d, units in enumerate(self.levels) if units[0].level == level)
        assert unit.instance is not None
        hfa = unit.instance.code.hfa
        cache: dict[tuple[int, int, str], float] = {}
        self._peeking = True  # read every window below, do not advance it
        try:
            return {c.key: self._controller_feature(depth, unit, c.feature.split(".")[-1],
                                                    cache) for c in hfa.columns}
        finally:
            self._peeking = False

    # ---- set-up ------------------------------------------------------------------------------

    def _controller_instance(self, name: str, bindings: dict[str, m.Bound], unit: _Unit,
                             code: _Compiled | None = None) -> _Instance:
        instance = _Instance(code or self.program.compiled(name), dict(bindings))
        self._enter(instance, instance.code.hfa.start or "", unit)
        return instance

    def _enter(self, instance: _Instance, state_name: str, unit: _Unit) -> None:
        instance.state = state_name
        instance.child_flags = frozenset()
        instance.entered = True
        instance.child = None
        state = instance.code.hfa.states[state_name]
        if state.behavior_kind == "hfa":
            bindings = self.agents._resolve(state.arguments, instance.bindings)
            instance.child = self._controller_instance(state.behavior, bindings, unit)

    # ---- one tick ----------------------------------------------------------------------------

    def step(self, choices: Mapping[tuple[int, int], str] | None = None) -> HierarchyStep:
        """One tick (H5). ``choices`` maps ``(level, index)`` of a controller to the next state
        of its top HFA, chosen by a demonstrator instead of its transitions."""
        records: list[ControllerRecord] = []
        cache: dict[tuple[int, int, str], float] = {}
        choices = choices or {}
        # H1: every `within N` window of every controller takes this tick's value, whether or
        # not anything reads it this tick (the window is the last N ticks, not the last N reads).
        for depth, units in enumerate(self.levels):
            for unit in units:
                for name, feature in unit.controller.features.items():
                    if feature.window is not None:
                        self._controller_feature(depth, unit, name, cache)
        # S9 (block rule): this tick's numbers, the controllers' first (top level first, units
        # in index order, one per stack level), then the agents'.
        agents_run = self.agents
        block = None
        if agents_run.draws == BLOCK and agents_run.leaves == SAMPLE:
            units = sum(len(u) for u in self.levels)
            block = agents_run.rng.random(units * self.depth
                                          + len(agents_run.agents) * agents_run.depth)
            agents_run._block, agents_run._base = block, 0
        order = 0
        for depth, units in enumerate(self.levels):
            for unit in units:
                records.append(self._step_controller(depth, unit, cache,
                                                     choices.get((unit.level, unit.index)),
                                                     order * self.depth))
                order += 1
        agents = self.agents.step(block=None if block is None else (block, order * self.depth))
        self._last = agents
        self.tick += 1
        return HierarchyStep(agents.tick, tuple(records), agents)

    def run(self, ticks: int) -> list[HierarchyStep]:
        return [self.step() for _ in range(ticks)]

    def _step_controller(self, depth: int, unit: _Unit, cache: dict[tuple[int, int, str], float],
                         chosen: str | None = None, draw: int = 0) -> ControllerRecord:
        """H2-H5 for one controller; ``draw``: where its numbers start in this tick's block."""
        instance = unit.instance
        assert instance is not None
        states: list[str] = []
        raised: set[str] = set()
        features: tuple[float, ...] = ()
        while instance is not None:
            hfa = instance.code.hfa
            x = np.array([self._controller_feature(depth, unit, c.feature.split(".")[-1], cache)
                          for c in hfa.columns])
            if not states:
                features = tuple(float(v) for v in x)
            if not states and chosen is not None:  # the demonstrator picks the top state
                if chosen not in hfa.states:
                    raise RuntimeFault(f"the demonstrator chose `{chosen}`, not a state of "
                                       f"`{hfa.qualified}`")
                target = chosen
            else:
                target = self.agents._decide(instance, x, draw=draw + len(states))
            if target != instance.state:
                self._enter(instance, target, unit)
            state = hfa.states[instance.state]
            states.append(instance.state)
            if state.behavior_kind == "direct" and (instance.entered
                                                    or unit.directing != self._key(instance)):
                self._direct(depth, unit, state, instance)
                unit.directing = self._key(instance)
            instance.entered = False
            if state.is_flag_state:
                raised.update(state.raises)
                self._enter(instance, hfa.start or instance.state, unit)
                break
            instance = instance.child
        unit.raised = frozenset(raised)
        return ControllerRecord(unit.level, unit.index, tuple(states), features)

    @staticmethod
    def _key(instance: _Instance) -> str:
        return f"{id(instance)}:{instance.state}"

    # ---- directing (H2, H3) ------------------------------------------------------------------

    def _direct(self, depth: int, unit: _Unit, state: m.StateDef, instance: _Instance) -> None:
        bindings = self.agents._resolve(state.arguments, instance.bindings)
        below_is_agents = depth == len(self.levels) - 1
        for position, subordinate in enumerate(unit.subordinates):
            resolved = {k: self._target_for(depth, unit, b, subordinate) for k, b in
                        bindings.items()}
            if below_is_agents:
                kind = self.layout.levels[-1].kind
                self._direct_agent(subordinate, state.directs[kind], resolved)
            else:
                child = self.levels[depth + 1][subordinate]
                child.instance = self._controller_instance(state.directs[child.controller.name],
                                                           resolved, child)
                child.directing = None

    def _direct_agent(self, agent: int, behavior: str, bindings: dict[str, m.Bound]) -> None:
        lib = self.library
        if behavior in lib.behaviors:
            name = self._wrapper(behavior, bindings)
            self.agents.agents[agent] = self.agents._new_instance(name, {})
        else:
            self.agents.agents[agent] = self.agents._new_instance(behavior, bindings)

    def _wrapper(self, behavior: str, bindings: dict[str, m.Bound]) -> str:
        """A one-state HFA running a basic behavior, so a directed basic behavior runs through
        the same machinery as any HFA (its once and flag rules included)."""
        key = f"direct:{behavior}(" + ",".join(f"{k}={b.value}" for k, b in bindings.items()) + ")"
        if key not in self.program._compiled:
            definition = self.library.behaviors[behavior]
            state = m.StateDef("Run", behavior, "basic", arguments=dict(bindings), start=True,
                               raises=definition.raises, once=definition.once)
            hfa = m.HfaDef(key, None, [], states={"Run": state}, start="Run")
            self.program._compiled[key] = _Compiled(hfa, {}, ["Run"])
        return key

    def _target_for(self, depth: int, unit: _Unit, bound: m.Bound, subordinate: int) -> m.Bound:
        if bound.kind != "target" or "." not in str(bound.value):
            return bound
        name = str(bound.value).split(".")[-1]
        target = unit.controller.targets.get(name)
        if target is None or target.derivation is None:
            return m.Bound("target", name)
        if depth != len(self.levels) - 1:
            return m.Bound("target", f"agent:{self._descend(depth, unit, target)}")
        members = np.array(unit.subordinates, dtype=np.int64)
        if target.derivation == "closest":
            ok = np.array([self._subordinate_holds(depth, unit, target.argument, a)
                           for a in unit.subordinates])
            ok &= members != subordinate
            if not ok.any():
                return m.Bound("target", f"agent:{subordinate}")
            positions = getattr(self.world, "positions", None)
            if positions is None:
                raise RuntimeFault("`closest(...)` targets need world.positions(agents)")
            where = positions(members)
            me = positions(np.array([subordinate]))[0]
            distance = np.where(ok, np.linalg.norm(where - me, axis=1), np.inf)
            return m.Bound("target", f"agent:{int(members[int(np.argmin(distance))])}")
        values = np.array([self._subordinate_value(depth, unit, target.argument, a)
                           for a in unit.subordinates])
        pick = int(np.argmax(values)) if target.derivation == "argmax" else int(np.argmin(values))
        return m.Bound("target", f"agent:{int(members[pick])}")

    def _descend(self, depth: int, unit: _Unit, target: m.TargetDef) -> int:
        """H3 over subordinate controllers: ``argmax(f)``/``argmin(f)`` picks the subordinate
        with the largest/smallest ``f``, then the same inside it, level by level, down to one
        agent (``AttachedBoxSize`` = the max of its agents' leads to the agent holding the
        biggest box). ``closest`` needs positions, which controllers do not have."""
        if target.derivation not in ("argmax", "argmin"):
            raise RuntimeFault(f"derived target `{target.qualified}`: `{target.derivation}` over "
                               "subordinate controllers is not supported (they have no position)")
        assert target.argument is not None
        pick = np.argmax if target.derivation == "argmax" else np.argmin
        while True:
            values = [self._subordinate_value(depth, unit, target.argument, s)
                      for s in unit.subordinates]
            chosen = unit.subordinates[int(pick(np.array(values)))]
            if depth == len(self.levels) - 1:
                return chosen
            depth, unit = depth + 1, self.levels[depth + 1][chosen]

    # ---- features (H1) -----------------------------------------------------------------------

    def _controller_feature(self, depth: int, unit: _Unit, name: str,
                            cache: dict[tuple[int, int, str], float]) -> float:
        key = (depth, unit.index, name)
        if key in cache:
            return cache[key]
        feature = unit.controller.features[name]
        if feature.source != "aggregate":
            ask = getattr(self.world, "controller_feature", None)
            if ask is None:
                raise RuntimeFault(f"controller feature `{feature.qualified}` is provided by the "
                                   "world, and this world has no controller_feature()")
            value = float(ask(feature.name, (), self._members(depth, unit)))
        else:
            assert feature.argument is not None and feature.aggregate is not None
            function = feature.aggregate
            if function in ("mean", "min", "max"):
                values = np.array([self._subordinate_value(depth, unit, feature.argument, s, cache)
                                   for s in unit.subordinates])
            else:
                values = np.array([float(self._subordinate_holds(depth, unit, feature.argument, s,
                                                                 cache))
                                   for s in unit.subordinates])
            value = _aggregate(function, values)
            if feature.window is not None:
                history = unit.history.setdefault(name, deque(maxlen=feature.window))
                if self._peeking:  # what the window will hold once this tick's value is in
                    window = (list(history) + [value])[-feature.window:]
                    value = _aggregate_window(function, window)
                else:
                    if not cache.get((depth, unit.index, "#" + name)):
                        history.append(value)
                        cache[(depth, unit.index, "#" + name)] = 1.0
                    value = _aggregate_window(function, list(history))
        cache[key] = value
        return value

    def _members(self, depth: int, unit: _Unit) -> np.ndarray:
        """The agents below a unit, at any depth."""
        members = list(unit.subordinates)
        for below in self.levels[depth + 1:]:
            members = [a for u in members for a in below[u].subordinates]
        return np.array(members, dtype=np.int64)

    def _raised_by(self, depth: int, subordinate: int, flag: str) -> bool:
        if depth == len(self.levels) - 1:
            if self._last is None:
                return False
            return flag in self._last.agents[subordinate].flags
        return flag in self.levels[depth + 1][subordinate].raised

    def _subordinate_holds(self, depth: int, unit: _Unit, expr: ast.Expr, subordinate: int,
                           cache: dict | None = None) -> bool:
        cache = {} if cache is None else cache
        if isinstance(expr, ast.Or):
            return any(self._subordinate_holds(depth, unit, e, subordinate, cache)
                       for e in expr.operands)
        if isinstance(expr, ast.And):
            return all(self._subordinate_holds(depth, unit, e, subordinate, cache)
                       for e in expr.operands)
        if isinstance(expr, ast.Not):
            return not self._subordinate_holds(depth, unit, expr.operand, subordinate, cache)
        if isinstance(expr, ast.Constant):
            return expr.value
        if isinstance(expr, ast.Raised):
            return self._raised_by(depth, subordinate, expr.flag.text)
        value, feature = self._subordinate_feature(depth, expr.feature, subordinate, cache)
        if isinstance(expr, ast.FeatureTest):
            return value != 0.0
        if isinstance(expr, ast.Membership):
            return int(value) in {feature.values.index(v.text) for v in expr.values}
        assert isinstance(expr, ast.Comparison)
        column = m.Column(0, feature.qualified, {}, None, feature.kind, feature.values)
        return _COMPARE[expr.operator](value, _operand(expr.value, column))

    def _subordinate_value(self, depth: int, unit: _Unit, expr: ast.Expr, subordinate: int,
                           cache: dict | None = None) -> float:
        assert isinstance(expr, ast.FeatureTest)
        return self._subordinate_feature(depth, expr.feature, subordinate, cache or {})[0]

    def _subordinate_feature(self, depth: int, call: ast.Call, subordinate: int,
                             cache: dict) -> tuple[float, m.FeatureDef]:
        name = call.name.text
        if depth == len(self.levels) - 1:  # the subordinates are agents
            feature = self.library.features[name]
            if feature.source == "flag":
                return float(self._raised_by(depth, subordinate, feature.flag or "")), feature
            args = tuple(_argument_value(a) for a in call.arguments)
            value = self.world.feature(name, args, np.array([subordinate], dtype=np.int64))
            return float(value[0]), feature
        child = self.levels[depth + 1][subordinate]
        feature = child.controller.features[name]
        return self._controller_feature(depth + 1, child, name, cache), feature


def controllers_per_level(layout: m.LayoutDef) -> dict[int, int]:
    """How many controllers (units) each controller level of ``layout`` has, by level number."""
    out, count = {}, layout.roots
    for level in layout.levels[:-1]:
        out[level.level] = count
        count *= level.group or 1
    return out


def checked_runs(library: m.Library, layout: m.LayoutDef, number: int, name: str) -> str:
    """H4's override: the qualified HFA that controller level ``number`` of ``layout`` runs
    instead of its own (RuntimeFault for a level or HFA that does not exist or takes
    parameters)."""
    from hitab_dsl.diagnostics import did_you_mean

    levels = {level.level: level for level in layout.levels[:-1]}
    if number not in levels:
        raise RuntimeFault(f"layout `{layout.name}` has no controller level {number} "
                           f"(it has {', '.join(map(str, sorted(levels))) or 'none'})")
    controller = library.controllers[levels[number].kind]
    plain = name.removeprefix(controller.name + ".")
    hfa = controller.hfas.get(plain) if "." not in plain else None
    if hfa is None:
        hint = did_you_mean(plain.split(".")[-1], controller.hfas)
        raise RuntimeFault(f"controller `{controller.name}` (level {number}) has no HFA "
                           f"`{name}`" + (f"; {hint}" if hint else ""))
    if hfa.params:
        raise RuntimeFault(f"`{hfa.qualified}` takes parameters; a level can only run an "
                           "HFA without")
    return hfa.qualified


def _argument_value(argument: ast.Argument) -> str | float | bool:
    value = argument.value
    if isinstance(value, ast.NumberValue):
        return value.value
    if isinstance(value, ast.Constant):
        return value.value
    return value.name.text


def _aggregate(function: str, values: np.ndarray) -> float:
    if function == "any":
        return float(values.any()) if len(values) else 0.0
    if function == "all":
        return float(values.all()) if len(values) else 1.0
    if function == "count":
        return float(values.sum())
    if function in ("fraction", "mean"):
        return float(values.mean()) if len(values) else 0.0
    if function == "min":
        return float(values.min()) if len(values) else 0.0
    return float(values.max()) if len(values) else 0.0


def _aggregate_window(function: str, history: list[float]) -> float:
    """``within N``: a condition aggregate holds if it held on any of the last N ticks
    (``any``), on all of them (``all``); counts and statistics take their mean."""
    values = np.array(history)
    if function == "any":
        return float(values.any())
    if function == "all":
        return float(values.all())
    return float(values.mean())


__all__ = ["ControllerRecord", "HierarchyInterpreter", "HierarchyStep"]
