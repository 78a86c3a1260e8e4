"""The conformance suite: fixtures that pin the rules of docs/semantics.md, and their runner.

A fixture is one TOML file in ``tests/conformance/`` named after its rule
(``S4-enter-restarts-child.toml``)::

    rule = "S4"
    description = "entering a state starts its sub-HFA in its start state"
    top = "Parent"                  # the HFA every agent runs
    arguments = { X = "Deposit" }   # optional: the top HFA's parameters (S8)
    leaves = "sample"               # optional: "sample" (default) or "argmax" (S9)
    draws = "block"                 # optional: S9's rule, "block" (default) or "sequence"
    seed = 0                        # optional (S9, S10)
    agents = 1                      # optional
    latches = { Pressed = "Press" } # optional: see ScriptedWorld
    source = '''
    behavior Forward;
    ...
    '''

    [[tick]]                        # one table per tick, in order; the run has as many ticks
    features = { Go = 1, "DistanceTo(Deposit)" = 2.5, Near = [0, 1] }  # set before deciding
    stack = ["A", "Inner"]          # every agent's stack after the tick, top to leaf
    behavior = "Forward"            # optional: the basic behavior as call text; "" for none
    flags = ["done"]                # optional: flags raised anywhere in the stack this tick
    entered = [true, true]          # optional: per level, was the state entered this tick
    columns = [[1.0], [0.0, 2.5]]   # optional: per level, the feature vector evaluated (S2)
    acts = [{ behavior = "Forward", agents = [0, 1] }]  # optional: the world.act calls

    [[tick.agent]]                  # instead of stack/behavior/flags/...: one table per agent
    stack = ["A"]

    [reproduce]                     # optional (S10): run again, and with another seed
    other_seed = 1                  # the state trace must differ with this seed

Features missing from a tick keep their last value (initially 0): the script is handed to a
:class:`~hitab_dsl.runtime.scripted.ScriptedWorld`. ``run_all`` runs every ``*.toml`` of a
folder on the :class:`~hitab_dsl.runtime.interpreter.ReferenceInterpreter`;
``python -m hitab_dsl.runtime.conformance [DIR]`` prints a table per rule and exits 1 on any
failure.
"""

from __future__ import annotations

import re
import sys
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

from hitab_dsl.language.parser import parse_text
from hitab_dsl.model import model as m
from hitab_dsl.model.loader import LoadedFiles
from hitab_dsl.model.resolve import resolve
from hitab_dsl.reading import EXPERIMENT_BYTES, read_text
from hitab_dsl.runtime.interpreter import ReferenceInterpreter, StepRecord
from hitab_dsl.runtime.scripted import ScriptedWorld, call_text

DEFAULT_DIR = Path(__file__).resolve().parents[2] / "tests" / "conformance"
RULES = tuple(f"S{i}" for i in range(1, 11))

_TOP_KEYS = {"rule", "description", "top", "arguments", "leaves", "draws", "seed", "agents",
             "latches", "source", "tick", "reproduce"}
_EXPECT_KEYS = {"stack", "behavior", "flags", "entered", "columns"}
_TICK_KEYS = {"features", "acts", "agent"} | _EXPECT_KEYS
_RULE = re.compile(r"^S([1-9]|10)$")


class FixtureError(ValueError):
    """A fixture file is malformed; the message names the file and what is wrong."""


# ---- fixtures ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Expect:
    """What one agent should show after a tick; None means not checked."""

    stack: tuple[str, ...] | None = None
    behavior: str | None = None  # call text; "" for no behavior
    flags: tuple[str, ...] | None = None
    entered: tuple[bool, ...] | None = None
    columns: tuple[tuple[float, ...], ...] | None = None


@dataclass(frozen=True)
class TickSpec:
    features: dict[str, Any]
    expect: tuple[Expect, ...]  # one per agent
    acts: tuple[tuple[str, tuple[int, ...]], ...] | None = None


@dataclass(frozen=True)
class Fixture:
    path: Path
    rule: str
    description: str
    source: str
    top: str
    arguments: dict[str, Any]
    leaves: str
    seed: int
    agents: int
    latches: dict[str, str]
    ticks: tuple[TickSpec, ...]
    other_seed: int | None = None
    reproduce: bool = False
    draws: str = "block"

    @property
    def name(self) -> str:
        return self.path.stem

    def script(self) -> list[dict[str, Any]]:
        return [t.features for t in self.ticks]


def fixture_paths(directory: str | Path | None = None) -> list[Path]:
    """Every fixture file of ``directory`` (default: the repository's tests/conformance)."""
    folder = Path(directory) if directory is not None else DEFAULT_DIR
    if not folder.is_dir():
        raise FileNotFoundError(f"no conformance folder at {folder}")
    return sorted(folder.glob("*.toml"))


def load_fixture(path: str | Path) -> Fixture:
    path = Path(path)
    try:
        data = tomllib.loads(read_text(path, EXPERIMENT_BYTES))  # a short TOML file
    except OSError as error:  # reading.UnreadableInput too
        raise FixtureError(f"{path}: cannot be read: {error.strerror or error}") from None
    except tomllib.TOMLDecodeError as error:
        raise FixtureError(f"{path}: not valid TOML: {error}") from None
    where = str(path)
    _no_unknown(data, _TOP_KEYS, where)
    for key in ("rule", "description", "source", "top", "tick"):
        if key not in data:
            raise FixtureError(f"{where}: missing `{key}`")
    rule = data["rule"]
    if not isinstance(rule, str) or not _RULE.match(rule):
        raise FixtureError(f"{where}: `rule` must be one of S1..S10, got {rule!r}")
    if not path.name.startswith(rule + "-"):
        raise FixtureError(f"{where}: the file name must start with `{rule}-`")
    agents = int(data.get("agents", 1))
    ticks = tuple(_tick(t, i, agents, where) for i, t in enumerate(data["tick"]))
    reproduce = data.get("reproduce")
    if reproduce is not None:
        _no_unknown(reproduce, {"other_seed"}, f"{where} [reproduce]")
    return Fixture(path, rule, data["description"], data["source"], data["top"],
                   dict(data.get("arguments", {})), data.get("leaves", "sample"),
                   int(data.get("seed", 0)), agents, dict(data.get("latches", {})), ticks,
                   None if reproduce is None or "other_seed" not in reproduce
                   else int(reproduce["other_seed"]), reproduce is not None,
                   str(data.get("draws", "block")))


def _no_unknown(table: dict[str, Any], known: set[str], where: str) -> None:
    unknown = sorted(set(table) - known)
    if unknown:
        raise FixtureError(f"{where}: unknown key(s) {', '.join(unknown)}; known: "
                           f"{', '.join(sorted(known))}")


def _expect(table: dict[str, Any], where: str) -> Expect:
    def tup(key: str) -> tuple[Any, ...] | None:
        return None if key not in table else tuple(table[key])

    columns = table.get("columns")
    behavior = table.get("behavior")
    if behavior is not None and not isinstance(behavior, str):
        raise FixtureError(f"{where}: `behavior` must be a string (\"\" for none)")
    return Expect(tup("stack"), behavior, tup("flags"), tup("entered"),
                  None if columns is None else tuple(tuple(float(v) for v in c) for c in columns))


def _tick(table: dict[str, Any], index: int, agents: int, path: str) -> TickSpec:
    where = f"{path} tick {index}"
    _no_unknown(table, _TICK_KEYS, where)
    common = {k: v for k, v in table.items() if k in _EXPECT_KEYS}
    if "agent" in table:
        if common:
            raise FixtureError(f"{where}: give either per-agent tables or {sorted(common)}")
        per = table["agent"]
        if len(per) != agents:
            raise FixtureError(f"{where}: {len(per)} agent tables for {agents} agents")
        for a in per:
            _no_unknown(a, _EXPECT_KEYS, where)
        expect = tuple(_expect(a, where) for a in per)
    else:
        expect = (_expect(common, where),) * agents
    acts = table.get("acts")
    return TickSpec(dict(table.get("features", {})), expect,
                    None if acts is None else tuple((a["behavior"], tuple(a["agents"]))
                                                    for a in acts))


def library_from_text(source: str, path: str = "<fixture>.hfa") -> m.Library:
    """Resolve a library from one file's text (no imports), without touching the disk."""
    loaded = LoadedFiles(None)
    result = parse_text(source, path)
    loaded.parsed[path] = result
    loaded.diagnostics.extend(result.diagnostics)
    loaded.imports[path] = []
    return resolve(loaded)


# ---- running ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Mismatch:
    tick: int
    agent: int
    what: str  # "stack", "behavior", "flags", "entered", "columns", "acts", "reproduce"
    expected: Any
    actual: Any
    stack_expected: tuple[str, ...] | None = None
    stack_actual: tuple[str, ...] | None = None

    def describe(self) -> str:
        text = f"tick {self.tick} agent {self.agent}: {self.what} expected {self.expected!r}, " \
               f"got {self.actual!r}"
        if self.what != "stack" and self.stack_actual is not None:
            text += f" (stack expected {self.stack_expected!r}, got {self.stack_actual!r})"
        return text


@dataclass
class FixtureResult:
    fixture: Fixture | None
    path: Path
    rule: str
    mismatches: list[Mismatch] = field(default_factory=list)
    error: str | None = None
    records: list[StepRecord] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return self.error is None and not self.mismatches

    def describe(self) -> str:
        if self.error is not None:
            return f"{self.path.name}: error: {self.error}"
        if self.mismatches:
            return f"{self.path.name}: {self.mismatches[0].describe()}"
        return f"{self.path.name}: passed"


def execute(fixture: Fixture, seed: int | None = None) -> tuple[list[StepRecord], ScriptedWorld]:
    """Run a fixture's library on a ScriptedWorld for as many ticks as it has."""
    library = library_from_text(fixture.source, fixture.path.with_suffix(".hfa").name)
    if not library.ok:
        first = library.errors[0]
        raise FixtureError(f"{first.location()}: error[{first.code}]: {first.message}")
    world = ScriptedWorld(fixture.script(), fixture.agents, latches=fixture.latches)
    interpreter = ReferenceInterpreter(library, fixture.top, world, arguments=fixture.arguments,
                                       seed=fixture.seed if seed is None else seed,
                                       leaves=fixture.leaves, draws=fixture.draws)
    return [interpreter.step() for _ in fixture.ticks], world


def check(fixture: Fixture, records: Sequence[StepRecord],
          world: ScriptedWorld) -> list[Mismatch]:
    """Every difference between a run and what the fixture expects, tick by tick."""
    out: list[Mismatch] = []
    for index, (spec, record) in enumerate(zip(fixture.ticks, records)):
        if record.tick != index:  # S1: tick numbers start at 0
            out.append(Mismatch(index, -1, "tick", index, record.tick))
        for agent, (expect, got) in enumerate(zip(spec.expect, record.agents)):
            actual = {
                "stack": got.states,
                "behavior": "" if got.behavior is None else call_text(got.behavior,
                                                                      got.arguments),
                "flags": got.flags,
                "entered": tuple(level.entered for level in got.levels),
                "columns": tuple(level.features for level in got.levels),
            }
            for what in ("stack", "behavior", "flags", "entered", "columns"):
                wanted = getattr(expect, what)
                if what == "flags" and wanted is not None:
                    wanted = tuple(sorted(wanted))
                if wanted is not None and wanted != actual[what]:
                    out.append(Mismatch(record.tick, agent, what, wanted, actual[what],
                                        expect.stack, got.states))
        if spec.acts is not None:  # S1: one call per (behavior, arguments); S1 fixes no order
            acts = sorted((a.text, a.agents) for a in world.acts_at(record.tick))
            wanted = sorted(spec.acts)
            if acts != wanted:
                out.append(Mismatch(record.tick, -1, "acts", wanted, acts))
    return out


def run_fixture(fixture: Fixture) -> FixtureResult:
    result = FixtureResult(fixture, fixture.path, fixture.rule)
    try:
        records, world = execute(fixture)
        result.records = records
        result.mismatches = check(fixture, records, world)
        if fixture.reproduce:  # S10: the same inputs give the same records
            again, _ = execute(fixture)
            if again != records:
                tick = next(i for i, (a, b) in enumerate(zip(records, again)) if a != b)
                result.mismatches.append(Mismatch(
                    tick, 0, "reproduce", "identical records on a second run", "different",
                    records[tick].agents[0].states, again[tick].agents[0].states))
        if fixture.other_seed is not None:
            other, _ = execute(fixture, seed=fixture.other_seed)
            if [tuple(a.states for a in r.agents) for r in other] == \
                    [tuple(a.states for a in r.agents) for r in records]:
                result.mismatches.append(Mismatch(
                    len(records) - 1, 0, "reproduce",
                    f"a different trace with seed {fixture.other_seed}", "the same trace"))
    except Exception as error:  # noqa: BLE001 - reported per fixture, the suite goes on
        result.error = f"{type(error).__name__}: {error}"
    return result


def run_all(directory: str | Path | None = None) -> list[FixtureResult]:
    """Load and run every fixture of ``directory``; a malformed file is a failed result."""
    results = []
    for path in fixture_paths(directory):
        try:
            fixture = load_fixture(path)
        except FixtureError as error:
            rule = path.name.split("-", 1)[0]
            results.append(FixtureResult(None, path, rule, error=str(error)))
            continue
        results.append(run_fixture(fixture))
    return results


# ---- the table --------------------------------------------------------------------------------


@dataclass(frozen=True)
class RuleRow:
    rule: str
    fixtures: int
    passed: int
    failed: int
    first_failure: str


def rule_table(results: Sequence[FixtureResult]) -> list[RuleRow]:
    """One row per rule S1..S10 (and any other rule a fixture names), in rule order."""
    names = list(RULES) + sorted({r.rule for r in results} - set(RULES))
    rows = []
    for rule in names:
        mine = [r for r in results if r.rule == rule]
        failed = [r for r in mine if not r.passed]
        rows.append(RuleRow(rule, len(mine), len(mine) - len(failed), len(failed),
                            failed[0].describe() if failed else ""))
    return rows


def format_table(rows: Sequence[RuleRow]) -> str:
    lines = [f"{'rule':<5} {'fixtures':>8} {'passed':>6} {'failed':>6}  first mismatch"]
    for row in rows:
        lines.append(f"{row.rule:<5} {row.fixtures:>8} {row.passed:>6} {row.failed:>6}  "
                     f"{row.first_failure}")
    total = sum(r.fixtures for r in rows)
    bad = sum(r.failed for r in rows)
    lines.append(f"{'all':<5} {total:>8} {total - bad:>6} {bad:>6}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) > 1 or any(a in ("-h", "--help") for a in args):
        print("usage: python -m hitab_dsl.runtime.conformance [DIR]\n"
              "Runs every conformance fixture (*.toml) of DIR (default tests/conformance).")
        return 0 if args and args[0] in ("-h", "--help") else 2
    try:
        results = run_all(args[0] if args else None)
    except FileNotFoundError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(format_table(rule_table(results)))
    failures = [r for r in results if not r.passed]
    for r in failures[1:]:
        print(f"  also failing: {r.describe()}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
