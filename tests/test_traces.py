"""Demonstration traces: the JSON Lines format, its bad inputs, and `hitab traces check`.

BAD-INPUTS.md 24-30 (traces) and 31-35 (what the check reports before training). Every bad
input is a mutation of one good trace of the forage library's `Goto(X)`, and gets its stable
code at its line.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path
from typing import Any, Callable

import jsonschema
import numpy as np
import pytest

from hitab_dsl.cli.main import main
from hitab_dsl.learning import traces as tr
from hitab_dsl.learning.examples import Example, ExampleKind
from hitab_dsl.model import load_library
from hitab_dsl.model.model import Library

ROOT = Path(__file__).resolve().parents[1]
FORAGE = ROOT / "library" / "forage"
K = ExampleKind


@pytest.fixture(scope="module")
def lib() -> Library:
    library = load_library(FORAGE)
    assert library.ok
    return library


# ---- realistic traces -----------------------------------------------------------------------


def goto_demo(lib: Library, seed: int = 1, switches: int = 40) -> list[Example]:
    """A scripted demonstrator steering Goto(Deposit): it turns when the bearing is beyond
    +-0.3 and goes ahead when it is within 0.05, with the odd late reaction (so the data are
    not perfectly separable). Each switch comes with its default on the same tick."""
    hfa = lib.hfa("Goto")
    assert [c.key for c in hfa.columns] == ["bearing"]
    rng = np.random.default_rng(seed)
    examples: list[Example] = []
    state, tick = hfa.start, 0

    def add(source: str, target: str, bearing: float, kind: ExampleKind) -> None:
        examples.append(Example(id=len(examples), tick=tick, agent=0, hfa="Goto",
                                bindings={"X": "Deposit"}, source=source, target=target,
                                features={"bearing": bearing}, kind=kind))

    for _ in range(switches):
        tick += int(rng.integers(1, 30))
        if state == "Ahead":
            target = "TurnLeft" if rng.random() < 0.5 else "TurnRight"
            sign = 1.0 if target == "TurnLeft" else -1.0
            bearing = sign * float(rng.uniform(0.3, 3.0))
            if rng.random() < 0.1:  # a late reaction
                bearing = -bearing
        else:
            target = "Ahead"
            bearing = float(rng.uniform(-0.05, 0.05))
        add(state, target, bearing, K.SWITCH)
        add(target, target, bearing, K.DEFAULT)
        state = target
    return examples


def fetch_demo() -> list[Example]:
    """ReturnWithBox examples (boolean and continuous columns) for the domain checks."""
    def ex(i: int, tick: int, source: str, target: str, see: float, attached: float,
           to_box: float, home: float, kind: ExampleKind = K.SWITCH) -> Example:
        return Example(i, tick, 0, "ReturnWithBox", {}, source, target,
                       {"ICanSeeABox": see, "IAmAttachedToABox": attached, "toBox": to_box,
                        "home": home}, kind)
    return [
        ex(0, 10, "Approach", "Grab", 1.0, 0.0, 3.5, 80.0),
        ex(1, 11, "Grab", "Haul", 1.0, 1.0, 1.0, 79.0),
        ex(2, 11, "Haul", "Haul", 1.0, 1.0, 1.0, 79.0, K.DEFAULT),
        ex(3, 90, "Haul", "Release", 1.0, 1.0, 1.0, 2.5),
        ex(4, 120, "Approach", "Grab", 1.0, 0.0, 3.9, 40.0),
        ex(5, 121, "Grab", "Approach", 1.0, 0.0, 6.0, 40.0),
        ex(6, 150, "Approach", "GiveUp", 0.0, 0.0, 0.0, 60.0),
    ]


def write(path: Path, lib: Library, examples: list[Example], hfa: str = "Goto") -> Path:
    stays = any(e.kind is K.STAY for e in examples)  # only the stays rule records those
    tr.write_trace(path, tr.make_header(lib, hfa, seed=3, world="forage",
                                        recording="stays" if stays else "paper"), examples)
    return path


def lines_of(path: Path) -> list[str]:
    return path.read_text(encoding="utf-8").splitlines()


def codes(diagnostics: list[Any]) -> list[tuple[str, int]]:
    return [(d.code, d.span.line) for d in diagnostics]


# ---- round trip -----------------------------------------------------------------------------


def test_round_trip(lib: Library, tmp_path: Path) -> None:
    examples = goto_demo(lib)
    path = write(tmp_path / "goto.jsonl", lib, examples)
    header, read, diagnostics = tr.read_trace(path, lib)
    assert diagnostics == []
    assert read == examples
    assert header == tr.make_header(lib, "Goto", seed=3, world="forage")
    assert [e.line for e in read] == list(range(2, len(examples) + 2))
    assert all(e.trace == str(path) for e in read)
    # One object per line, sorted keys, a final newline.
    text = path.read_text(encoding="utf-8")
    assert text.endswith("\n") and text.count("\n") == len(examples) + 1
    for line in text.splitlines():
        obj = json.loads(line)
        assert list(obj) == sorted(obj)


def test_floats_read_back_identical(lib: Library, tmp_path: Path) -> None:
    values = [0.1 + 0.2, 1 / 3, 5e-324, -0.0, 1.7976931348623157e308, math.pi, -2.5e-17, 3.0]
    examples = [Example(i, i, 0, "Goto", {"X": "NearestVisibleBox"}, "Ahead", "Ahead",
                        {"bearing": v}, K.DEFAULT) for i, v in enumerate(values)]
    _, read, diagnostics = tr.read_trace(write(tmp_path / "f.jsonl", lib, examples), lib)
    assert diagnostics == []
    for value, example in zip(values, read):
        got = example.features["bearing"]
        assert type(got) is float
        assert got.hex() == value.hex() and math.copysign(1, got) == math.copysign(1, value)


def test_writer_appends_and_flushes_each_line(lib: Library, tmp_path: Path) -> None:
    examples = goto_demo(lib, switches=5)
    path = tmp_path / "live.jsonl"
    with tr.TraceWriter(path, tr.make_header(lib, "Goto")) as writer:
        for i, example in enumerate(examples):
            writer.append(example)
            # What a crash right now would leave: the header and every line so far.
            assert len(lines_of(path)) == i + 2
        with pytest.raises(ValueError, match="already written"):
            writer.append(examples[0])
        bad = Example(99, 999, 0, "Goto", {"X": "Deposit"}, "Ahead", "Ahead",
                      {"bearing": math.nan}, K.DEFAULT)
        with pytest.raises(ValueError):
            writer.append(bad)
        assert len(lines_of(path)) == len(examples) + 1  # nothing half-written
    _, read, diagnostics = tr.read_trace(path, lib)
    assert diagnostics == [] and read == examples
    with pytest.raises(FileExistsError):
        tr.TraceWriter(path, tr.make_header(lib, "Goto"))


def test_write_trace_refuses_nan(lib: Library, tmp_path: Path) -> None:
    bad = [Example(0, 0, 0, "Goto", {"X": "Deposit"}, "Ahead", "Ahead", {"bearing": math.inf})]
    with pytest.raises(ValueError):
        write(tmp_path / "nan.jsonl", lib, bad)
    assert not (tmp_path / "nan.jsonl").exists()


# ---- hashes ---------------------------------------------------------------------------------


def test_library_hash_does_not_depend_on_cwd_or_location(lib: Library, tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    expected = tr.library_hash(lib)
    assert len(expected) == 64
    monkeypatch.chdir(tmp_path)
    assert tr.library_hash(load_library(FORAGE)) == expected  # absolute paths now
    copy = tmp_path / "elsewhere" / "forage"
    shutil.copytree(FORAGE, copy)
    assert tr.library_hash(load_library(copy)) == expected
    (copy / "world.hfa").write_text((copy / "world.hfa").read_text() + "// edited\n")
    assert tr.library_hash(load_library(copy)) != expected


def test_hfa_signature_covers_states_columns_params(tmp_path: Path) -> None:
    base = """behavior F; behavior L; target T; target U;
feature D(X: target): angle;
hfa G(X: target) { features b = D(X); start state A: F; state B: L; from A { b > 1 -> B; } }
"""
    def sig(text: str) -> str:
        path = tmp_path / "g.hfa"
        path.write_text(text)
        library = load_library(path)
        assert library.errors == []
        return tr.hfa_signature(library.hfa("G"))
    first = sig(base)
    assert sig(base.replace("b > 1", "b > 2")) == first  # rules are not part of it
    assert sig(base.replace("state B: L", "state C: L").replace("-> B", "-> C")) != first
    assert sig(base.replace("features b = D(X)", "features c = D(X)")
               .replace("b > 1", "c > 1")) != first
    assert sig(base.replace("G(X: target)", "G(Y: target)").replace("D(X)", "D(Y)")) != first


# ---- schema ---------------------------------------------------------------------------------


def test_schema_is_valid_and_written_traces_match_it(lib: Library, tmp_path: Path) -> None:
    schema = tr.schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    validator = jsonschema.Draft202012Validator(schema)
    header_only = jsonschema.Draft202012Validator({**schema, "oneOf": [schema["$defs"]["header"]]})
    goto = write(tmp_path / "goto.jsonl", lib, goto_demo(lib))
    fetch = write(tmp_path / "fetch.jsonl", lib, fetch_demo(), "ReturnWithBox")
    plain = tmp_path / "plain.jsonl"
    tr.write_trace(plain, tr.make_header(lib, "Goto"), goto_demo(lib, switches=2))
    for path in (goto, fetch, plain):
        lines = [json.loads(line) for line in lines_of(path)]
        for obj in lines:
            validator.validate(obj)
        assert header_only.is_valid(lines[0]) and not header_only.is_valid(lines[1])
    example = json.loads(lines_of(goto)[1])
    for broken in ({**example, "features": {"bearing": True}},
                   {**example, "kind": "swtich"}, {**example, "tick": -1},
                   {**example, "format": "hitab-trace"}, {k: v for k, v in example.items()
                                                          if k != "to"}):
        assert not validator.is_valid(broken), broken


# ---- bad inputs: one mutation of a good trace each ------------------------------------------

Mutation = Callable[[list[str]], bytes | str]
DELETE = object()


def edit(line: int, where: str | None = None, **changes: Any) -> Mutation:
    """Change keys of line ``line`` (1-based); ``where="features"`` edits the nested object."""
    def mutate(lines: list[str]) -> str:
        obj = json.loads(lines[line - 1])
        target = obj[where] if where else obj
        for key, value in changes.items():
            if value is DELETE:
                target.pop(key, None)
            else:
                target[key] = value
        lines[line - 1] = json.dumps(obj, sort_keys=True)
        return "\n".join(lines) + "\n"
    return mutate


def replace(line: int, old: str, new: str) -> Mutation:
    def mutate(lines: list[str]) -> str:
        assert old in lines[line - 1], (old, lines[line - 1])
        lines[line - 1] = lines[line - 1].replace(old, new, 1)
        return "\n".join(lines) + "\n"
    return mutate


def whole(text: Callable[[list[str]], bytes | str]) -> Mutation:
    return text


def case(id: str, mutate: Mutation, code: str, line: int, message: str | None = None,
         hint: str | None = None, **options: Any) -> Any:
    return pytest.param(mutate, code, line, message, hint, options, id=id)


# The good trace: line 1 header; lines 2.. alternate switch / default of one agent (goto_demo):
# line 2 = id 0 switch Ahead -> TurnLeft|TurnRight at tick t1, line 3 = id 1 its default, ...
BAD = [
    case("T102-invalid-utf8", lambda ls: ("\n".join(ls[:2]) + "\n").encode()
         + ls[2].replace('"Goto"', '"Go\xffto"').encode("latin-1") + b"\n"
         + ("\n".join(ls[3:]) + "\n").encode(), "T102", 3, "byte 0xff"),
    case("T103-empty", lambda ls: b"", "T103", 1),
    case("T104-no-header", lambda ls: "\n".join(ls[1:]) + "\n", "T104", 1,
         "line 1 is an example", "hitab-trace"),
    case("T104-second-header", lambda ls: "\n".join(ls[:4] + [ls[0]] + ls[4:]) + "\n",
         "T104", 5, "second header", "concatenated"),
    case("T105-unknown-format", edit(1, format="hitab-trail"), "T105", 1, "hitab-trail"),
    case("T106-newer-version", edit(1, version=3), "T106", 1,
         "version 3 is newer than this hitab_dsl reads (version 2)", "upgrade"),
    case("T107-no-recording", edit(1, version=2), "T107", 1, "no `recording`",
         '"rule": "paper"'),
    case("T107-recording-in-version-1", edit(1, recording={"rule": "paper"}), "T107", 1,
         "unknown header key `recording`", '"version": 2'),
    case("T112-unknown-rule", edit(1, version=2, recording={"rule": "stay"}), "T112", 1,
         "unknown recording rule `stay`; did you mean `stays`?", '"rule": "paper"'),
    case("T112-bad-parameter", edit(1, version=2, recording={"rule": "stays", "cap": -1}), "T112", 1,
         "`cap` of the stays rule must be a whole number"),
    case("T112-paper-with-parameter", edit(1, version=2, recording={"rule": "paper", "cap": 3}), "T112",
         1, "the `paper` rule has no `cap`"),
    case("T106-version-string", edit(1, version="1"), "T106", 1, 'invalid version "1"'),
    case("T106-version-missing", edit(1, version=DELETE), "T106", 1, "no `version`"),
    case("T107-unknown-header-key", edit(1, sead=4), "T107", 1, "`sead`", "`seed`"),
    case("T107-missing-signature", edit(1, hfa_signature=DELETE), "T107", 1, "hfa_signature"),
    case("T107-bad-hash", edit(1, library_hash="abc"), "T107", 1, "64 lowercase hex"),
    case("T107-bad-seed", edit(1, seed=-1), "T107", 1, "seed"),
    case("T108-unknown-hfa", edit(1, hfa="Gotoo"), "T108", 1, "`Gotoo`", "`Goto`"),
    case("T109-signature-differs", edit(1, hfa_signature="0" * 64), "T109", 1,
         "changed since this trace was recorded"),
    case("T110-library-differs", edit(1, library_hash="0" * 64), "T110", 1,
         "library changed", "--allow-stale"),
    case("T111-other-hfa", lambda ls: "\n".join(ls) + "\n", "T111", 1, "not `Wander`",
         hfa="Wander"),
    case("T120-syntax", replace(4, '"agent": 0,', '"agent": 0'), "T120", 4, "not valid JSON"),
    case("T120-blank-line", lambda ls: "\n".join(ls[:3] + [""] + ls[3:]) + "\n", "T120", 4,
         "blank line"),
    case("T120-array", lambda ls: "\n".join(ls[:3] + ["[1, 2]"] + ls[3:]) + "\n", "T120", 4,
         "a JSON array where an object belongs"),
    case("T120-deep", lambda ls: "\n".join(ls[:3] + ["[" * 100_000] + ls[3:]) + "\n",
         "T120", 4),
    case("T121-nan", lambda ls: edit(3, "features", bearing=0.25)(ls).replace("0.25", "NaN"),
         "T121", 3, "`NaN`"),
    case("T121-infinity", lambda ls: edit(3, "features", bearing=0.25)(ls)
         .replace("0.25", "Infinity"), "T121", 3, "`Infinity`"),
    case("T121-minus-infinity", lambda ls: edit(3, "features", bearing=0.25)(ls)
         .replace("0.25", "-Infinity"), "T121", 3, "`-Infinity`"),
    case("T122-duplicate-key", replace(3, '"agent": 0,', '"agent": 0, "agent": 1,'),
         "T122", 3, "duplicate key `agent`"),
    case("T122-duplicate-feature", lambda ls: edit(3, "features", bearing=0.25)(ls)
         .replace('"bearing": 0.25', '"bearing": 0.25, "bearing": 0.5'), "T122", 3,
         "`bearing`"),
    case("T123-overflow", lambda ls: edit(3, "features", bearing=0.25)(ls)
         .replace("0.25", "1e999"), "T123", 3, "1e999"),
    case("T123-huge-integer", edit(3, "features", bearing=10 ** 400), "T123", 3, "not finite"),
    case("T130-missing-key", edit(3, kind=DELETE), "T130", 3, "missing key `kind`"),
    case("T130-unknown-key", edit(3, tik=4), "T130", 3, "`tik`", "`tick`"),
    case("T130-negative-tick", edit(3, tick=-1), "T130", 3, "`tick`"),
    case("T130-float-id", edit(3, id=1.0), "T130", 3, "`id` must be a non-negative integer"),
    case("T130-features-not-object", edit(3, features=[0.5]), "T130", 3, "`features`"),
    case("T131-other-hfa", edit(3, hfa="Wander"), "T131", 3, "`Wander`"),
    case("T132-unknown-from", edit(3, **{"from": "Ahaed"}), "T132", 3, "`Ahaed`", "`Ahead`"),
    case("T132-unknown-to", edit(3, to="TurnLeftt"), "T132", 3, "`TurnLeftt`", "`TurnLeft`"),
    case("T133-unknown-feature", edit(3, features={"baering": 0.1}), "T133", 3, "`baering`",
         "`bearing`"),
    case("T134-missing-feature", edit(3, features={}), "T134", 3, "`bearing`"),
    case("T135-boolean", edit(3, "features", bearing=True), "T135", 3, "boolean true",
         "write 1"),
    case("T135-string-true", edit(3, "features", bearing="true"), "T135", 3,
         'string "true"', "write 1"),
    case("T135-null", edit(3, "features", bearing=None), "T135", 3, "null"),
    case("T137-unknown-param", edit(3, bindings={"X": "Deposit", "Y": "Deposit"}), "T137", 3,
         "`Y`"),
    case("T137-unbound", edit(3, bindings={}), "T137", 3, "unbound parameter `X`"),
    case("T137-unknown-target", edit(3, bindings={"X": "Depot"}), "T137", 3, "no such target",
         "`Deposit`"),
    case("T137-target-not-string", edit(3, bindings={"X": 1}), "T137", 3, "target"),
    case("T138-unknown-kind", edit(3, kind="defualt"), "T138", 3, "defualt", "`default`"),
    case("T140-tick-backwards", edit(6, tick=0), "T140", 6, "tick 0 of agent 0"),
    case("T141-duplicate-example", lambda ls: "\n".join(
        ls[:4] + [edit(1, id=1000)([ls[3]]).strip()] + ls[4:]) + "\n", "T141", 5,
        "duplicate switch example"),
    case("T142-duplicate-id", edit(5, id=0), "T142", 5, "id 0 is used twice"),
]


@pytest.mark.parametrize("mutate, code, line, message, hint, options", BAD)
def test_bad_input(lib: Library, tmp_path: Path, mutate: Mutation, code: str, line: int,
                   message: str | None, hint: str | None, options: dict[str, Any]) -> None:
    good = write(tmp_path / "good.jsonl", lib, goto_demo(lib, switches=6))
    data = mutate(lines_of(good))
    path = tmp_path / "bad.jsonl"
    path.write_bytes(data if isinstance(data, bytes) else data.encode("utf-8"))
    header, examples, diagnostics = tr.read_trace(path, lib, **options)
    found = [d for d in diagnostics if d.code == code]
    assert found, f"no {code}: {codes(diagnostics)}"
    assert found[0].span.line == line and found[0].span.column == (1 if line else 0)
    assert found[0].is_error and found[0].path == str(path)
    if message:
        assert message in found[0].message
    if hint:
        assert found[0].hint and hint in found[0].hint
    assert code in tr.CODES
    assert diagnostics == sorted(diagnostics, key=lambda d: d.sort_key())
    # A bad line is never among the examples.
    assert all(e.line != line for e in examples) or code in ("T111", "T110", "T109")


def test_every_code_is_exercised() -> None:
    tested = {p.values[1] for p in BAD} | {"T100", "T101", "T124", "T136", "WT110", "WT124",
                                           "WT201", "WT202", "WT203", "WT204", "WT205", "WT206"}
    tested |= {"T113", "T114", "WT113"}  # tests/test_recording.py
    assert set(tr.CODES) == tested


def test_missing_file(lib: Library, tmp_path: Path) -> None:
    header, examples, diagnostics = tr.read_trace(tmp_path / "nope.jsonl", lib)
    assert (header, examples, codes(diagnostics)) == (None, [], [("T100", 0)])
    _, _, diagnostics = tr.read_trace(tmp_path, lib)
    assert codes(diagnostics) == [("T100", 0)]


def test_oversized_file_is_refused_before_reading(lib: Library, tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    path = write(tmp_path / "big.jsonl", lib, goto_demo(lib))
    size = path.stat().st_size

    def no_open(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError("read an oversized trace")
    monkeypatch.setattr("builtins.open", no_open)
    header, examples, diagnostics = tr.read_trace(path, lib, max_bytes=size - 1)
    assert (header, examples, codes(diagnostics)) == (None, [], [("T101", 0)])
    assert f"{size:,} bytes" in diagnostics[0].message
    monkeypatch.undo()
    assert tr.read_trace(path, lib, max_bytes=size)[2] == []


def test_domain_of_boolean_and_categorical_columns(lib: Library, tmp_path: Path) -> None:
    path = write(tmp_path / "fetch.jsonl", lib, fetch_demo(), "ReturnWithBox")
    assert tr.read_trace(path, lib)[2] == []
    lines = lines_of(path)
    lines[2] = edit(3, "features", IAmAttachedToABox=2)(lines).splitlines()[2]
    lines[3] = edit(4, "features", ICanSeeABox="true")(lines).splitlines()[3]
    path.write_text("\n".join(lines) + "\n")
    _, examples, diagnostics = tr.read_trace(path, lib)
    assert codes(diagnostics) == [("T136", 3), ("T135", 4)]
    assert "booleans read 0 or 1" in diagnostics[0].message
    assert [e.id for e in examples] == [0, 3, 4, 5, 6]

    categorical = tmp_path / "cat.hfa"
    categorical.write_text("behavior F; behavior G; feature C: categorical {red, green};\n"
                           "hfa H { features C; start state A: F; state B: G; }\n")
    clib = load_library(categorical)
    rows = [Example(i, i, 0, "H", {}, "A", "B", {"C": v}) for i, v in enumerate([0, 1, 2, 0.5])]
    path = write(tmp_path / "c.jsonl", clib, rows, "H")
    _, examples, diagnostics = tr.read_trace(path, clib)
    assert codes(diagnostics) == [("T136", 4), ("T136", 5)]
    assert diagnostics[0].hint == "values: 0=red, 1=green"
    assert len(examples) == 2


def test_every_problem_of_a_file_in_one_pass(lib: Library, tmp_path: Path) -> None:
    good = write(tmp_path / "good.jsonl", lib, goto_demo(lib, switches=6))
    lines = lines_of(good)
    lines = edit(7, to="Nowhere")(lines).splitlines()
    lines = edit(3, "features", bearing=True)(lines).splitlines()
    lines[4] = lines[4].replace('"agent": 0,', '"agent": 0, "agent": 0,')
    lines = edit(9, id=0)(lines).splitlines()
    path = tmp_path / "many.jsonl"
    path.write_text("\n".join(lines) + "\n")
    _, examples, diagnostics = tr.read_trace(path, lib)
    assert codes(diagnostics) == [("T135", 3), ("T122", 5), ("T132", 7), ("T142", 9)]
    assert len(examples) == 12 - 4


def test_switch_and_default_share_a_tick(lib: Library, tmp_path: Path) -> None:
    examples = goto_demo(lib, switches=3)
    assert examples[0].tick == examples[1].tick and examples[0].kind != examples[1].kind
    # Two switches between two ticks (the second from the state the first entered): allowed.
    tick = examples[-1].tick
    extra = [Example(100, tick, 0, "Goto", {"X": "Deposit"}, examples[-1].target, "Ahead",
                     {"bearing": 0.0})]
    path = write(tmp_path / "t.jsonl", lib, examples + extra)
    assert tr.read_trace(path, lib)[2] == []
    # Other agents keep their own clocks.
    other = [Example(200 + i, 0, 1, "Goto", {"X": "Deposit"}, "Ahead", "Ahead", {"bearing": 0.0},
                     K.DEFAULT) for i in range(1)]
    path = write(tmp_path / "u.jsonl", lib, examples + other)
    assert tr.read_trace(path, lib)[2] == []


# ---- truncated last line, stale library -----------------------------------------------------


def crashed_trace(lib: Library, path: Path) -> list[Example]:
    examples = goto_demo(lib, switches=4)
    with tr.TraceWriter(path, tr.make_header(lib, "Goto")) as writer:
        for example in examples:
            writer.append(example)
    cut = json.dumps(tr.example_to_json(examples[0]), sort_keys=True)[:37]
    with open(path, "a", encoding="utf-8") as handle:  # the crash: half a line
        handle.write(cut)
    return examples


def test_truncated_last_line(lib: Library, tmp_path: Path) -> None:
    path = tmp_path / "crash.jsonl"
    examples = crashed_trace(lib, path)
    last = len(examples) + 2
    _, read, diagnostics = tr.read_trace(path, lib)
    assert codes(diagnostics) == [("T124", last)]
    assert f"line {last}" in diagnostics[0].message and "--drop-truncated" in diagnostics[0].hint
    assert diagnostics[0].is_error
    assert read == examples  # the rest still reads, for the report

    _, read, diagnostics = tr.read_trace(path, lib, drop_truncated_last_line=True)
    assert codes(diagnostics) == [("WT124", last)]
    assert not diagnostics[0].is_error and "dropped" in diagnostics[0].message
    assert read == examples


def test_complete_last_line_without_newline_is_fine(lib: Library, tmp_path: Path) -> None:
    path = write(tmp_path / "t.jsonl", lib, goto_demo(lib, switches=2))
    path.write_text(path.read_text().rstrip("\n"))
    assert tr.read_trace(path, lib)[2] == []
    path.write_text(path.read_text().replace("\n", "\r\n"))  # CRLF too
    assert tr.read_trace(path, lib)[2] == []


def test_only_a_cut_header(lib: Library, tmp_path: Path) -> None:
    path = tmp_path / "cut.jsonl"
    path.write_text('{"format": "hitab-trace", "vers')
    assert codes(tr.read_trace(path, lib)[2]) == [("T124", 1)]
    assert codes(tr.read_trace(path, lib, drop_truncated_last_line=True)[2]) == [
        ("T103", 1), ("WT124", 1)]


def _edit_meaning(folder: Path) -> Path:
    """Change what a behavior Goto runs means (it now runs once), not just the text round it."""
    world = (folder / "world.hfa").read_text()
    edited = world.replace("behavior RotateLeft;", "behavior RotateLeft once;")
    assert edited != world
    (folder / "world.hfa").write_text(edited)
    return folder


def test_the_hash_covers_what_the_hfa_names_only(lib: Library, tmp_path: Path) -> None:
    copy = tmp_path / "forage"
    shutil.copytree(FORAGE, copy)
    before = {h: tr.library_hash(lib, h) for h in ("Goto", "Wander", "ForageL1.ControlForage")}
    world = (copy / "world.hfa").read_text()
    # A primitive nobody names, and a range Goto does not read (RandomDraw is Wander's).
    (copy / "world.hfa").write_text(world.replace(
        "feature RandomDraw: continuous [0, 1];",
        "feature RandomDraw: continuous [0, 2];\nfeature Extra: boolean;"))
    after = load_library(copy)
    assert after.ok, [d.message for d in after.errors]
    assert tr.library_hash(after, "Goto") == before["Goto"]
    assert tr.library_hash(after, "Wander") != before["Wander"]
    # A controller's HFA means what its controller's features say.
    controllers = (copy / "controllers.hfa").read_text()
    (copy / "controllers.hfa").write_text(controllers.replace(
        "feature SomeoneIsAttachedToABox = any(IAmAttachedToABox);",
        "feature SomeoneIsAttachedToABox = all(IAmAttachedToABox);"))
    assert tr.library_hash(load_library(copy), "ForageL1.ControlForage") != \
        before["ForageL1.ControlForage"]


def test_stale_library_hash(lib: Library, tmp_path: Path) -> None:
    path = write(tmp_path / "goto.jsonl", lib, goto_demo(lib))
    copy = tmp_path / "forage"
    shutil.copytree(FORAGE, copy)
    assert tr.read_trace(path, load_library(copy))[2] == []  # same text elsewhere: not stale
    (copy / "world.hfa").write_text((copy / "world.hfa").read_text() + "// a comment\n")
    assert tr.read_trace(path, load_library(copy))[2] == []  # a comment changes no meaning
    (copy / "trained.hfa").write_text('import "forager.hfa";\nhfa Copy { start state S: Goto(Deposit); }\n')
    assert tr.read_trace(path, load_library(copy))[2] == []  # nor does an HFA beside it
    changed = load_library(_edit_meaning(copy))

    _, examples, diagnostics = tr.read_trace(path, changed)
    assert codes(diagnostics) == [("T110", 1)] and diagnostics[0].is_error

    _, examples, diagnostics = tr.read_trace(path, changed, allow_stale=True)
    assert codes(diagnostics) == [("WT110", 1)] and not diagnostics[0].is_error
    assert "allow_stale" in diagnostics[0].message
    assert examples == goto_demo(lib)


def test_changed_hfa_is_not_overridden_by_allow_stale(lib: Library, tmp_path: Path) -> None:
    path = write(tmp_path / "goto.jsonl", lib, goto_demo(lib, switches=3))
    copy = tmp_path / "forage"
    shutil.copytree(FORAGE, copy)
    text = (copy / "forager.hfa").read_text()
    (copy / "forager.hfa").write_text(text.replace("TurnRight", "Right"))
    changed = load_library(copy)
    assert changed.ok
    _, _, diagnostics = tr.read_trace(path, changed, allow_stale=True)
    found = codes(diagnostics)
    assert ("T109", 1) in found and ("WT110", 1) in found
    assert any(c == "T132" for c, _ in found)  # the renamed state, line by line
    t132 = next(d for d in diagnostics if d.code == "T132")
    assert "`TurnRight`" in t132.message and t132.hint == "did you mean `Right`?"


# ---- analysis and `hitab traces check` ------------------------------------------------------


def direct_loo(examples: list[Example], state: str) -> float | None:
    from sklearn.model_selection import LeaveOneOut, cross_val_score
    from sklearn.tree import DecisionTreeClassifier

    rows = [e for e in examples if e.source == state]
    X = np.array([[e.features["bearing"]] for e in rows])
    y = np.array([e.target for e in rows])
    if len(rows) < 2 or len(set(y)) < 2:
        return None
    scores = cross_val_score(DecisionTreeClassifier(random_state=0), X, y, cv=LeaveOneOut())
    return float(scores.mean())


def contradicting_demo(lib: Library) -> list[Example]:
    """goto_demo plus a second agent that, at ticks 7 and 31, saw exactly the bearing the first
    switch saw and did something else."""
    examples = goto_demo(lib)
    first = examples[0]
    other = "TurnRight" if first.target == "TurnLeft" else "TurnLeft"
    for tick in (7, 31):
        examples.append(Example(len(examples), tick, 5, "Goto", {"X": "Deposit"}, "Ahead", other,
                                dict(first.features), K.CORRECTION))
    return examples


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(["traces", "check", *argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return code, out, err


def test_analyse_report(lib: Library) -> None:
    examples = contradicting_demo(lib)
    report = tr.analyse(examples, lib.hfa("Goto"))
    assert report.hfa == "Goto" and report.examples == len(examples) and report.rejected == 0
    assert [s.state for s in report.states] == ["Ahead", "TurnLeft", "TurnRight"]
    for s in report.states:
        rows = [e for e in examples if e.source == s.state]
        assert s.total == len(rows)
        assert s.counts == {k.value: sum(e.kind is k for e in rows) for k in ExampleKind}
        assert s.loo_accuracy == direct_loo(examples, s.state)
    (c,) = report.contradictions
    first = examples[0]
    assert c.state == "Ahead" and c.count == 3 and c.ticks == sorted([first.tick, 7, 31])
    assert c.targets[first.target] == [first.tick]
    # The late reactions (a turn to the wrong side) lie close to turns to the other side.
    assert [d.code for d in report.diagnostics] == ["WT202", "WT205"]


def test_analyse_skips_and_warns(lib: Library) -> None:
    hfa = lib.hfa("ReturnWithBox")
    report = tr.analyse(fetch_demo(), hfa, min_examples=3)
    by = {s.state: s for s in report.states}
    assert by["Haul"].loo_skipped is None  # Haul -> Haul or Release: two labels
    assert by["Grab"].loo_skipped is None and by["Grab"].loo_accuracy is not None
    assert by["Release"].loo_skipped == "no examples" and by["Release"].flag_state
    assert not by["Release"].few_examples  # flag states return to start: never warned
    assert by["Grab"].few_examples and by["Haul"].few_examples and not by["Approach"].few_examples
    # Within Approach, IAmAttachedToABox is always 0: constant, warned.
    assert by["Approach"].constant_features == {"IAmAttachedToABox": 0.0}
    # Within Haul, the two booleans are both constant 1; within Grab, ICanSeeABox is.
    assert by["Grab"].constant_features == {"ICanSeeABox": 1.0}
    found = [(d.code, d.message) for d in report.diagnostics]
    assert ("WT203", "feature `IAmAttachedToABox` is constant (0.0) over the 3 examples of "
            "state `Approach`: no split can use it") in found
    assert {c for c, _ in found} == {"WT201", "WT203"}
    limited = tr.analyse(fetch_demo(), hfa, loo_limit=2).state("Approach")
    assert limited.loo_accuracy is None and "more than the limit of 2" in limited.loo_skipped
    one = tr.analyse(fetch_demo()[:1], hfa)
    assert one.state("Approach").loo_skipped == "one example: nothing to leave out"
    same = [e for e in fetch_demo() if e.source == "Approach" and e.target == "Grab"]
    assert tr.analyse(same, hfa).state("Approach").loo_skipped == (
        "one label: every example goes to `Grab` (a one-leaf tree)")


def test_analyse_duplicated_columns_and_bad_memory_examples(lib: Library) -> None:
    hfa = lib.hfa("ReturnWithBox")
    rows = [Example(i, i, 0, "ReturnWithBox", {}, "Haul", t,
                    {"ICanSeeABox": 1.0, "IAmAttachedToABox": 1.0, "toBox": v, "home": v})
            for i, (v, t) in enumerate([(1.0, "Haul"), (2.0, "Release"), (9.0, "Haul")])]
    report = tr.analyse(rows, hfa)
    assert report.state("Haul").duplicated_features == (("toBox", "home"),)
    assert "WT204" in {d.code for d in report.diagnostics}
    bad = [Example(9, 9, 0, "ReturnWithBox", {}, "Haul", "Nowhere", dict(rows[0].features)),
           Example(10, 10, 0, "ReturnWithBox", {}, "Haul", "Haul",
                   {**rows[0].features, "home": math.nan}),
           Example(11, 11, 0, "ReturnWithBox", {}, "Haul", "Haul",
                   {**rows[0].features, "home": 10 ** 400})]
    report = tr.analyse(rows + bad, hfa)
    assert report.rejected == 3 and report.examples == 3
    assert {d.code for d in report.diagnostics if d.is_error} == {"T132", "T123"}


def test_check_cli_reports_contradiction_and_loo(lib: Library, tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    examples = contradicting_demo(lib)
    path = write(tmp_path / "goto.jsonl", lib, examples)
    first = examples[0]
    other = "TurnRight" if first.target == "TurnLeft" else "TurnLeft"

    code, out, err = run(capsys, str(path), "--library", str(FORAGE))
    assert code == 0
    assert (f"contradiction in Ahead: 3 examples with bearing={first.features['bearing']!r} go to "
            f"{first.target} at tick {first.tick}; {other} at ticks 7, 31") in out
    assert f"{path}:2:1: warning[WT202]: 3 examples in state `Ahead`" in err
    for state in ("Ahead", "TurnLeft", "TurnRight"):
        expected = direct_loo(examples, state)
        assert expected is not None
        row = next(line for line in out.splitlines() if line.split()[:1] == [state])
        assert f"{expected:.3f}" in row
    assert "1 trace checked: 0 errors, 2 warnings" in err

    code, out, err = run(capsys, str(path), "--library", str(FORAGE), "--format", "json")
    assert code == 0
    data = json.loads(out)
    (report,) = data["reports"]
    assert report["traces"] == [str(path)]
    states = {s["state"]: s for s in report["states"]}
    for state, s in states.items():
        assert s["loo_accuracy"] == direct_loo(examples, state)
        assert s["counts"]["correction"] == (2 if state == "Ahead" else 0)
    (c,) = states["Ahead"]["contradictions"]
    assert c["count"] == 3 and c["ticks"] == sorted([first.tick, 7, 31])
    assert c["targets"] == {first.target: [first.tick], other: [7, 31]}
    assert data["errors"] == 0 and data["warnings"] == 2


def test_check_cli_skips_and_min_examples(lib: Library, tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    path = write(tmp_path / "fetch.jsonl", lib, fetch_demo(), "ReturnWithBox")
    code, out, err = run(capsys, str(path), "--library", str(FORAGE), "--min-examples", "2")
    assert code == 0
    assert "warning[WT201]" not in err  # Grab and Haul have 2 each
    assert "warning[WT203]: feature `IAmAttachedToABox` is constant" in err
    assert "forager.hfa:70:17" in err  # points at the state in the library
    release = next(line for line in out.splitlines() if line.split()[:1] == ["Release"])
    assert "flag state" in release
    code, out, err = run(capsys, str(path), "--library", str(FORAGE))
    assert err.count("warning[WT201]") == 2


def test_check_cli_errors_and_usage(lib: Library, tmp_path: Path,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    good = write(tmp_path / "good.jsonl", lib, goto_demo(lib, switches=4))
    bad = tmp_path / "bad.jsonl"
    bad.write_text(edit(3, "features", bearing="true")(lines_of(good)))
    code, out, err = run(capsys, str(good), str(bad), "--library", str(FORAGE))
    assert code == 1
    assert f"{bad}:3:1: error[T135]: feature `bearing` is the string \"true\"" in err
    assert "Goto: 15 examples from 2 traces" in out
    assert "2 traces checked: 1 error" in err

    code, out, err = run(capsys, str(good), "--library", str(FORAGE), "--hfa", "Wander")
    assert code == 1 and "error[T111]" in err
    code, out, err = run(capsys, str(good), "--library", str(FORAGE), "--hfa", "Gotto")
    assert code == 2 and "`Goto`" in err
    code, out, err = run(capsys, str(tmp_path / "missing.jsonl"), "--library", str(FORAGE))
    assert code == 2

    cut = tmp_path / "crash.jsonl"
    crashed_trace(lib, cut)
    assert run(capsys, str(cut), "--library", str(FORAGE))[0] == 1
    code, out, err = run(capsys, str(cut), "--library", str(FORAGE), "--drop-truncated")
    assert code == 0 and "warning[WT124]" in err

    copy = tmp_path / "forage"
    shutil.copytree(FORAGE, copy)
    _edit_meaning(copy)
    assert run(capsys, str(good), "--library", str(copy))[0] == 1
    code, out, err = run(capsys, str(good), "--library", str(copy), "--allow-stale")
    assert code == 0 and "warning[WT110]" in err

    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "a.hfa").write_text("hfa H { start state A: Nope; }\n")
    code, out, err = run(capsys, str(good), "--library", str(broken))
    assert code == 1 and "error[E202]" in err


# ---- what to demonstrate next (issue 12) ------------------------------------------------------


def goto_rows(rows: list[tuple[int, str, str, float, ExampleKind]]) -> list[Example]:
    return [Example(i, tick, 0, "Goto", {"X": "Deposit"}, source, target, {"bearing": b}, kind)
            for i, (tick, source, target, b, kind) in enumerate(rows)]


def test_near_contradictions_low_accuracy_and_suggestions(lib: Library, tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]
                                                         ) -> None:
    hfa = lib.hfa("Goto")
    rng = np.random.default_rng(5)
    rows = []
    tick = 0
    for _ in range(12):  # Ahead kept within 0.3 of the target, left on either side of it
        for b in rng.uniform(-0.28, 0.28, 3):
            rows.append((tick, "Ahead", "Ahead", float(b), K.STAY))
            tick += 3
        side = rng.choice([-1.0, 1.0])
        rows.append((tick, "Ahead", "Ahead", float(side * 0.299), K.STAY))  # the tick before
        rows.append((tick + 1, "Ahead", "TurnLeft" if side > 0 else "TurnRight",
                     float(side * 0.301), K.SWITCH))
        tick += 10
    rows.append((tick, "Ahead", "TurnLeft", 0.1002, K.SWITCH))  # a slip amid the stays
    rows.append((tick + 40, "Ahead", "Ahead", 0.1, K.STAY))
    rows += [(tick + 50 + i, "TurnLeft", "TurnLeft", 0.5 - 0.01 * i, K.STAY) for i in range(3)]
    examples = goto_rows(rows)
    report = tr.analyse(examples, hfa)
    ahead = report.state("Ahead")
    # Only the slip, closest first: the switches next to the tick before them, and the
    # boundary shown a dozen times, are explained by the other examples.
    near = ahead.near_contradictions[0]
    assert {near.first.tick, near.second.tick} == {tick, tick + 40}
    assert near.distance < 0.001
    assert all(tick in (c.first.tick, c.second.tick) for c in ahead.near_contradictions)
    warned = {d.code: d for d in report.diagnostics}
    assert f"ticks {near.first.tick} (to `{near.first.target}`)" in warned["WT205"].message
    # TurnLeft never leaves, TurnRight is entered but has no examples, nobody shows a turn
    # from TurnLeft to Ahead, which the hand-written rules have.
    kinds = {(g.state, g.kind) for g in report.suggestions}
    assert ("TurnLeft", "never-leaves") in kinds and ("TurnLeft", "unshown") in kinds
    assert ("TurnRight", "never-leaves") not in kinds  # it has hand-written rules
    uncovered = next(g for g in ahead.suggestions if g.kind == "uncovered")
    assert uncovered.column == "bearing" and uncovered.ranges[0][0] == pytest.approx(-math.pi)
    assert uncovered.ranges[-1][1] == pytest.approx(math.pi)
    # A dozen examples with labels at random: the leave-one-out warns.
    noisy = goto_rows([(i, "TurnLeft", str(rng.choice(["Ahead", "TurnLeft"])),
                        float(rng.uniform(-1, 1)), K.SWITCH) for i in range(14)])
    low = tr.analyse(noisy, hfa, near=0.0)
    assert low.state("TurnLeft").low_accuracy and "WT206" in {d.code for d in low.diagnostics}
    assert not tr.analyse(noisy[:6], hfa).state("TurnLeft").low_accuracy  # too few to tell

    path = write(tmp_path / "goto.jsonl", lib, examples)
    code, out, err = run(capsys, str(path), "--library", str(FORAGE))
    assert code == 0 and "warning[WT205]" in err
    assert "near-contradiction in Ahead" in out and "what to demonstrate next:" in out
    assert "TurnLeft: no example leaves `TurnLeft`" in out
    assert "Ahead: never shown with bearing in [-3.14, -0.628]" in out
    code, out, err = run(capsys, str(path), "--library", str(FORAGE), "--format", "json")
    (data,) = json.loads(out)["reports"]
    assert {(g["state"], g["kind"]) for g in data["suggestions"]} == kinds
    state = next(s for s in data["states"] if s["state"] == "Ahead")
    assert state["near_contradictions"][0]["examples"][0]["tick"] in (tick, tick + 40)


def test_a_session_reports_what_traces_check_reports(lib: Library) -> None:
    from hitab_dsl.runtime.session import TrainingSession
    from hitab_dsl.worlds.tiny import TinyConfig, TinyWorld

    session = TrainingSession(lib, "Goto", TinyWorld(TinyConfig(agents=1, seed=3, boxes=0)),
                              arguments={"X": "Deposit"})
    for _ in range(60):
        b = session.observe()["bearing"]
        session.step("TurnLeft" if b > 0.3 else "TurnRight" if b < -0.3 else None)
    assert session.report().to_json() == tr.analyse(session.examples, session.hfa).to_json()
    assert session.report().suggestions  # 60 ticks never show everything
