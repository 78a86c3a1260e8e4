"""The flattened product machine against the reference interpreter.

``hitab_dsl.runtime.flatten`` implements the rules of docs/semantics.md a second time, as a
table over every reachable configuration and every boolean input. Here random small libraries
(2-3 levels, 2-4 states per HFA, rules over 2-4 boolean features, ``raised(...)``, a flag
feature, flag states and once behaviors, parameters through the levels) and random feature
streams run on both; every tick's stack, behavior, flags and entered-levels must agree, for two
agents with different streams in one world.

``HITAB_FLATTEN_EXAMPLES=5000 pytest tests/test_flatten.py`` searches harder.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, note, settings
from hypothesis import strategies as st

from hitab_dsl.runtime.conformance import fixture_paths, library_from_text, load_fixture
from hitab_dsl.runtime.flatten import FlatMachine, Frame, NotFlattenable, Output, flatten
from hitab_dsl.runtime.interpreter import ReferenceInterpreter, StepRecord
from hitab_dsl.runtime.predicates import trace
from hitab_dsl.runtime.scripted import ScriptedWorld

EXAMPLES = int(os.environ.get("HITAB_FLATTEN_EXAMPLES", "200"))
CONFORMANCE = Path(__file__).parent / "conformance"

PRELUDE = """\
flag alarm;
target TA;
target TB;
behavior Act0;
behavior Act1;
behavior Once0 once;
behavior Fin raises done;
behavior FinOnce once raises done;
behavior Fail raises failed;
behavior Alarm once raises alarm;
behavior Move(X: target);
feature F0: boolean;
feature F1: boolean;
feature F2: boolean;
feature F3: boolean;
feature Near(X: target): boolean;
feature Done: boolean = raised(done);
"""
# Drawn with these weights: flag behaviors rarer, or every stack would restart all the time.
BASIC = ("Act0", "Act0", "Act1", "Act1", "Move", "Move", "Once0", "Once0", "Fin", "FinOnce",
         "Fail", "Alarm")
CALM = ("Act0", "Act1", "Move", "Once0")  # behaviors that raise nothing
FLAGS = ("done", "failed", "alarm")


# ---- random libraries -------------------------------------------------------------------------


@dataclass
class HfaSpec:
    name: str
    param: bool
    columns: list[str]  # as written in the features line
    refs: list[str]  # how rules refer to each column
    states: list[str]  # "state S1: Act0 raises done" bodies without `start`
    start: int
    any_rules: list[str]
    rules: dict[str, list[str]]

    def text(self) -> str:
        lines = [f"hfa {self.name}{'(X: target)' if self.param else ''} {{"]
        if self.columns:
            lines.append(f"    features {', '.join(self.columns)};")
        for i, body in enumerate(self.states):
            lines.append(f"    {'start ' if i == self.start else ''}state {body};")
        if self.any_rules:
            lines.append("    any {")
            lines += [f"        {r};" for r in self.any_rules]
            lines.append("    }")
        for state, rules in self.rules.items():
            if rules:
                lines.append(f"    from {state} {{")
                lines += [f"        {r};" for r in rules]
                lines.append("    }")
        lines.append("}")
        return "\n".join(lines)


@dataclass
class LibrarySpec:
    hfas: list[HfaSpec]  # top first

    @property
    def top(self) -> HfaSpec:
        return self.hfas[0]

    @property
    def arguments(self) -> dict[str, str]:
        return {"X": "TA"} if self.top.param else {}

    def text(self) -> str:
        return PRELUDE + "\n" + "\n\n".join(h.text() for h in reversed(self.hfas)) + "\n"


def _condition(draw: st.DrawFn, refs: list[str], flags: bool, depth: int = 0) -> str:
    # Mostly plain feature tests: random `not`/`or` trees are too often tautologies, and a
    # machine whose rules always hold (or never do) collapses to a couple of configurations.
    atoms = [*refs * 4, "true"]
    if flags:  # raised(...) only where a sub-HFA may raise it
        atoms += ["raised(done)"] * 3 + ["raised(failed)", "raised(alarm)"]
    if refs:
        atoms += [f"{refs[0]} == false"]
    kinds = ["atom"] * 6 + ["not", "and", "and", "or"] if depth < 2 else ["atom"]
    kind = draw(st.sampled_from(kinds))
    if kind == "atom":
        return draw(st.sampled_from(atoms))
    if kind == "not":
        return "not " + _condition(draw, refs, flags, 2)
    left = _condition(draw, refs, flags, depth + 1)
    right = _condition(draw, refs, flags, depth + 1)
    return f"({left} {kind} {right})"


@st.composite
def libraries(draw: st.DrawFn) -> LibrarySpec:
    features = ["F0", "F1", "F2", "F3"][:draw(st.integers(2, 4))]
    near = draw(st.booleans())  # a parameterized feature: Near(TA), Near(TB), Near(X)
    levels = draw(st.integers(2, 3))
    by_level: list[list[HfaSpec]] = []
    for level in reversed(range(levels)):  # the bottom first, so states can run lower HFAs
        count = 1 if level == 0 else draw(st.integers(1, 2))
        row = []
        for i in range(count):
            name = f"H{level}{'abc'[i]}"
            param = draw(st.booleans())
            target = "X" if param else draw(st.sampled_from(["TA", "TB"]))
            pool = [*features, "Done"] + ([f"Near({target})"] if near else [])
            columns = draw(st.lists(st.sampled_from(pool), unique=True, min_size=1,
                                    max_size=min(4, len(pool))))
            n_states = draw(st.integers(2, 4))
            names = [f"S{j}" for j in range(n_states)]
            lower = [h for lv in by_level for h in lv]
            below = by_level[-1] if by_level else []  # the level just below, preferred
            start = draw(st.integers(0, n_states - 1))
            # A flag state as the start state restarts the HFA every tick: allowed, but rare.
            flag_start = draw(st.integers(0, 9)) == 0
            states = []
            for index, state in enumerate(names):
                calm = index == start and not flag_start
                if lower and draw(st.integers(0, 9)) < 7:
                    child = draw(st.sampled_from(below * 3 + lower))
                    binding = child.name
                    if child.param:
                        choices = ["TA", "TB"] + (["X"] if param else [])
                        binding += f"(X = {draw(st.sampled_from(choices))})"
                else:
                    basic = draw(st.sampled_from(CALM if calm else BASIC))
                    binding = f"Move({target})" if basic == "Move" else basic
                if not calm and draw(st.integers(0, 9)) == 0:
                    binding += f" raises {draw(st.sampled_from(FLAGS))}"
                if index == (start + 1) % n_states and draw(st.booleans()):
                    binding = draw(st.sampled_from(["Fin", "FinOnce"]))  # done, for the parent
                states.append(f"{state}: {binding}")
            runs_hfa = {n: body.split(": ", 1)[1][:1] == "H" for n, body in zip(names, states)}

            def rule(source: str | None) -> str:
                # Another state mostly; now and then the state itself (a stay, S5).
                others = [n for n in names if n != source] * 4 + ([source] if source else [])
                flags = source is None or runs_hfa[source]
                return f"{_condition(draw, columns, flags)} -> {draw(st.sampled_from(others))}"

            any_rules = [rule(None) for _ in range(draw(st.integers(0, 1)))]
            rules = {s: [rule(s) for _ in range(draw(st.integers(1, 3)))] for s in names}
            row.append(HfaSpec(name, param, columns, columns, states, start, any_rules, rules))
        by_level.append(row)
    # Unreachable lower HFAs are harmless (a warning at most); the top is the level-0 one.
    hfas = [h for row in reversed(by_level) for h in row]
    return LibrarySpec(hfas)


# ---- running both -----------------------------------------------------------------------------


def observed(records: list[StepRecord], agent: int) -> list[Output]:
    return [Output(stack, behavior, flags,
                   tuple(level.entered for level in r.agents[agent].levels))
            for (stack, behavior, flags), r in zip(trace(records, agent), records)]


def run_interpreter(library, machine: FlatMachine, top: str, arguments: dict,
                    streams: list[list[int]]) -> list[StepRecord]:
    ticks = len(streams[0])
    script = [{name: [(stream[t] >> i) & 1 for stream in streams]
               for i, name in enumerate(machine.features)} for t in range(ticks)]
    world = ScriptedWorld(script, agents=len(streams))
    interpreter = ReferenceInterpreter(library, top, world, arguments=arguments)
    return interpreter.run(ticks)


def first_difference(a: list[Output], b: list[Output]) -> int | None:
    return next((i for i, (x, y) in enumerate(zip(a, b)) if x != y), None)


@settings(max_examples=EXAMPLES, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(spec=libraries(), data=st.data())
def test_interpreter_agrees_with_the_flat_machine(spec: LibrarySpec, data: st.DataObject) -> None:
    text = spec.text()
    note(text)
    library = library_from_text(text, "random.hfa")
    assert library.ok, [d.message for d in library.errors]
    machine = flatten(library, spec.top.name, arguments=spec.arguments)
    width = 1 << len(machine.features)
    ticks = data.draw(st.integers(30, 60), label="ticks")
    streams = [data.draw(st.lists(st.integers(0, width - 1), min_size=ticks, max_size=ticks),
                         label=f"agent {a} inputs") for a in range(2)]
    records = run_interpreter(library, machine, spec.top.name, spec.arguments, streams)
    for agent, stream in enumerate(streams):
        expected = machine.run(stream)
        actual = observed(records, agent)
        tick = first_difference(expected, actual)
        if tick is not None:
            note(f"inputs {machine.features}: " + ", ".join(
                str(machine.assignment(v)) for v in stream[:tick + 1]))
        assert tick is None, (f"agent {agent} tick {tick}: flat {expected[tick]} "
                              f"!= interpreter {actual[tick]}")


# ---- the flat machine on its own --------------------------------------------------------------


def test_once_flag_machine_is_three_configurations() -> None:
    """S7-once-after-flag-return by hand: start, Grab done, and the return after Release."""
    fixture = load_fixture(CONFORMANCE / "S7-once-after-flag-return.toml")
    machine = flatten(library_from_text(fixture.source), "Top")
    assert machine.features == ("Go",)
    assert machine.configs == [
        (Frame("Top", "Run"), Frame("Sub", "Take")),  # tick 0: both new
        (Frame("Top", "Run", new=False), Frame("Sub", "Take", pulsed=True, new=False)),
        (Frame("Top", "Run", ("done",), new=False), Frame("Sub", "Take")),  # after Release
    ]
    go, stay = machine.vector({"Go": 1}), machine.vector({"Go": 0})
    assert [o.behavior for o in machine.run([stay, stay, go, stay, stay])] == \
        ["Grab", None, "Release", "Grab", None]


def test_vectors_round_trip() -> None:
    fixture = load_fixture(CONFORMANCE / "S8-literals-through-levels.toml")
    machine = flatten(library_from_text(fixture.source), "Top", arguments=fixture.arguments)
    assert machine.features == ("Near(Home)", "Near(Shop)")
    assert machine.assignment(machine.vector({"Near(Shop)": 1})) == {"Near(Home)": 0,
                                                                     "Near(Shop)": 1}
    with pytest.raises(KeyError, match="Near"):
        machine.vector({"Near(Elsewhere)": 1})


@pytest.mark.parametrize("name, message", [
    ("S9-argmax-ties-first-declared.toml", "learned trees"),
    ("S2-column-order.toml", "continuous"),
    ("S2-categorical-index.toml", "categorical"),
])
def test_refuses_what_it_does_not_cover(name: str, message: str) -> None:
    fixture = load_fixture(CONFORMANCE / name)
    with pytest.raises(NotFlattenable, match=message):
        flatten(library_from_text(fixture.source), fixture.top, arguments=fixture.arguments)


def test_refuses_too_many_inputs() -> None:
    features = "".join(f"feature G{i}: boolean;\n" for i in range(7))
    source = ("behavior Act;\n" + features + "hfa Wide {\n    features "
              + ", ".join(f"G{i}" for i in range(7)) + ";\n    start state S: Act;\n}\n")
    with pytest.raises(NotFlattenable, match="7 boolean inputs"):
        flatten(library_from_text(source), "Wide")


FLATTENABLE = []
for _path in fixture_paths(CONFORMANCE):
    _fixture = load_fixture(_path)
    try:
        flatten(library_from_text(_fixture.source), _fixture.top, arguments=_fixture.arguments)
    except NotFlattenable:
        continue
    if not _fixture.latches:  # a latch feature follows the agents' actions, not the script
        FLATTENABLE.append(_path)


@pytest.mark.parametrize("path", FLATTENABLE, ids=[p.stem for p in FLATTENABLE])
def test_conformance_fixtures_agree_with_the_flat_machine(path: Path) -> None:
    """A third opinion on the hand-written expectations: the flat machine's."""
    fixture = load_fixture(path)
    machine = flatten(library_from_text(fixture.source), fixture.top, arguments=fixture.arguments)
    world = ScriptedWorld(fixture.script(), fixture.agents)  # reads back each tick's values
    streams: list[list[int]] = [[] for _ in range(fixture.agents)]
    for _ in fixture.ticks:
        for agent in range(fixture.agents):
            streams[agent].append(machine.vector(
                {name: world.value(name, agent) for name in machine.features}))
        world.advance()
    for agent, stream in enumerate(streams):
        outputs = machine.run(stream)
        for tick, (spec, out) in enumerate(zip(fixture.ticks, outputs)):
            expect = spec.expect[agent]
            if expect.stack is not None:
                assert out.stack == expect.stack, (tick, agent)
            if expect.behavior is not None:
                assert (out.behavior or "") == expect.behavior, (tick, agent)
            if expect.flags is not None:
                assert out.flags == tuple(sorted(expect.flags)), (tick, agent)
            if expect.entered is not None:
                assert out.entered == expect.entered, (tick, agent)
