"""What the research notebooks compute: small runs of the paper's experiments, their figures
and t-tests, animations of hierarchies, and the patrol finding of section 4.

The notebooks only call these functions and show what they return, so everything a notebook
shows is package code, tested.

**The experiments (notebook 04).** :data:`EXPERIMENTS` lists the treatments of section 5.1;
:func:`run_experiment` runs each treatment's runs with
:class:`~hitab_dsl.engine.simulation.Simulation` — the batched engine, which gives the
reference interpreter's numbers tick for tick — at a size of :data:`SIZES` (``small`` by
default: 10 runs x 10,000 steps per treatment, a minute or two once the engine's kernels are
compiled; ``paper`` is section 5.1's 100 runs x 100,000 steps). :func:`collected_figure` draws
the mean boxes collected over time with a 95% band (the paper's Figures 5-7),
:func:`final_tests` the Bonferroni-corrected two-tailed Welch t-tests at the final step. This
stands in for the experiments runner (``hitab experiment`` / ``hitab report``, on Dask, results
in Parquet) that arrives later: the notebook then calls that API instead, with the same
treatments.

**Hierarchies (notebooks 03, 05).** :func:`record_run` runs a layout and records frames for an
animation (:func:`hitab_dsl.viz.world_plot.to_html`).

**The patrol finding (notebook 05).** :func:`intruder_run` measures, in one seeded run, who saw
the intruder, who joined the attack, who kept searching after the capture and who went home;
``tests/test_patrol_finding.py`` asserts the paper's finding over it.
"""

from __future__ import annotations

import math
import warnings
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


@dataclass(frozen=True)
class Treatment:
    """One structure of an experiment, hand-coded or trained."""

    experiment: str  # "exp1": library/forage/worlds/exp1.toml
    layout: str
    trained: bool = False

    @property
    def label(self) -> str:
        return f"{self.layout} ({'trained' if self.trained else 'hand-coded'})"


def _both(experiment: str, *layouts: str) -> tuple[Treatment, ...]:
    return tuple(Treatment(experiment, layout, trained) for trained in (False, True)
                 for layout in layouts)


#: The treatments of section 5.1, and the pairs each experiment compares at the final step.
EXPERIMENTS: dict[str, tuple[Treatment, ...]] = {
    "exp1": _both("exp1", "Swarm50", "Groups10x5"),
    "exp2": _both("exp2", "Groups10x5", "TwoLevel2x5x5"),
    "exp3": _both("exp3", "Swarm625", "FourLevel625"),
}


def comparisons(experiment: str) -> list[tuple[Treatment, Treatment]]:
    """The pairs the paper compares: each structure against the other (hand-coded, trained),
    and each structure hand-coded against trained."""
    treatments = EXPERIMENTS[experiment]
    layouts = list(dict.fromkeys(t.layout for t in treatments))
    pairs = []
    for trained in (False, True):
        pairs.append((Treatment(experiment, layouts[0], trained),
                      Treatment(experiment, layouts[1], trained)))
    for layout in layouts:
        pairs.append((Treatment(experiment, layout, False), Treatment(experiment, layout, True)))
    return pairs


@dataclass(frozen=True)
class ExperimentResult:
    """Boxes collected over time: ``collected[treatment]`` is (runs, steps), tick 1 first."""

    experiment: str
    size: Size
    seed: int
    collected: dict[Treatment, np.ndarray]
    engines: dict[Treatment, str] = field(default_factory=dict)  # which engine ran each

    def final(self, treatment: Treatment) -> np.ndarray:
        return self.collected[treatment][:, -1]


def run_experiment(experiment: str, size: str | Size = "small", *, seed: int = 0,
                   library: str | Path | None = None, engine: str = "auto",
                   progress: Callable[[str], None] | None = None) -> ExperimentResult:
    """Every treatment of ``experiment`` (``"exp1"``...), ``size.runs`` runs of
    ``size.steps`` steps each, with :class:`~hitab_dsl.engine.simulation.Simulation`
    (``engine="auto"``: the batched engine, or the reference interpreter where it cannot run a
    library). Treatment ``i`` runs the run indices ``i * runs`` to ``(i + 1) * runs - 1`` of
    master seed ``seed``, so treatments never share a run's seeds and any run can be rerun
    alone from ``(seed, index)``."""
    from hitab_dsl.engine.simulation import Simulation
    from hitab_dsl.notebook.where import library_folder

    chosen = SIZES[size] if isinstance(size, str) else size
    folder = Path(library) if library is not None else library_folder("forage")
    lib = load_library(folder)
    config = load_world_config(folder / "worlds" / f"{experiment}.toml")
    collected, engines = {}, {}
    for index, treatment in enumerate(EXPERIMENTS[experiment]):
        runs = list(range(index * chosen.runs, (index + 1) * chosen.runs))
        simulation = Simulation(lib, config, layout=treatment.layout, seed=seed, runs=runs,
                                engine=engine,
                                substitute=TRAINED_FORAGE if treatment.trained else None)
        simulation.run(chosen.steps)
        collected[treatment] = simulation.metric()
        engines[treatment] = simulation.engine
        if progress is not None:
            progress(f"{experiment} {treatment.label} ({simulation.engine} engine): final "
                     f"{collected[treatment][:, -1].tolist()}")
    return ExperimentResult(experiment, chosen, seed, collected, engines)


@dataclass(frozen=True)
class TTest:
    """A two-tailed Welch t-test at the final step, Bonferroni-corrected over its family."""

    a: Treatment
    b: Treatment
    n_a: int
    n_b: int
    mean_a: float
    mean_b: float
    t: float  # nan when both samples are constant
    p: float
    p_corrected: float  # min(1, p * family size)
    significant: bool  # p_corrected < alpha
    effect: float  # Cohen's d (pooled standard deviation); nan when it is 0
    difference_ci: tuple[float, float]  # 95% CI of mean_b - mean_a (Welch)


def final_tests(result: ExperimentResult, alpha: float = 0.05) -> list[TTest]:
    """The paper's tests for ``result.experiment`` (:func:`comparisons`), at its final step."""
    from scipy import stats

    pairs = [p for p in comparisons(result.experiment) if p[0] in result.collected
             and p[1] in result.collected]
    out = []
    for a, b in pairs:
        x, y = result.final(a).astype(float), result.final(b).astype(float)
        if np.ptp(x) == 0 and np.ptp(y) == 0:  # no spread: equal means differ by nothing,
            t = math.nan if x[0] == y[0] else math.copysign(math.inf, x[0] - y[0])
            p = math.nan if x[0] == y[0] else 0.0  # unequal ones for certain
        else:
            with np.errstate(all="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # one constant sample is fine
                test = stats.ttest_ind(x, y, equal_var=False)
            t, p = float(test.statistic), float(test.pvalue)
        corrected = min(1.0, p * len(pairs)) if not math.isnan(p) else math.nan
        pooled = math.sqrt((x.var(ddof=1) + y.var(ddof=1)) / 2) if len(x) > 1 and len(y) > 1 \
            else math.nan
        effect = (y.mean() - x.mean()) / pooled if pooled and not math.isnan(pooled) \
            else math.nan
        low, high = _welch_ci(x, y)
        out.append(TTest(a, b, len(x), len(y), float(x.mean()), float(y.mean()), t, p,
                         corrected, bool(corrected < alpha) if not math.isnan(corrected)
                         else False, float(effect), (low, high)))
    return out


def _welch_ci(x: np.ndarray, y: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    from scipy import stats

    if len(x) < 2 or len(y) < 2:
        return math.nan, math.nan
    vx, vy = x.var(ddof=1) / len(x), y.var(ddof=1) / len(y)
    diff = float(y.mean() - x.mean())
    if vx + vy == 0:
        return diff, diff
    dof = (vx + vy) ** 2 / (vx ** 2 / (len(x) - 1) + vy ** 2 / (len(y) - 1))
    half = float(stats.t.ppf(0.5 + level / 2, dof) * math.sqrt(vx + vy))
    return diff - half, diff + half


def tests_table(tests: Sequence[TTest]) -> str:
    """The t-tests as an HTML table (what the notebook shows)."""
    def number(value: float, digits: int = 3) -> str:
        return "&ndash;" if math.isnan(value) else f"{value:.{digits}g}"

    rows = ["<tr><th>A</th><th>B</th><th>n</th><th>mean A</th><th>mean B</th><th>t</th>"
            "<th>p</th><th>p (Bonferroni)</th><th>d</th><th>95% CI of B &minus; A</th>"
            "<th>significant</th></tr>"]
    for s in tests:
        rows.append(f"<tr><td>{s.a.label}</td><td>{s.b.label}</td><td>{s.n_a}/{s.n_b}</td>"
                    f"<td>{s.mean_a:.2f}</td><td>{s.mean_b:.2f}</td><td>{number(s.t)}</td>"
                    f"<td>{number(s.p)}</td><td>{number(s.p_corrected)}</td>"
                    f"<td>{number(s.effect)}</td><td>{number(s.difference_ci[0])} .. "
                    f"{number(s.difference_ci[1])}</td>"
                    f"<td>{'yes' if s.significant else 'no'}</td></tr>")
    return "<table>" + "".join(rows) + "</table>"


def collected_figure(result: ExperimentResult, ax: Any = None) -> Any:
    """Mean boxes collected over time per treatment, with a 95% band over runs (the paper's
    Figures 5-7); a matplotlib Figure (no pyplot)."""
    from matplotlib.figure import Figure

    if ax is None:
        ax = Figure(figsize=(7, 4), layout="constrained").add_subplot()
    for treatment, runs in result.collected.items():
        ticks = np.arange(1, runs.shape[1] + 1)
        mean = runs.mean(axis=0)
        line, = ax.plot(ticks, mean, label=treatment.label,
                        linestyle="--" if treatment.trained else "-")
        if runs.shape[0] > 1:
            half = 1.96 * runs.std(axis=0, ddof=1) / math.sqrt(runs.shape[0])
            ax.fill_between(ticks, mean - half, mean + half, color=line.get_color(),
                            alpha=0.15, linewidth=0)
    ax.set_xlabel("step")
    ax.set_ylabel("boxes collected (mean)")
    ax.set_title(f"{result.experiment}: {result.size.runs} runs x {result.size.steps} steps per "
                 "treatment")
    ax.legend(fontsize=8)
    return ax.figure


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
