"""An experiment's plan before it runs: cells, treatments, runs, and the time they will take,
estimated from a short timing (``hitab experiment --dry-run`` stops there).

The timing runs each treatment of the first cell to be run in this process, as one task runs
it (a batch of ``batch`` runs, the passes already compiled on this machine), for a few dozen
ticks after a few to warm up, and takes the process's CPU time per run-tick. Other cells are
scaled by their agent count (a grid over the arena or the sight range keeps the timed cost). A
treatment whose runs will use a pass written out for its plan (docs/engine.md) and that this
machine has not compiled yet adds :data:`COMPILE_SECONDS` once. The estimate is what it says:
a world option that changes how much work an agent does (many more boxes, say) is not in it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

from hitab_dsl.experiments.grid import value_text
from hitab_dsl.experiments.progress import duration
from hitab_dsl.experiments.run import Selection, tasks
from hitab_dsl.experiments.spec import Experiment

TIMING_TICKS = 100
WARM_TICKS = 50
COMPILE_SECONDS = 20.0
"""A pass written out for one plan compiles in 10-30 s the first time a machine sees it
(benchmarks/README.md, the fourth pass: 17.0 s for exp1 Groups10x5)."""


@dataclass
class Plan:
    experiment: str
    cells: int  # cells with runs to do
    treatments: int
    runs: int  # runs to do
    stored: int  # runs already stored (resuming)
    run_ticks: int
    per_tick: dict[tuple[str, str], float] = field(default_factory=dict)  # (cell, treatment)
    timed: dict[str, float] = field(default_factory=dict)  # treatment: CPU s a run-tick
    untimed: dict[str, str] = field(default_factory=dict)  # treatment: why its timing failed
    compile_seconds: float = 0.0
    cpu_seconds: float = 0.0
    timing_seconds: float = 0.0  # what the timing itself took

    def cost_of(self, cell: str, treatment: str) -> float:
        return self.per_tick.get((cell, treatment), 0.0) or 1e-9

    def wall_seconds(self, workers: int) -> float:
        """CPU time spread over the workers, plus the compiles (each once, in parallel)."""
        return self.cpu_seconds / max(workers, 1) + self.compile_seconds

    def lines(self, workers: int | None) -> list[str]:
        """The plan in words; ``workers`` None: a scheduler's, not known before it is asked."""
        out = [f"plan: {self.cells} cell(s) x {self.treatments} treatment(s): {self.runs} "
               f"run(s) to do, {self.run_ticks:,} run-ticks"
               + (f" ({self.stored} stored already)" if self.stored else "")]
        for name, seconds in self.timed.items():
            if name in self.untimed:
                out.append(f"  {name}: not timed ({self.untimed[name]}); its runs will "
                           "likely fail too")
            else:
                out.append(f"  {name}: {seconds * 1e3:.3f} ms a run-tick (CPU, timed here)")
        if self.runs:
            out.append(f"  estimate: {duration(self.cpu_seconds)} of CPU"
                       + (f" + about {duration(self.compile_seconds)} compiling"
                          if self.compile_seconds else "")
                       + (f"; about {duration(self.wall_seconds(workers))} on {workers} "
                          f"worker(s)" if workers else "; the wall time is that over the "
                          "scheduler's workers"))
        return out


def make_plan(experiment: Experiment, done: set[tuple[str, str, int]] = frozenset(),
              selection: Selection | None = None, *, time_it: bool = True,
              specialize: str = "auto") -> Plan:
    """The plan of what ``run_experiment`` will run, with ``done`` stored already."""
    work = tasks(experiment, set(done), selection, specialize)
    cells = {t["cell"] for t in work}
    plan = Plan(experiment.name, len(cells), len({t["treatment"] for t in work}),
                sum(len(t["runs"]) for t in work), len(done),
                sum(len(t["runs"]) * t["steps"] for t in work))
    if not work:
        return plan
    first = next(c for c in experiment.cells if c.id == work[0]["cell"])
    timed_agents: dict[str, int] = {}
    compiled: set[str] = set()
    start = time.perf_counter()
    for treatment in first.treatments:
        mine = [t for t in work if t["treatment"] == treatment.name]
        if not mine:
            continue
        seconds, specialized = _time(experiment, mine[0], plan) if time_it else \
            (_GUESS * treatment.agents, True)
        plan.timed[treatment.name] = seconds
        timed_agents[treatment.name] = treatment.agents
        if any(t["specialize"] == "yes" for t in mine) and not specialized:
            compiled.add(treatment.program_digest)
    plan.timing_seconds = time.perf_counter() - start
    for cell in experiment.cells:
        for treatment in cell.treatments:
            base = plan.timed.get(treatment.name)
            if base is None:  # a treatment the first cell has no runs of: time it here
                mine = [t for t in work if t["treatment"] == treatment.name]
                if not mine:
                    continue
                base = _time(experiment, mine[0], plan)[0] if time_it else \
                    _GUESS * treatment.agents
                plan.timed[treatment.name] = base
                timed_agents[treatment.name] = treatment.agents
            scale = treatment.agents / max(timed_agents[treatment.name], 1)
            plan.per_tick[(cell.id, treatment.name)] = base * scale
    plan.cpu_seconds = sum(plan.cost_of(t["cell"], t["treatment"]) * t["steps"] * len(t["runs"])
                           for t in work)
    plan.compile_seconds = COMPILE_SECONDS * len(compiled)
    return plan


_GUESS = 0.2e-3 / 625
"""CPU seconds an agent adds to a run-tick, where a treatment cannot be timed (measured on an
exp3 tick, docs/engine.md)."""


def _time(experiment: Experiment, task: dict[str, Any], plan: Plan) -> tuple[float, bool]:
    """(CPU seconds a run-tick, whether a pass written out for the plan ran) of one task's
    first batch, over a few ticks. A task that raises here is noted in ``plan.untimed`` and
    guessed from its agents: its runs will fail the same way, and be recorded as failed."""
    from hitab_dsl.experiments.run import _simulation

    timing = {**task, "runs": task["runs"][:experiment.batch],
              "specialize": "no" if task["specialize"] == "no" else "cached"}
    try:
        sim = _simulation(timing)
        sim.run(WARM_TICKS)
    except Exception as error:  # the run's own failure, recorded when it runs for real
        plan.untimed[task["treatment"]] = f"{type(error).__name__}: {error}"[:160]
        return _GUESS * task["agents"], True
    start = time.process_time()
    sim.run(TIMING_TICKS)
    seconds = (time.process_time() - start) / (TIMING_TICKS * len(timing["runs"]))
    engine = getattr(sim, "_batched", None)
    return seconds, bool(getattr(engine, "specialized", False))


def describe_cells(experiment: Experiment, limit: int = 12) -> list[str]:
    """The grid as a person checks it before a long run: its factors, and the cells when few."""
    if experiment.grid is None:
        return []
    out = [f"grid: {len(experiment.cells)} cells = "
           + " x ".join(f"{f.name} ({', '.join(value_text(v) for v in f.values)})"
                        for f in experiment.grid.factors)]
    if len(experiment.cells) <= limit:
        out += [f"  {cell.id}: {cell.label}" for cell in experiment.cells]
    return out


__all__ = ["COMPILE_SECONDS", "Plan", "describe_cells", "make_plan"]
