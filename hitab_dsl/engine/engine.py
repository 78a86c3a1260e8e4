"""The batched engine: every agent and controller of every run as rows of arrays, one kernel
pass per tick.

::

    engine = BatchedEngine(library, ForageRuns(config, seeds), layout="Groups10x5",
                           seeds=run_seeds)
    engine.run(1000)
    engine.world.collected  # per run

Same meaning as :class:`~hitab_dsl.runtime.interpreter.ReferenceInterpreter` and
:class:`~hitab_dsl.runtime.hierarchy.HierarchyInterpreter` (docs/semantics.md S1-S10, H1-H6),
tick for tick: a run gives the same states, behaviors and flags whichever engine runs it and
however many other runs share its engine. What the tick does, in order (docs/engine.md):

1. controllers: world-provided features, the agent features their aggregates read, then
   aggregates and windows bottom level first, then decisions and directives top level first
   (kernels.controller_features, kernels.step_controllers);
2. agents, one stack level at a time over all of them: the world writes the features that
   level reads (only those: kernels.agent_demand), then every agent decides at that level
   (kernels.decide_agents); agents whose level runs a basic behavior are done;
3. flags bottom up (kernels.finish_agents); the world acts and advances.

Random numbers (S9, block rule): each run has one generator, made from its seed as the
reference makes it; every tick takes one block of numbers from it, one per controller and per
agent per stack level. The engine reads the generator for many ticks at a time into
``draws[run]``; the numbers of a tick are the same as the reference's.
"""

from __future__ import annotations

import gc
import warnings
from typing import Callable, Mapping, Sequence

import numpy as np

from hitab_dsl.engine import arrays, kernels, specialize
from hitab_dsl.engine.plan import ARGMAX, SAMPLE, Plan, build_plan
from hitab_dsl.model import model as m
from hitab_dsl.runtime.hierarchy import ControllerRecord, HierarchyStep
from hitab_dsl.runtime.interpreter import (
    AgentRecord,
    LevelRecord,
    Program,
    RuntimeFault,
    StepRecord,
)
from hitab_dsl.runtime.protocol import UnknownPrimitive, World
from hitab_dsl.worlds.batch import ProtocolRuns, WorldBatch, decode

try:  # generated from kernels.py: an old copy may name what kernels.py no longer has
    from hitab_dsl.engine.fused import AGENT_PASSES
except ImportError as error:  # then the level-by-level pass, which runs kernels.py as it is
    warnings.warn(f"hitab_dsl/engine/fused.py cannot be imported ({error}): the batched engine "
                  "runs the level-by-level agent pass (correct, slower). Regenerate it: python "
                  "-m hitab_dsl.engine.generate_fused", RuntimeWarning, stacklevel=2)
    AGENT_PASSES = {}

Seed = int | np.random.SeedSequence


def as_batch(worlds: WorldBatch | World | Sequence[World]) -> WorldBatch:
    """A world batch as given, or one made of protocol worlds (one per run)."""
    if hasattr(worlds, "feature_pairs"):
        return worlds  # type: ignore[return-value]
    if isinstance(worlds, (list, tuple)):
        return ProtocolRuns(worlds)
    return ProtocolRuns([worlds])  # type: ignore[list-item]


class BatchedEngine:
    """Run one agent HFA (``hfa``, with ``arguments``) or a hierarchy ``layout`` on every run of
    ``worlds``; ``seeds`` gives each run its generator (S9, S10), ``leaves`` is ``"sample"`` or
    ``"argmax"``. With ``record=True`` :meth:`step` returns each run's records, the same
    objects the reference interpreter returns (slow: for tests and tools). ``fuse=False`` keeps
    the level-by-level agent pass even where the world's features can be inlined (fused.py):
    the same numbers, for tests that compare the two. ``specialize=True`` runs the fused pass
    written out for this plan (specialize.py: the same numbers, faster, after a compile of
    10-30 s the first time a machine sees the plan); where it cannot, a warning says why and
    the fused pass runs. ``specialize="cached"`` does so only if this machine has the plan's
    pass already (no compile, no warning). ``specialized`` says which ran."""

    def __init__(self, library: m.Library | Program, worlds: WorldBatch | World | Sequence[World],
                 *, hfa: str | None = None, arguments: Mapping[str, str | float | bool] | None = None,
                 layout: str | None = None, runs: Mapping[int, str] | None = None,
                 seeds: Sequence[Seed] | Seed = 0, leaves: str = "sample",
                 draws: str = "block", record: bool = False, fuse: bool = True,
                 specialize: bool | str = False):
        if leaves not in ("sample", "argmax"):
            raise ValueError(f"The 'leaves' parameter of BatchedEngine must be 'sample' or "
                             f"'argmax'. Got {leaves!r} instead.")
        if draws != "block":
            raise RuntimeFault(f"the batched engine draws by S9's block rule; draws={draws!r} "
                               "(one draw per consulted tree, in turn) is the reference "
                               "interpreter's only: run it with the reference engine")
        self.program = library if isinstance(library, Program) else Program(library)
        self.world = as_batch(worlds)
        world = self.world
        R, N = world.runs, world.agents_per_run
        if isinstance(seeds, (int, np.integer, np.random.SeedSequence)):
            seeds = [seeds]
        seeds = list(seeds)
        if len(seeds) != R:
            raise ValueError(f"{R} runs need {R} seeds; got {len(seeds)}")
        self.plan: Plan = build_plan(self.program, N, hfa=hfa, arguments=arguments,
                                     layout=layout, runs=runs, leaves=leaves)
        plan = self.plan
        world.bind(plan)
        self.leaves = ARGMAX if leaves == "argmax" else SAMPLE
        self.layout = layout  # a layout's runs give HierarchyStep records, even with no controller
        self.record = record
        self.tick = 0
        self.seed_sequences = [s if isinstance(s, np.random.SeedSequence)
                               else np.random.SeedSequence(s) for s in seeds]
        self.generators = [np.random.default_rng(s) for s in self.seed_sequences]
        A, D = R * N, plan.agent_depth
        self.runs, self.agents_per_run = R, N
        # Agents (S3-S7): per stack level the node, its state, what its behavior raised last
        # tick, whether a once behavior ran, whether the state was entered this tick, the flags
        # raised for the parent; per agent the root's parameters.
        self.node = np.full((A, D + 1), -1, dtype=np.int64)  # one spare level: never a node
        self.state = np.zeros((A, D + 1), dtype=np.int64)
        self.child_flags = np.zeros((A, D + 1), dtype=np.int64)
        self.pulsed = np.zeros((A, D + 1), dtype=np.bool_)
        self.entered = np.zeros((A, D + 1), dtype=np.bool_)
        self.raised_now = np.zeros((A, D + 1), dtype=np.int64)
        self.params = np.zeros((A, plan.max_params))
        self.last_flags = np.zeros(A, dtype=np.int64)
        # World features, by slot; a value is this tick's when its stamp is the tick.
        self.features = np.zeros((A, max(len(plan.slots), 1)))
        self.stamp = np.full((A, max(len(plan.slots), 1)), -1, dtype=np.int64)
        self._pair_rows = np.zeros(A * max(plan.max_columns, 1), dtype=np.int64)
        self._pair_slots = np.zeros(A * max(plan.max_columns, 1), dtype=np.int64)
        self.active = np.zeros(A, dtype=np.bool_)
        self.leaf = np.zeros(A, dtype=np.int64)
        self.top_node = np.zeros(A, dtype=np.int64)  # the last tick's top level, per agent
        self.top_state = np.zeros(A, dtype=np.int64)
        self.behavior = np.full(A, -1, dtype=np.int64)
        self.behavior_args = np.zeros((A, plan.max_behavior_args))
        self.flags = np.zeros(A, dtype=np.int64)
        # Controllers, all levels, top level first; within a level run by run.
        U = R * plan.units
        Dc = plan.controller_depth
        self.c_node = np.full((max(U, 1), Dc), -1, dtype=np.int64)
        self.c_state = np.zeros((max(U, 1), Dc), dtype=np.int64)
        self.c_entered = np.zeros((max(U, 1), Dc), dtype=np.bool_)
        self.c_params = np.zeros((max(U, 1), plan.controller_max_params))
        self.unit_raised = np.zeros(max(U, 1), dtype=np.int64)
        width = max([len(level.features) for level in plan.levels] + [1])
        self.cfeat = np.zeros((max(U, 1), width))
        self.history = np.zeros((max(U, 1), plan.window_slots, plan.window_length))
        self.history_count = np.zeros((max(U, 1), plan.window_slots), dtype=np.int64)
        self.history_next = np.zeros((max(U, 1), plan.window_slots), dtype=np.int64)
        # Levels as the kernels index them: units per run, group, span, global first unit,
        # features, root, and how many units of the run come before the level's (S9).
        self.levels = np.zeros((len(plan.levels), 7), dtype=np.int64)
        first = before = 0
        for row, level in zip(self.levels, plan.levels):
            row[:] = (level.units, level.group, level.span, first, len(level.features),
                      level.root, before)
            first += R * level.units
            before += level.units
        # World-provided controller features, as one request per (level, feature) for worlds
        # that answer them all at once (controller_table), else one call each.
        self._world_table = None
        if plan.world_controller_features and hasattr(world, "controller_table"):
            rows = [(name, int(self.levels[li, 2]), int(self.levels[li, 0]),
                     int(self.levels[li, 3]), fi)
                    for li, fi, name in plan.world_controller_features]
            self._world_table = tuple(zip(*rows))  # tuples: the world may keep them
        # The agent features controllers read (aggregates, derived targets): every agent's.
        slots = np.unique([ref for kind, ref in plan.controller.refs if kind == 0]).astype(np.int64)
        self._controller_slots = slots
        self._controller_rows = np.repeat(np.arange(A, dtype=np.int64), len(slots))
        self._controller_pair_slots = np.tile(slots, A)
        # Scratch buffers for the kernels.
        code = plan.tables[5]
        self._x = np.zeros(max(plan.max_columns, 8, self._refs_width()))
        self._stack = np.zeros(max(len(code), 1), dtype=np.bool_)
        self._values = np.zeros(max([lv.group for lv in plan.levels] + [1, plan.window_length]))
        self._window = np.zeros(plan.window_length)
        self._scratch = np.zeros(max(plan.max_params, plan.controller_max_params, 1))
        self._positions = np.zeros((1, 2))
        # S9's block: per tick, one number per controller and per agent per stack level, as
        # deep as the library's deepest stacks (the reference draws the same).
        self._depths = self.program.stack_depths()
        self._block = plan.units * self._depths[1] + N * self._depths[0]
        self._needs_draws = self.leaves == SAMPLE and len(plan.tables[9]) > 0
        self._chunk = max(1, min(256, (1 << 20) // max(R * self._block, 1))) \
            if self._needs_draws else 1
        self.draws = np.zeros((R, self._chunk * self._block if self._needs_draws else 1))
        self._chunk_start = -self._chunk  # the tick the buffered numbers start at
        self._allocate_records()
        self._arrays = self._make_arrays()
        # The agents' tick in one call, where the world's features are compiled (fused.py).
        self._fused = AGENT_PASSES.get(getattr(world, "FEATURE_KERNEL", None)) \
            if fuse else None
        self.specialized = False
        self.first_call: specialize.FirstCall | None = None  # a written pass's first call
        # A pass written out for the plan: the controllers' and the agents' decisions in one
        # call (specialize.py), in place of tick_controllers and the fused pass.
        self._tick_pass = None
        if specialize not in (True, False, "cached"):
            raise ValueError(f"The 'specialize' parameter of BatchedEngine must be True, False "
                             f"or 'cached'. Got {specialize!r} instead.")
        if specialize:
            self._specialize(only_cached=specialize == "cached")
        self._start()

    def _specialize(self, only_cached: bool) -> None:
        """The fused pass written out for this plan, where there is a fused pass."""
        why = None
        if self._fused is None:
            if only_cached:
                return
            why = ("only the fused agent pass is specialized, and this world has none"
                   if getattr(self.world, "FEATURE_KERNEL", None) is None
                   else "the fused agent pass is off (fuse=False, or fused.py is stale)")
        else:
            try:
                codes = self.world.feature_codes(self.plan.slots)  # type: ignore[attr-defined]
                written = specialize.specialized_pass(self.plan, codes,
                                                      only_cached=only_cached)
                if written is None:  # "cached", and it is not
                    return
                self.first_call = specialize.FirstCall(
                    written, specialize.pass_path(self.plan, codes))
                self._tick_pass = self.first_call
                self.specialized = True
            except UnknownPrimitive:
                return  # the first tick names the missing feature, as without specializing
            except specialize.NotSpecialized as error:
                why = str(error)
        if why is not None:
            warnings.warn(f"not specialized: {why}; the batched engine runs its general pass "
                          "(the same numbers)", RuntimeWarning, stacklevel=3)

    def _make_arrays(self):
        """The arrays as the kernels take them: one argument instead of forty (arrays.py)."""
        return arrays.make_arrays(**self._array_fields())

    def _array_fields(self) -> dict:
        plan, c = self.plan, self.plan.controller
        return dict(
            tables=tuple(np.ascontiguousarray(t) for t in plan.tables), levels=self.levels,
            c_features=c.features, c_feature_offsets=c.feature_offsets, c_refs=c.refs,
            c_derived=c.derived, c_chains=c.chains, c_directives=c.directives,
            c_directive_args=c.directive_args,
            node=self.node, state=self.state, child_flags=self.child_flags, pulsed=self.pulsed,
            entered=self.entered, raised_now=self.raised_now, params=self.params,
            last_flags=self.last_flags, features=self.features, stamp=self.stamp,
            pair_rows=self._pair_rows, pair_slots=self._pair_slots, active=self.active,
            leaf=self.leaf, top_node=self.top_node, top_state=self.top_state,
            behavior=self.behavior, behavior_args=self.behavior_args, flags=self.flags,
            controller_slots=self._controller_slots, c_node=self.c_node, c_state=self.c_state,
            c_entered=self.c_entered, c_params=self.c_params, unit_raised=self.unit_raised,
            cfeat=self.cfeat, history=self.history, history_count=self.history_count,
            history_next=self.history_next, draws=self.draws, rec_node=self.rec_node,
            rec_state=self.rec_state, rec_entered=self.rec_entered, rec_x=self.rec_x,
            crec_depth=self.crec_depth, crec_node=self.crec_node, crec_state=self.crec_state,
            crec_x=self.crec_x, x=self._x, stack=self._stack, values=self._values,
            window=self._window, scratch=self._scratch, runs=self.runs,
            agents_per_run=self.agents_per_run, n_targets=len(plan.targets),
            leaves=self.leaves, record=self.record, agent_draw_depth=self._depths[0],
            unit_draw_depth=self._depths[1], unit_block=plan.units * self._depths[1])

    def _refs_width(self) -> int:
        c = self.plan.controller
        refs, rows, chains = c.refs, c.features, c.chains
        width = int(rows[:, 5].max()) if len(rows) else 0
        if len(chains):
            width = max(width, int(chains[:, 3].max()))
        return max(width, len(refs) and 1)

    def _allocate_records(self) -> None:
        plan = self.plan
        A, D = self.node.shape
        if self.record:
            self.rec_node = np.zeros((A, D), dtype=np.int64)
            self.rec_state = np.zeros((A, D), dtype=np.int64)
            self.rec_entered = np.zeros((A, D), dtype=np.bool_)
            self.rec_x = np.zeros((A, D, max(plan.max_columns, 1)))
            U, Dc = self.c_node.shape
            self.crec_depth = np.zeros(U, dtype=np.int64)
            self.crec_node = np.zeros((U, Dc), dtype=np.int64)
            self.crec_state = np.zeros((U, Dc), dtype=np.int64)
            self.crec_x = np.zeros((U, max(plan.max_columns, 1)))
        else:
            self.rec_node = np.zeros((1, 1), dtype=np.int64)
            self.rec_state = np.zeros((1, 1), dtype=np.int64)
            self.rec_entered = np.zeros((1, 1), dtype=np.bool_)
            self.rec_x = np.zeros((1, 1, 1))
            self.crec_depth = np.zeros(1, dtype=np.int64)
            self.crec_node = np.zeros((1, 1), dtype=np.int64)
            self.crec_state = np.zeros((1, 1), dtype=np.int64)
            self.crec_x = np.zeros((1, 1))

    def _start(self) -> None:
        """Every agent starts its layout level's HFA (or the top HFA); every controller unit
        its level's (H4), each in its start state, entered on tick 0."""
        plan = self.plan
        tables = plan.tables
        values = plan.agent_params
        for a in range(self.node.shape[0]):
            kernels.start_agent(tables, a, plan.agent_root, values, 0, self.node, self.state,
                                self.child_flags, self.pulsed, self.entered, self.raised_now,
                                self.params)
        for row, level in zip(self.levels, plan.levels):
            for u in range(row[3], row[3] + self.runs * level.units):
                self.c_node[u, 0] = level.root
                kernels.enter_controller(tables[0], tables[1], u, 0, tables[0][level.root, 2],
                                         self.c_node, self.c_state, self.c_entered)

    # ---- one tick ----------------------------------------------------------------------------

    def _draw_offset(self) -> int:
        """Where this tick's block starts in each run's ``draws`` (refilled every so many
        ticks: the stream is the generator's, in order, as the reference takes it)."""
        if not self._needs_draws:
            return 0
        if self.tick - self._chunk_start >= self._chunk:
            for run, generator in enumerate(self.generators):
                self.draws[run] = generator.random(self.draws.shape[1])
            self._chunk_start = self.tick
        return (self.tick - self._chunk_start) * self._block

    def step(self) -> list[HierarchyStep] | list[StepRecord] | None:
        """One tick of every run (S1, H5). Returns each run's records when recording."""
        plan, world, view = self.plan, self.world, self._arrays
        R = self.runs
        tick = self.tick
        offset = self._draw_offset()
        if plan.levels:
            if self._world_table is not None:  # every level's world features in one call
                world.controller_table(*self._world_table, self.cfeat)  # type: ignore
            else:
                for li, fi, name in plan.world_controller_features:
                    row = self.levels[li]
                    values = world.controller_values(name, int(row[2]), int(row[0]))
                    self.cfeat[row[3]:row[3] + R * row[0], fi] = values
            if len(self._controller_slots):
                world.feature_pairs(plan.slots, self._controller_rows,
                                    self._controller_pair_slots, self.params, self.features)
        positions = self._positions
        if plan.levels:
            if plan.uses_positions:
                positions = np.ascontiguousarray(world.positions_all(), dtype=np.float64)
            if self._tick_pass is None:
                kernels.tick_controllers(view, positions, tick, offset)
        if self._tick_pass is not None:
            unknown = self._tick_pass(view, positions, tick, offset,
                                      *world.feature_inputs(plan.slots))
            if self._tick_pass is self.first_call:  # compiled (or loaded) now: call it directly
                self._tick_pass = self.first_call.function
            if unknown >= 0:
                raise world.unknown_target(unknown)
        elif self._fused is not None:
            unknown = self._fused(view, tick, offset, *world.feature_inputs(plan.slots))
            if unknown >= 0:
                raise world.unknown_target(unknown)
        else:
            count = kernels.begin_agents(view, tick)
            pair_rows, pair_slots = self._pair_rows, self._pair_slots
            for d in range(plan.agent_depth):
                if count > 0:
                    world.feature_pairs(plan.slots, pair_rows[:count], pair_slots[:count],
                                        self.params, self.features)
                count = kernels.agents_at_level(view, d, tick, offset)
                if count < 0:
                    break
            kernels.end_agents(view)
        world.act_all(self.behavior, self.behavior_args)
        world.advance()
        records = self._records() if self.record else None
        self.tick += 1
        return records

    def run(self, ticks: int, every: int = 0,
            progress: Callable[[int], None] | None = None) -> list:
        """``ticks`` ticks; with recording, the records of every tick (a list per tick).
        ``progress(tick)`` is called every ``every`` ticks (0: never).

        Python's cyclic collector is paused meanwhile: a tick makes no reference cycles, but
        its argument tuples would trigger collections that rescan the whole loaded library
        (7% of an exp3 tick). The youngest generation is still collected every 1,000 ticks,
        so anything cyclic a world's code makes is reclaimed as before."""
        out = []
        collecting = gc.isenabled()
        gc.disable()
        try:
            for _ in range(ticks):
                records = self.step()
                if records is not None:
                    out.append(records)
                if self.tick % 1000 == 0 and collecting:
                    gc.collect(0)
                if progress is not None and every and self.tick % every == 0:
                    progress(self.tick)
        finally:
            if collecting:
                gc.enable()
        return out

    # ---- records -----------------------------------------------------------------------------

    def _target_name(self, code: float) -> str:
        return str(decode(code, "target", self.plan.targets))

    def _node_name(self, node: int, row: int) -> str:
        """LevelRecord.hfa: the HFA's qualified name; a directed behavior's wrapper names its
        bindings, as the reference interpreter's does (``direct:Move(X=agent:3)``)."""
        plan = self.plan
        wrapper = plan.node_wrappers[node]
        if wrapper is None:
            return plan.node_names[node]
        parts = []
        for name, kind, value, text in plan.node_patterns[node]:
            if kind == 2:  # a root parameter: what this agent was given
                text = self._target_name(self.params[row, int(value)])
            parts.append(f"{name}={text}")
        return f"direct:{wrapper}(" + ",".join(parts) + ")"

    def _records(self) -> list:
        plan = self.plan
        R, N = self.runs, self.agents_per_run
        out = []
        flag_names = plan.flags
        ncols = plan.tables[0][:, 4]
        for run in range(R):
            agents = []
            for local in range(N):
                a = run * N + local
                levels = []
                for d in range(int(self.leaf[a]) + 1):
                    node = int(self.rec_node[a, d])
                    base = plan.tables[0][node, 0]
                    state = plan.state_names[base + int(self.rec_state[a, d])]
                    x = tuple(float(v) for v in self.rec_x[a, d, :ncols[node]])
                    levels.append(LevelRecord(self._node_name(node, a), state, x,
                                              bool(self.rec_entered[a, d])))
                code = int(self.behavior[a])
                if code >= 0:
                    kinds = plan.behavior_kinds[code]
                    behavior = plan.behaviors[code]
                    arguments = tuple(decode(self.behavior_args[a, k], kind, plan.targets)
                                      for k, kind in enumerate(kinds))
                else:
                    behavior, arguments = None, ()
                flags = tuple(sorted(name for bit, name in enumerate(flag_names)
                                     if (int(self.flags[a]) >> bit) & 1))
                agents.append(AgentRecord(local, tuple(levels), behavior, arguments, flags))
            step = StepRecord(self.tick, tuple(agents))
            if self.layout is None:
                out.append(step)
                continue
            controllers = []
            for row, level in zip(self.levels, plan.levels):
                for i in range(level.units):
                    u = int(row[3]) + run * level.units + i
                    states = []
                    for d in range(int(self.crec_depth[u])):
                        node = int(self.crec_node[u, d])
                        base = plan.tables[0][node, 0]
                        states.append(plan.state_names[base + int(self.crec_state[u, d])])
                    top = int(self.crec_node[u, 0])
                    x = tuple(float(v) for v in self.crec_x[u, :ncols[top]])
                    controllers.append(ControllerRecord(level.number, i, tuple(states), x))
            out.append(HierarchyStep(self.tick, tuple(controllers), step))
        return out

    # ---- inspection --------------------------------------------------------------------------

    def top_states(self, run: int = 0) -> list[str]:
        """Each agent's top-level state on the last tick, as its record shows it."""
        plan, N = self.plan, self.agents_per_run
        rows = range(run * N, (run + 1) * N)
        return [plan.state_names[plan.tables[0][self.top_node[a], 0] + self.top_state[a]]
                for a in rows]

    def top_hfas(self, run: int = 0) -> list[str]:
        """Each agent's top-level HFA on the last tick: under a controller, what it was
        directed to run (its record's ``levels[0].hfa``)."""
        N = self.agents_per_run
        return [self._node_name(int(self.top_node[a]), a) for a in range(run * N, (run + 1) * N)]

    def stack(self, agent: int, run: int = 0) -> tuple[str, ...]:
        """Agent ``agent``'s stack in run ``run``, top to leaf (names of the current states)."""
        plan = self.plan
        a = run * self.agents_per_run + agent
        out = []
        for d in range(self.node.shape[1]):
            node = int(self.node[a, d])
            if node < 0:
                break
            out.append(plan.state_names[plan.tables[0][node, 0] + int(self.state[a, d])])
        return tuple(out)


__all__ = ["BatchedEngine", "RuntimeFault", "as_batch"]
