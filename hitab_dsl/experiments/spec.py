"""Experiment files: the paper's experiments as data (TOML), checked strictly.

::

    name = "exp1"
    title = "Experiment 1: 1-level hierarchies against a swarm"
    library = ".."               # the library folder, relative to this file
    runs = 100                   # per treatment
    steps = 100000               # ticks per run
    seed = 2015                  # the master seed
    sample_every = 1000          # ticks between samples of the metric (the last tick always)
    batch = 25                   # runs per task: one batched engine runs them together

    [[treatments]]
    name = "groups-trained"      # a short name: file names, comparisons
    label = "Groups10x5, trained"
    world = "../worlds/exp1.toml"
    layout = "Groups10x5"        # or hfa = "Forage" (and arguments = { X = "Deposit" })
    behaviors = "trained"        # "hand-coded" (default) or "trained": every trained HFA stands
                                 # in for the one it was trained from

    [grid.world]                 # optional: every treatment in every cell of a grid
    arena = [225.0, 300.0]       # (hitab_dsl.experiments.grid)

    [[comparisons]]              # the pairwise tests the report makes at the final tick
    a = "groups-trained"
    b = "swarm-trained"
    claim = "the hierarchy beats the swarm (trained)"

Every problem comes back at once as a :class:`~hitab_dsl.diagnostics.Diagnostic` with its line
(codes ``X1xx``, the same checks world configs get): ``X100`` TOML syntax or an unreadable file,
``X101`` unknown key (with close matches), ``X102`` wrong type, ``X104`` a count that is not a
positive integer, ``X107`` a bad seed, ``X110`` a treatment that names no world, both or neither
of ``hfa`` and ``layout``, an unknown HFA or layout, a world whose agent count is not the
layout's, or duplicate names, ``X111`` a comparison naming an unknown treatment, ``X112`` no
treatment, ``X113`` a library that does not load cleanly, ``X114`` a world config with errors
(its own diagnostics follow), ``X115`` a bad ``[grid]`` and ``X116`` a grid value or cell
that does not make a world or treatment that checks (:mod:`hitab_dsl.experiments.grid`).

A treatment's runs are seeded from the master seed, the treatment's name and the run's index
(:meth:`Experiment.seed_of`), so any run can be rerun alone and gives the same series, and two
treatments never share a run's numbers.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from hitab_dsl.diagnostics import Diagnostic, HitabError, Span, did_you_mean
from hitab_dsl.experiments.grid import Grid, cell_id, cell_label, read_grid, value_text
from hitab_dsl.model import load_library
from hitab_dsl.model import model as m
from hitab_dsl.reading import EXPERIMENT_BYTES, UnreadableInput, read_text
from hitab_dsl.worlds.config import (MAX_CONFIG_BYTES, PatrolConfig, TomlChecker, WorldConfig,
                                     check_world_config, parse_toml, preset_keys)

_TOP = ("name", "title", "library", "runs", "steps", "seed", "sample_every", "batch", "metric",
        "treatments", "comparisons", "grid")
_TREATMENT = ("name", "label", "world", "layout", "hfa", "arguments", "behaviors", "preset")
_COMPARISON = ("a", "b", "claim")
BEHAVIORS = ("hand-coded", "trained")
METRICS = {"forage": "collected", "patrol": "captured"}


@dataclass(frozen=True)
class Treatment:
    name: str
    label: str
    world: Path
    world_text: str
    config: WorldConfig
    layout: str | None = None
    hfa: str | None = None
    arguments: dict[str, Any] = field(default_factory=dict)
    behaviors: str = "hand-coded"

    @property
    def agents(self) -> int:
        return self.config.robots if isinstance(self.config, PatrolConfig) else self.config.agents

    @property
    def what(self) -> str:
        return f"layout {self.layout}" if self.layout else f"HFA {self.hfa}"

    program_digest: str = ""  # what runs: the compiled plan's digest (see digest())
    # A grid cell's world keys set over the config text, as JSON ({} outside a grid).
    world_overrides: str = ""

    def digest(self) -> str:
        """What the treatment's results depend on: its definition, its world's config text (and
        a grid cell's keys over it) and the program it runs (the batched engine's plan,
        compiled from the library with the stand-ins it asks for), so an edit elsewhere in the
        library leaves it unchanged."""
        text = repr((self.name, self.layout, self.hfa, sorted(self.arguments.items()),
                     self.behaviors)) + "\n" + self.world_text + "\n" + self.program_digest
        if self.world_overrides:
            text += "\n" + self.world_overrides
        return hashlib.sha256(text.encode()).hexdigest()

    def overrides(self) -> dict[str, Any]:
        return json.loads(self.world_overrides) if self.world_overrides else {}


@dataclass(frozen=True)
class Cell:
    """One combination of a grid's values, with the treatments as they run there. An
    experiment without a grid has one cell, with no values and the id ``""``."""

    id: str
    index: int
    values: dict[str, Any]
    treatments: tuple[Treatment, ...]

    @property
    def label(self) -> str:
        return cell_label(self.values) if self.values else "(no grid)"

    def treatment(self, name: str) -> Treatment:
        return next(t for t in self.treatments if t.name == name)


@dataclass(frozen=True)
class Comparison:
    a: str
    b: str
    claim: str = ""


@dataclass(frozen=True)
class Experiment:
    path: Path
    text: str
    name: str
    title: str
    library_path: Path
    library: m.Library
    runs: int
    steps: int
    seed: int
    sample_every: int
    batch: int
    metric: str
    treatments: tuple[Treatment, ...]
    comparisons: tuple[Comparison, ...]
    grid: Grid | None = None
    cells: tuple[Cell, ...] = ()  # the grid's cells, or the one cell of an experiment without

    @property
    def swept(self) -> bool:
        return self.grid is not None

    def with_sizes(self, runs: int | None = None, steps: int | None = None) -> "Experiment":
        """The same experiment with fewer or more runs or steps (``--runs``, ``--steps``)."""
        return replace(self, runs=runs or self.runs, steps=steps or self.steps)

    def treatment(self, name: str) -> Treatment:
        return next(t for t in self.treatments if t.name == name)

    def sample_ticks(self) -> list[int]:
        """The ticks the metric is sampled at: every ``sample_every``, and the last."""
        ticks = list(range(self.sample_every, self.steps + 1, self.sample_every))
        if not ticks or ticks[-1] != self.steps:
            ticks.append(self.steps)
        return ticks

    def treatment_seed(self, treatment: str) -> np.random.SeedSequence:
        """The sequence a treatment's runs are spawned from: the master seed and a number made
        from the treatment's name (not its position in the file)."""
        key = int.from_bytes(hashlib.sha256(treatment.encode()).digest()[:4], "big")
        return np.random.SeedSequence(self.seed, spawn_key=(key,))

    def seed_of(self, treatment: str, run: int) -> tuple[int, tuple[int, ...]]:
        """(entropy, spawn key) of one run: ``SeedSequence(entropy, spawn_key=key)``."""
        base = self.treatment_seed(treatment)
        return int(self.seed), (*base.spawn_key, run)

    def library_hash(self) -> str:
        return library_hash(self.library, self.library_path)

    def file_hash(self) -> str:
        return hashlib.sha256(self.text.encode()).hexdigest()


def library_hash(library: m.Library, root: Path) -> str:
    """A hash of every file of a library: its path below ``root`` and its text."""
    h = hashlib.sha256()
    for path in sorted(library.files, key=lambda p: str(Path(p).resolve())):
        resolved = Path(path).resolve()
        name = resolved.relative_to(root) if resolved.is_relative_to(root) else resolved.name
        h.update(str(name).encode() + b"\0" + library.files[path].encode() + b"\0")
    return h.hexdigest()


def library_texts(library: m.Library, root: Path) -> dict[str, str]:
    """The library's files as {path below ``root``: text}: what a task ships to a worker."""
    out = {}
    for path, text in library.files.items():
        resolved = Path(path).resolve()
        out[str(resolved.relative_to(root) if resolved.is_relative_to(root)
                else resolved.name)] = text
    return out


def load_experiment(path: str | Path, *, preset: str | None = None) -> Experiment:
    """Read and check an experiment file; raises HitabError carrying every diagnostic.
    ``preset``: the reading of the world (``hitab experiment --preset``) for every treatment
    that names none."""
    path = Path(path)
    try:
        text = read_text(path, EXPERIMENT_BYTES)
    except UnreadableInput as error:
        raise HitabError([Diagnostic("X100", f"cannot read the experiment file: it "
                                     f"{error.reason}", str(path),
                                     hint="an experiment file is a short TOML file")]) from None
    except OSError as error:
        raise HitabError([Diagnostic("X100", f"cannot read the experiment file: "
                                     f"{error.strerror or error}", str(path))]) from None
    experiment, diagnostics = check_experiment(text, path, preset=preset)
    if experiment is None:
        raise HitabError(diagnostics)
    return experiment


def check_experiment(text: str, path: Path, *, preset: str | None = None
                     ) -> tuple[Experiment | None, list[Diagnostic]]:
    data, diagnostics = parse_toml(text, str(path))
    if data is None:
        return None, [Diagnostic("X100", d.message, d.path, d.span, d.hint) for d in diagnostics]
    if preset is not None and isinstance(data.get("treatments"), list):
        for entry in data["treatments"]:
            if isinstance(entry, dict):
                entry.setdefault("preset", preset)
    checker = TomlChecker(text, str(path))
    checker.unknown(data, _TOP, ())
    name = _string(checker, data, "name", path.stem)
    title = _string(checker, data, "title", name)
    runs = checker.positive_int(data, "runs", 100)
    steps = checker.positive_int(data, "steps", 100_000)
    sample_every = checker.positive_int(data, "sample_every", 1000)
    batch = checker.positive_int(data, "batch", 25)
    seed = data.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        checker.error("C107", ("seed",), f"must be a non-negative integer, not {seed!r}")
        seed = 0
    library_path = (path.parent / _path(checker, data, "library", ".")).resolve()
    library = load_library(library_path)
    if not library.ok:
        first = library.errors[0]
        checker.error("X113", ("library",), f"the library {library_path} has "
                      f"{len(library.errors)} error(s); first: {first.location()}: "
                      f"{first.message}", "run `hitab validate` on it")
    plans: dict = {}  # program digests by what they depend on: cells share them
    treatments = _treatments(checker, data, path, library, plans=plans)
    names = [t.name for t in treatments]
    comparisons = []
    raw = data.get("comparisons", [])
    if not isinstance(raw, list):
        checker.error("C102", ("comparisons",), "must be an array of tables: [[comparisons]]")
        raw = []
    for index, entry in enumerate(raw):
        if not isinstance(entry, dict):
            checker.error("C102", ("comparisons", index), f"must be a table, not {entry!r}")
            continue
        checker.unknown(entry, _COMPARISON, ("comparisons", index))
        a = _string(checker, entry, "a", "", ("comparisons", index))
        b = _string(checker, entry, "b", "", ("comparisons", index))
        for key, value in (("a", a), ("b", b)):
            if value not in names:
                checker.error("X111", ("comparisons", index, key), f"no treatment `{value}`",
                              did_you_mean(value, names) or "treatments: " + ", ".join(names))
        comparisons.append(Comparison(a, b, _string(checker, entry, "claim", "",
                                                    ("comparisons", index))))
    metric = data.get("metric")
    worlds = {type(t.config).__name__ for t in treatments}
    expected = {"PatrolConfig": "captured"}.get(next(iter(worlds), ""), "collected")
    if metric is None:
        metric = expected
    elif metric not in METRICS.values() or (treatments and metric != expected):
        checker.error("X102", ("metric",), f"the worlds of this experiment count `{expected}`, "
                      f"not {metric!r}", f'write metric = "{expected}" or leave it out')
    if len(worlds) > 1:
        checker.error("X110", ("treatments",), "treatments of one experiment run in one kind "
                      "of world", "split the file")
    grid = read_grid(data["grid"], checker, names) if "grid" in data else None
    diagnostics = [_recode(d) for d in checker.items]
    if diagnostics:
        return None, diagnostics
    if grid is None:
        cells = (Cell("", 0, {}, tuple(treatments)),)
    else:
        cells, diagnostics = _cells(grid, data, text, path, library, plans)
        if diagnostics:
            return None, diagnostics
    return Experiment(path, text, name, title, library_path, library, runs, steps, seed,
                      sample_every, batch, metric, tuple(treatments), tuple(comparisons),
                      grid, cells), []


MAX_CELL_ERRORS = 5
"""Cells whose problems are listed one by one; the rest are counted."""


def _cells(grid: Grid, data: dict, text: str, path: Path, library: m.Library,
           plans: dict) -> tuple[tuple[Cell, ...], list[Diagnostic]]:
    """Every cell of ``grid`` with its treatments checked as the file's own are. Each value is
    first checked alone, so a problem is located at its factor; combinations are checked
    after (a problem of one is located at ``[grid]``, naming the cell)."""
    locate = TomlChecker(text, str(path))
    diagnostics: list[Diagnostic] = []
    for factor in grid.factors:
        line = locate.line_of(factor.where)
        for value in factor.values:
            _, problems = _cell_treatments({factor.name: value}, data, text, path, library,
                                           plans)
            diagnostics += [_located(d, f"`{factor.name}` = {value_text(value)}", path, line)
                            for d in problems]
    if diagnostics:
        return (), diagnostics
    cells = []
    line = locate.line_of(("grid",))
    failing = 0
    for index, values in enumerate(grid.cells()):
        treatments, problems = _cell_treatments(values, data, text, path, library,
                                                plans)
        if problems:
            failing += 1
            if failing <= MAX_CELL_ERRORS:
                diagnostics += [_located(d, f"the cell {cell_label(values)}", path, line)
                                for d in problems]
            continue
        cells.append(Cell(cell_id(values), index, values, treatments))
    if failing > MAX_CELL_ERRORS:
        diagnostics.append(Diagnostic("X116", f"and {failing - MAX_CELL_ERRORS} more cells "
                                      "with problems", str(path), Span(line, 1, line, 1)))
    return tuple(cells), diagnostics


def _cell_treatments(values: dict[str, Any], data: dict, text: str, path: Path,
                     library: m.Library, plans: dict) -> tuple[tuple[Treatment, ...],
                                                               list[Diagnostic]]:
    """The file's treatments with a cell's values set: its world keys over every treatment's
    world, its treatment fields over every treatment or the one it names."""
    import copy

    overrides = {name.split(".", 1)[1]: value for name, value in values.items()
                 if name.startswith("world.")}
    entries = copy.deepcopy(data.get("treatments", []))
    for name, value in values.items():
        parts = name.split(".")
        if parts[0] != "treatments":
            continue
        for entry in entries:
            if len(parts) == 2 or entry.get("name") == parts[1]:
                entry[parts[-1]] = copy.deepcopy(value)
                if parts[-1] in ("layout", "hfa"):  # one of the two replaces the other
                    entry.pop("hfa" if parts[-1] == "layout" else "layout", None)
    checker = TomlChecker(text, str(path))
    treatments = _treatments(checker, {"treatments": entries}, path, library,
                             overrides=overrides, plans=plans)
    return tuple(treatments), [_recode(d) for d in checker.items]


def _located(d: Diagnostic, what: str, path: Path, line: int) -> Diagnostic:
    """A cell's problem, moved to the grid line that caused it."""
    return Diagnostic("X116", f"{what}: {d.message}", str(path),
                      Span(line, 1, line, 1) if line else Span(0, 0, 0, 0),
                      d.hint or "each value of a grid must make a world and treatment that "
                      "check on their own")


def _recode(d: Diagnostic) -> Diagnostic:
    """The shared checker speaks in world-config codes; experiment files use X1xx."""
    code = "X" + d.code[1:] if d.code.startswith("C") else d.code
    return Diagnostic(code, d.message, d.path, d.span, d.hint)


def _path(checker, table: dict, key: str, default: str) -> str:
    """A string naming a path: no NUL character (the system refuses it)."""
    value = _string(checker, table, key, default)
    if "\x00" in value:
        checker.error("X102", (key,), "a path cannot hold a NUL character")
        return default
    return value


def _string(checker, table: dict, key: str, default: str, prefix: tuple = ()) -> str:
    value = table.get(key, default)
    if not isinstance(value, str):
        checker.error("C102", (*prefix, key), f"must be a string, not {value!r}")
        return default
    return value


def _treatments(checker, data: dict, path: Path, library: m.Library, *,
                overrides: dict[str, Any] | None = None,
                plans: dict | None = None) -> list[Treatment]:
    raw = data.get("treatments", [])
    if not isinstance(raw, list):
        checker.error("C102", ("treatments",), "must be an array of tables: [[treatments]]")
        raw = []
    if not raw:
        checker.error("X112", ("treatments",) if "treatments" in data else (),
                      "an experiment needs at least one treatment",
                      '[[treatments]] name = "swarm", world = "...", layout = "Swarm50"')
    out: list[Treatment] = []
    seen: set[str] = set()
    for index, entry in enumerate(raw):
        where = ("treatments", index)
        if not isinstance(entry, dict):
            checker.error("C102", where, f"must be a table, not {entry!r}")
            continue
        checker.unknown(entry, _TREATMENT, where)
        name = _string(checker, entry, "name", f"treatment-{index}", where)
        if name in seen:
            checker.error("X110", (*where, "name"), f"a second treatment named `{name}`",
                          "give each treatment its own name")
        seen.add(name)
        behaviors = _string(checker, entry, "behaviors", "hand-coded", where)
        if behaviors not in BEHAVIORS:
            checker.error("X110", (*where, "behaviors"), f"must be one of {', '.join(BEHAVIORS)}"
                          f", not {behaviors!r}", did_you_mean(behaviors, BEHAVIORS))
        preset = entry.get("preset")
        cell_overrides = overrides
        if preset is not None:  # the reading of the world: over the file, under a grid cell
            try:
                cell_overrides = {**preset_keys(str(preset)), **(overrides or {})}
            except KeyError as error:
                checker.error("X110", (*where, "preset"), str(error.args[0]))
        layout, hfa = entry.get("layout"), entry.get("hfa")
        if (layout is None) == (hfa is None):
            checker.error("X110", where, "give exactly one of `layout` and `hfa`")
        for key, known in (("layout", library.layouts), ("hfa", library.all_hfas())):
            value = entry.get(key)
            if value is not None and (not isinstance(value, str) or value not in known):
                checker.error("X110", (*where, key), f"the library has no {key} `{value}`",
                              did_you_mean(str(value), known))
        arguments = entry.get("arguments", {})
        if not isinstance(arguments, dict):
            checker.error("C102", (*where, "arguments"), "must be a table: { X = \"Deposit\" }")
            arguments = {}
        if isinstance(hfa, str) and hfa in library.all_hfas() and library.ok:
            from hitab_dsl.runtime.interpreter import Program, RuntimeFault, top_bindings

            try:
                top_bindings(Program(library), library.hfa(hfa), arguments)
            except RuntimeFault as fault:
                checker.error("X110", (*where, "arguments"), str(fault))
        world_name = entry.get("world")
        if isinstance(world_name, str) and "\x00" in world_name:
            checker.error("X110", (*where, "world"), "a path cannot hold a NUL character")
            continue
        if not isinstance(world_name, str):
            checker.error("X110", (*where, "world"), "needs a world config file",
                          'world = "../worlds/exp1.toml"')
            continue
        world = (path.parent / world_name).resolve()
        try:
            world_text = read_text(world, MAX_CONFIG_BYTES)
        except UnreadableInput as error:
            checker.error("X114", (*where, "world"), f"cannot read {world}: it {error.reason}",
                          "a world config is a short TOML file")
            continue
        except OSError as error:
            checker.error("X114", (*where, "world"), f"cannot read {world}: "
                          f"{error.strerror or error}")
            continue
        config, problems = check_world_config(world_text, str(world), cell_overrides)
        if config is None and cell_overrides:  # a cell's or preset's keys over a world
            for problem in problems:
                checker.error("X114", (*where, "world"), f"{world.name}: {problem.message}",
                              problem.hint)
            continue
        if config is None:
            checker.error("X114", (*where, "world"), f"{world} has {len(problems)} error(s); "
                          f"first: {problems[0].location()}: {problems[0].message}",
                          "`hitab run` on it shows them all")
            continue
        agents = config.robots if isinstance(config, PatrolConfig) else config.agents
        if isinstance(layout, str) and layout in library.layouts and \
                library.layouts[layout].agents != agents:
            checker.error("X110", (*where, "layout"), f"layout `{layout}` has "
                          f"{library.layouts[layout].agents} agents; {world.name} has {agents}")
        treatment = Treatment(name, _string(checker, entry, "label", name, where), world,
                              world_text, config, layout if isinstance(layout, str) else None,
                              hfa if isinstance(hfa, str) else None, dict(arguments), behaviors,
                              world_overrides=json.dumps(cell_overrides, sort_keys=True)
                              if cell_overrides else "")
        if not checker.items and library.ok:
            key = (treatment.layout, treatment.hfa, json.dumps(treatment.arguments,
                                                               sort_keys=True),
                   treatment.behaviors, treatment.agents)
            if plans is None or key not in plans:
                digest = program_digest(library, treatment)
                if plans is None:
                    plans = {}
                plans[key] = digest
            treatment = replace(treatment, program_digest=plans[key])
        out.append(treatment)
    return out


def program_digest(library: m.Library, treatment: Treatment) -> str:
    """The digest of what a treatment runs: its batched-engine plan, or, where the batched
    engine cannot run it, the whole library's files."""
    from hitab_dsl.engine.check import trained_stand_ins
    from hitab_dsl.engine.plan import build_plan
    from hitab_dsl.runtime.interpreter import Program, RuntimeFault

    substitute = trained_stand_ins(library) if treatment.behaviors == "trained" else {}
    try:
        plan = build_plan(Program(library, substitute=substitute), treatment.agents,
                          hfa=treatment.hfa, arguments=treatment.arguments,
                          layout=treatment.layout)
    except RuntimeFault:
        return "library:" + hashlib.sha256(repr(sorted(library.files.items())).encode()) \
            .hexdigest()
    return plan.digest()


__all__ = ["BEHAVIORS", "Cell", "Comparison", "Experiment", "Treatment", "check_experiment",
           "library_hash", "library_texts", "load_experiment"]
