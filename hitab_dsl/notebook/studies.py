"""What the research notebooks compute: small runs of the paper's experiments, their figures
and t-tests, animations of hierarchies, and the patrol finding of section 4.

The notebooks only call these functions and show what they return, so everything a notebook
shows is package code, tested.

**The experiments (notebook 04).** :func:`run_experiment` runs one of the paper's experiment
files (library/forage/experiments/) through the experiments runner — what ``hitab experiment``
and ``hitab report`` do — at a size of :data:`SIZES` (``small`` by default: 10 runs x 10,000
steps per treatment, a minute or two; ``paper`` is section 5.1's 100 runs x 100,000 steps).

**Hierarchies (notebooks 03, 05).** :func:`record_run` runs a layout and records frames for an
animation (:func:`hitab_dsl.viz.world_plot.to_html`).

**The patrol finding (notebook 05).** :func:`intruder_run` measures, in one seeded run, who saw
the intruder, who joined the attack, who kept searching after the capture and who went home;
``tests/test_patrol_finding.py`` asserts the paper's finding over it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from hitab_dsl.model import load_library
from hitab_dsl.model import model as m
from hitab_dsl.runtime.hierarchy import HierarchyInterpreter
from hitab_dsl.runtime.interpreter import Program
from hitab_dsl.worlds.config import load_world_config
from hitab_dsl.worlds.forage import ForageWorld
from hitab_dsl.worlds.patrol import PatrolWorld

#: Every trained HFA of library/forage and what it stands in for (trained bottom-up).
TRAINED_FORAGE = {"Forage": "ForageTrained", "Goto": "GotoTrained",
                  "ReturnWithBox": "ReturnWithBoxTrained", "Wander": "WanderTrained",
                  "ForageL1.ControlForage": "ForageL1.ControlForageTrained",
                  "ForageLN.ControlForage": "ForageLN.ControlForageTrained"}


@dataclass(frozen=True)
class Size:
    runs: int
    steps: int


#: ``small``: what notebook 04 runs by default (minutes); ``paper``: section 5.1's sizes;
#: ``smoke``: what the test suite runs the notebook with (``HITAB_NOTEBOOK_SIZE=smoke``).
SIZES = {"smoke": Size(runs=2, steps=300), "small": Size(runs=10, steps=10_000),
         "medium": Size(runs=30, steps=30_000), "paper": Size(runs=100, steps=100_000)}
SIZE_VARIABLE = "HITAB_NOTEBOOK_SIZE"


def default_size() -> str:
    """The size notebook 04 runs: ``$HITAB_NOTEBOOK_SIZE`` if set (the test suite sets
    ``smoke``), else ``small``."""
    import os

    name = os.environ.get(SIZE_VARIABLE, "small")
    if name not in SIZES:
        raise ValueError(f"{SIZE_VARIABLE}={name!r} is not a size; sizes are "
                         + ", ".join(SIZES))
    return name


def run_experiment(experiment: str, size: str | Size = "small", *,
                   out: str | Path | None = None, workers: int | None = None,
                   progress: Callable[[str], None] | None = None):
    """Run ``library/forage/experiments/<experiment>.toml`` at ``size`` with the experiments
    runner (:mod:`hitab_dsl.experiments`: an embedded Dask cluster, batches of runs on the
    batched engine, results stored as Parquet in ``out``, by default
    ``out/notebooks/<experiment>-<size>`` of the repository, started afresh), and return its
    :class:`~hitab_dsl.experiments.report.ExperimentReport`: the series the figure draws
    (:func:`hitab_dsl.experiments.report.figure`) and the file's comparisons as the paper
    tests them (:func:`hitab_dsl.experiments.report.markdown`)."""
    from hitab_dsl.experiments import load_experiment
    from hitab_dsl.experiments import report
    from hitab_dsl.experiments.run import run_experiment as run
    from hitab_dsl.notebook.where import library_folder

    chosen = SIZES[size] if isinstance(size, str) else size
    label = size if isinstance(size, str) else f"{chosen.runs}x{chosen.steps}"
    spec = load_experiment(library_folder("forage") / "experiments" / f"{experiment}.toml") \
        .with_sizes(chosen.runs, chosen.steps)
    folder = Path(out) if out is not None else \
        library_folder("forage").parents[1] / "out" / "notebooks" / f"{experiment}-{label}"

    said: list[tuple[int, float]] = []

    def tell(state) -> None:  # a line when a run is stored, and every 10 s between
        if progress is None or (said and said[-1][0] == state.runs_done and
                                state.elapsed - said[-1][1] < 10):
            return
        said.append((state.runs_done, state.elapsed))
        progress(f"{experiment}: {state.runs_done}/{state.runs_total} runs, "
                 f"{100 * state.fraction:.0f}% of the work, {state.elapsed:.0f} s")

    run(spec, folder, fresh=True, workers=workers, progress=tell)
    return report.summarize(folder)


# ---- hierarchies in motion -------------------------------------------------------------------


def record_run(library: m.Library | Program, config: str | Path, layout: str, steps: int, *,
               every: int = 10, seed: int = 0, substitute: Mapping[str, str] | None = None,
               ) -> tuple[Any, list[Any]]:
    """Run ``layout`` on the world of ``config`` for ``steps`` ticks and record a frame every
    ``every`` ticks (the first at tick 0), agents labelled by their top-level state (patrol
    robots under a controller: by the HFA they were directed to run). Returns (world, frames)
    for :func:`hitab_dsl.viz.world_plot.to_html` or ``animate_forage``."""
    from hitab_dsl.viz.world_plot import snapshot, snapshot_patrol, top_hfas, top_states

    program = library if isinstance(library, Program) else Program(library,
                                                                    substitute=substitute)
    world_config = load_world_config(config)
    world_seed, run_seed = np.random.SeedSequence(seed).spawn(2)
    patrol = world_config.__class__.__name__ == "PatrolConfig"
    world = PatrolWorld(world_config, seed=world_seed) if patrol \
        else ForageWorld(world_config, seed=world_seed)
    run = HierarchyInterpreter(program, layout, world, seed=run_seed)
    directed = patrol and len(run.levels) > 0

    def frame(record: Any) -> Any:
        if record is None:
            labels = [run.agents.agents[a].code.hfa.name if directed else run.agents.stack(a)[0]
                      for a in range(world.agent_count)]
        else:
            labels = top_hfas(record) if directed else top_states(record)
        return snapshot_patrol(world, labels) if patrol else snapshot(world, labels)

    frames = [frame(None)]
    for tick in range(1, steps + 1):
        record = run.step().agents
        if tick % every == 0:
            frames.append(frame(record))
    return world, frames


# ---- the patrol finding (section 4) -----------------------------------------------------------

INDEPENDENT, CONTROLLED = "FourIndependentRobots", "FourRobotsUnderController"


def running(run: HierarchyInterpreter, robot: int) -> str | None:
    """What robot ``robot`` is running, as ``"Attack(Intruder)"``, ``"RunAway(Boss)"``,
    ``"Disperse"``..., the outermost such HFA in its stack (None if none)."""
    instance = run.agents.agents[robot]
    while instance is not None:
        name = instance.code.hfa.name
        if name in ("Attack", "RunAway"):
            return f"{name}({instance.bindings['C'].value})"
        if name == "Disperse":
            return name
        instance = instance.child
    return None


@dataclass(frozen=True)
class IntruderRun:
    layout: str
    seed: int
    appeared: int
    captured: int | None
    saw: int  # robots that had the intruder in view before the capture
    joined: int  # robots that ran Attack(Intruder) before the capture
    searching_after: int  # robot-ticks spent in Attack(Intruder) after the capture
    home: int  # robots that reached the home base after the capture
    resumed: bool  # the controller went back to Roam after everyone was home
    capture_gap: float  # bumper-to-intruder distance of the capturer at the capture (m)


def intruder_run(program: Program, layout: str, seed: int, *, ticks: int = 600,
                 config: str | Path | None = None) -> IntruderRun:
    """One intruder, no boss, ``ticks`` ticks of ``layout`` in the patrol world: the numbers
    the paper's finding of section 4 is about (see :class:`IntruderRun`)."""
    from hitab_dsl.notebook.where import library_folder

    path = Path(config) if config is not None else \
        library_folder("patrol") / "worlds" / "patrol.toml"
    shipped = load_world_config(path)
    world_config = replace(shipped, boss=None,
                           intruder=replace(shipped.intruder, count=1, first=(30, 60)))
    world = PatrolWorld(world_config, seed=seed)
    run = HierarchyInterpreter(program, layout, world, seed=seed)
    saw: set[int] = set()
    joined: set[int] = set()
    home: set[int] = set()
    searching_after = 0
    resumed = False
    gap = float("nan")
    for _ in range(ticks):
        seen = world.blob("Intruder")[1] > 0  # what the robots see this tick
        before = world.intruder_position.copy()
        step = run.step()
        capture = world.captures[0] if world.captures else None
        done = capture is not None and capture.captured is not None
        if done and capture.captured == step.tick:
            here = world.position[capture.robot]
            gap = float(np.linalg.norm(here - before)) - world_config.robot_radius \
                - world_config.intruder.radius
        for robot, record in enumerate(step.agents.agents):
            doing = running(run, robot)
            if capture is not None and not (done and step.tick > capture.captured):
                saw.update([robot] if seen[robot] else [])
                if doing == "Attack(Intruder)":
                    joined.add(robot)
            elif done:
                searching_after += doing == "Attack(Intruder)"
                if doing == "Attack(HomeBase)" and "done" in record.flags:
                    home.add(robot)
        if done and len(home) == 4 and step.controllers \
                and step.controllers[0].states[-1] == "Roam":
            resumed = True
    capture = world.captures[0]
    return IntruderRun(layout, seed, capture.appeared, capture.captured, len(saw), len(joined),
                       searching_after, len(home), resumed, gap)


def finding_table(runs: Sequence[IntruderRun]) -> str:
    """The runs of :func:`intruder_run` as an HTML table."""
    rows = ["<tr><th>layout</th><th>seed</th><th>intruder at</th><th>captured at</th>"
            "<th>saw it</th><th>joined</th><th>robot-ticks searching after</th>"
            "<th>went home</th></tr>"]
    for r in runs:
        rows.append(f"<tr><td>{r.layout}</td><td>{r.seed}</td><td>{r.appeared}</td>"
                    f"<td>{r.captured}</td><td>{r.saw}</td><td>{r.joined}</td>"
                    f"<td>{r.searching_after}</td><td>{r.home}</td></tr>")
    return "<table>" + "".join(rows) + "</table>"


__all__ = ["CONTROLLED", "EXPERIMENTS", "ExperimentResult", "INDEPENDENT", "IntruderRun",
           "SIZES", "SIZE_VARIABLE", "Size", "TRAINED_FORAGE", "TTest", "Treatment",
           "collected_figure", "comparisons", "default_size", "final_tests", "finding_table",
           "intruder_run", "record_run", "run_experiment", "running", "tests_table"]
