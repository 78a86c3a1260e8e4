"""One way to run a library in a world, with either engine.

::

    sim = Simulation(library, load_world_config("library/forage/worlds/exp1.toml"),
                     layout="Groups10x5", seed=0, runs=10)          # batched by default
    sim.run(10_000)
    sim.metric()            # (runs, ticks): boxes collected by the end of each tick
    sim.worlds[3]           # run 3 as a protocol world (to draw it, to inspect it)

``engine="batched"`` runs every run in one :class:`~hitab_dsl.engine.engine.BatchedEngine`;
``engine="reference"`` runs each with the reference interpreter
(:class:`~hitab_dsl.runtime.interpreter.ReferenceInterpreter`, or
:class:`~hitab_dsl.runtime.hierarchy.HierarchyInterpreter` for a layout); ``engine="auto"``
(the default) is the batched engine where it can run the library and the reference otherwise
(``fallback`` then says why). Both give the same numbers, tick for tick (docs/engine.md).

Seeds: run ``i`` of master seed ``s`` is ``SeedSequence(s).spawn(...)[i]``, itself spawned
into the world's seed and the decisions' seed (:func:`run_seeds`), so a run can be rerun alone
from ``(s, i)`` and gives the same series.
"""

from __future__ import annotations

from typing import Callable, Mapping, Sequence

import numpy as np

from hitab_dsl.engine.engine import BatchedEngine
from hitab_dsl.model import model as m
from hitab_dsl.runtime.hierarchy import HierarchyInterpreter
from hitab_dsl.runtime.interpreter import Program, ReferenceInterpreter, RuntimeFault
from hitab_dsl.worlds.batch import ProtocolRuns
from hitab_dsl.worlds.config import ForageConfig, PatrolConfig
from hitab_dsl.worlds.forage import ForageRuns, ForageWorld
from hitab_dsl.worlds.patrol import PatrolWorld

ENGINES = ("auto", "batched", "reference")


def run_seeds(master: int | np.random.SeedSequence, runs: int | Sequence[int]
              ) -> list[tuple[np.random.SeedSequence, np.random.SeedSequence]]:
    """(world seed, decisions seed) of each run: ``runs`` runs 0..n-1, or the given indices.
    Run ``i`` of ``master`` (an int, or a sequence such as an experiment treatment's) is the
    ``i``-th child ``master`` would spawn, spawned again into two."""
    base = master if isinstance(master, np.random.SeedSequence) else np.random.SeedSequence(master)
    indices = list(range(runs)) if isinstance(runs, int) else [int(i) for i in runs]
    out = []
    for index in indices:
        run = np.random.SeedSequence(base.entropy, spawn_key=(*base.spawn_key, index),
                                     pool_size=base.pool_size)
        world, decisions = run.spawn(2)
        out.append((world, decisions))
    return out


class Simulation:
    """``runs`` runs (a count, or run indices) of ``hfa`` (every agent runs it) or ``layout``
    in the world of ``config``; see the module doc."""

    def __init__(self, library: m.Library | Program, config: ForageConfig | PatrolConfig, *,
                 hfa: str | None = None, arguments: Mapping[str, str | float | bool] | None = None,
                 layout: str | None = None, seed: int | np.random.SeedSequence = 0,
                 runs: int | Sequence[int] = 1,
                 engine: str = "auto", leaves: str = "sample",
                 substitute: Mapping[str, str] | None = None,
                 specialize: bool | str = False):
        if engine not in ENGINES:
            raise ValueError(f"The 'engine' parameter of Simulation must be one of "
                             f"{', '.join(ENGINES)}. Got {engine!r} instead.")
        if (hfa is None) == (layout is None):
            raise ValueError("give exactly one of hfa and layout")
        if isinstance(library, Program):
            self.program = library
        else:
            self.program = Program(library, substitute=substitute)
        self.config = config
        self.seeds = run_seeds(seed, runs)
        self.indices = list(range(runs)) if isinstance(runs, int) else list(runs)
        self.hfa, self.layout, self.arguments = hfa, layout, dict(arguments or {})
        self.leaves = leaves
        self.specialize = specialize  # BatchedEngine's: the pass written out for the plan
        self.fallback: str | None = None  # why ``auto`` chose the reference engine
        self.engine = "reference"
        self._batched: BatchedEngine | None = None
        self._runs: list = []
        if engine != "reference":
            try:
                self._batched = self._make_batched()
                self.engine = "batched"
            except RuntimeFault as why:
                if engine == "batched":
                    raise
                self.fallback = str(why)
        if self._batched is None:
            self._runs = [self._make_reference(w, d) for w, d in self.seeds]
        self._last: list = [None] * len(self.seeds)  # the reference runs' last records

    # ---- building ------------------------------------------------------------------------------

    def _make_batched(self) -> BatchedEngine:
        world_seeds = [w for w, _ in self.seeds]
        if isinstance(self.config, PatrolConfig):
            batch = ProtocolRuns([PatrolWorld(self.config, seed=s) for s in world_seeds])
        else:
            batch = ForageRuns(self.config, world_seeds)
        return BatchedEngine(self.program, batch, hfa=self.hfa, arguments=self.arguments,
                             layout=self.layout, seeds=[d for _, d in self.seeds],
                             leaves=self.leaves, specialize=self.specialize)

    def _make_reference(self, world_seed, decisions):
        world = (PatrolWorld(self.config, seed=world_seed) if isinstance(self.config, PatrolConfig)
                 else ForageWorld(self.config, seed=world_seed))
        if self.layout is not None:
            return HierarchyInterpreter(self.program, self.layout, world, seed=decisions,
                                        leaves=self.leaves)
        return ReferenceInterpreter(self.program, self.hfa, world, arguments=self.arguments,
                                    seed=decisions, leaves=self.leaves)

    # ---- running -------------------------------------------------------------------------------

    @property
    def tick(self) -> int:
        if self._batched is not None:
            return self._batched.tick
        return self._runs[0].tick if self._runs else 0

    def step(self) -> None:
        """One tick of every run."""
        if self._batched is not None:
            self._batched.step()
        else:
            for index, run in enumerate(self._runs):
                record = run.step()
                self._last[index] = record.agents if isinstance(run, HierarchyInterpreter) \
                    else record

    def run(self, ticks: int, every: int = 0,
            progress: Callable[[int], None] | None = None) -> None:
        """``ticks`` ticks; ``progress(tick)`` is called every ``every`` ticks (0: never)."""
        if self._batched is not None:
            self._batched.run(ticks, every, progress)
            return
        for _ in range(ticks):
            self.step()
            if progress is not None and every and self.tick % every == 0:
                progress(self.tick)

    # ---- looking -------------------------------------------------------------------------------

    @property
    def worlds(self) -> list:
        """Each run's world, as the runtime's protocol sees one (views of the batch's arrays)."""
        if self._batched is not None:
            world = self._batched.world
            if isinstance(world, ForageRuns):
                return [world.world(r) for r in range(world.runs)]
            return list(world.worlds)  # type: ignore[attr-defined]
        return [run.agents.world if isinstance(run, HierarchyInterpreter) else run.world
                for run in self._runs]

    def metric(self) -> np.ndarray:
        """(runs, ticks): the world's metric by the end of each tick so far — boxes collected
        (forage), intruders captured (patrol)."""
        worlds = self.worlds
        if isinstance(self.config, PatrolConfig):
            series = [w.captured_over_time() for w in worlds]
        else:
            series = [w.collected_over_time() for w in worlds]
        return np.array(series, dtype=np.int64).reshape(len(worlds), -1)

    def labels(self, run: int = 0, what: str = "state") -> list[str]:
        """Each agent's top-level state (``what="state"``) or HFA (``"hfa"``: under a
        controller, what it was directed to run) on the last tick, to label pictures with;
        before the first tick, what each agent starts with."""
        if self._batched is not None:
            if self.tick == 0:
                return [self._batched.stack(a, run)[0] if what == "state" else
                        self._batched._node_name(int(self._batched.node[
                            run * self._batched.agents_per_run + a, 0]),
                            run * self._batched.agents_per_run + a)
                        for a in range(self._batched.agents_per_run)]
            return (self._batched.top_states(run) if what == "state"
                    else self._batched.top_hfas(run))
        record = self._last[run]
        interpreter = self._runs[run]
        if isinstance(interpreter, HierarchyInterpreter):
            interpreter = interpreter.agents
        if record is None:
            return [interpreter.stack(a)[0] if what == "state"
                    else interpreter.agents[a].code.hfa.qualified
                    for a in range(len(interpreter.agents))]
        if what == "state":
            return [agent.states[0] if agent.states else "?" for agent in record.agents]
        return [agent.levels[0].hfa if agent.levels else "?" for agent in record.agents]

    def stack(self, agent: int, run: int = 0) -> tuple[str, ...]:
        """An agent's stack of states, top to leaf."""
        if self._batched is not None:
            return self._batched.stack(agent, run)
        interpreter = self._runs[run]
        if isinstance(interpreter, HierarchyInterpreter):
            interpreter = interpreter.agents
        return interpreter.stack(agent)


__all__ = ["ENGINES", "Simulation", "run_seeds"]
