"""Mutation fuzzing: a damaged .hfa file gives diagnostics, never another exception.

Every .hfa file under ``library/`` (by glob) plus a few inline samples is damaged at random:
characters and tokens deleted, inserted or replaced, lines duplicated or swapped, raw bytes
(NUL, invalid UTF-8, a BOM, CR) inserted. The result goes through ``parse_bytes`` and through
``load_library`` on a copy of its library folder (the other files intact; an inline sample gets
one valid sibling file); nothing is caught here, so any exception fails the test.
"""

from __future__ import annotations

import re
import tempfile
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hitab_dsl.language.parser import parse_bytes
from hitab_dsl.model import load_library

ROOT = Path(__file__).resolve().parents[1]

# The sample of the language reference (a copy of /tmp/ex/a.hfa): deliberately not clean.
SAMPLE = """\
// sample
world forage;
import "other.hfa";
flag finished;
target NearestBox;
target Deposit;
behavior Forward;
behavior GrabBox once;
behavior ReleaseBoxAndFinish once raises done, finished;
feature DistanceTo(X: target): continuous [0, 300];
feature DirectionTo(X: target): angle;
feature Done: boolean = raised(done);
feature Kind: categorical {red, green};
agent Forager;
hfa Goto(X: target) {
  features dist = DistanceTo(X), DirectionTo(X);
  start state Go: Forward;
  state Arrived: Done raises done;
  any { dist < 1 -> Arrived; }
  from Go { DirectionTo(X) > -0.1 and not (Kind in {red}) or raised(done) -> Go; }
  from Arrived learned {
    provenance { examples 3; traces "sha256:ab", "x"; random_state 0; }
    if dist <= 0.5 { -> {Go: 0.5, Arrived: 0.5} samples 4; } else { -> Go; }
  }
}
controller L1 over Forager {
  feature SomeoneIsFinished = any(raised(finished));
  feature Mean = mean(DistanceTo(Deposit)) within 100;
  target Closest = closest(IAmAttached);
  hfa ControlForage { start state F: direct Forage; state G: direct Goto(X = Closest); }
}
layout L { roots 2; agents 50; level 2: LN runs ControlForage over 5; level 0: Forager runs Forage; }
"""

CLEAN = (Path(__file__).parent / "samples" / "clean.hfa").read_text(encoding="utf-8")

PARAMS = """\
format 1;
target Box;
behavior Move(Speed: float [0, 2], Turns: int, Fast: bool, To: target) raises done;
feature Near(T: target): boolean;
hfa H(X: target) {
  features Near(X), n = Near(Box);
  start state A: Move(Speed = 1.5, Turns = 2, Fast = true, To = X);
  state B: Move(0, 1, false, Box);
  any { raised(done) -> A; }
  from A { Near(X) -> B; not n -> A; }
}
"""

OTHER = "behavior Wander;\nfeature Light: continuous [0, 1];\n"
"""A valid sibling file: the sample imports ``other.hfa``, and a second file exercises E407."""



def _samples() -> list[tuple[str, dict[str, bytes]]]:
    """(file to damage, every file of its folder)."""
    out = []
    for path in sorted((ROOT / "library").glob("**/*.hfa")):
        folder = {p.name: p.read_bytes() for p in sorted(path.parent.glob("*.hfa"))}
        out.append((path.name, folder))
    for text in (SAMPLE, CLEAN, PARAMS):
        out.append(("main.hfa", {"main.hfa": text.encode("utf-8"),
                                 "other.hfa": OTHER.encode("utf-8")}))
    return out


SAMPLES = _samples()

TOKEN = re.compile(r'\s+|[A-Za-z_][A-Za-z0-9_]*|-?[0-9]+(?:\.[0-9]+)?(?:[eE][+-]?[0-9]+)?|->|<=|'
                   r'>=|==|!=|"[^"\n]*"|//[^\n]*|/\*.*?\*/|.', re.DOTALL)
SPARE_TOKENS = ["{", "}", "(", ")", ";", ",", ":", "->", "<=", "==", "=", "|", "start", "state",
                "hfa", "direct", "over", "level", "learned", "if", "else", "any", "from",
                "raised", "not", "in", "1e999", "nan", "-inf", "0", "-1", "99999999999999999999",
                '"', "/*", "//", "Forward", "Goto", "Boss", "X", "done", "format 99;",
                'import "missing.hfa";', "\u043e", "\ufeff"]
RAW = [b"\x00", b"\xff", b"\xc0\x80", b"\xe2\x82", b"\xef\xbb\xbf", b"\r", b"\r\n", b"\x07",
       b"\x80\x04", b"PK\x03\x04"]

# One mutation: (operation, where as a fraction of the input, a second place, payload index).
mutation = st.tuples(
    st.sampled_from(["delete-char", "insert-char", "replace-char", "delete-token",
                     "insert-token", "replace-token", "duplicate-line", "swap-lines",
                     "insert-bytes"]),
    st.floats(0, 1), st.floats(0, 1), st.integers(0, 10_000),
    st.characters(codec="utf-8"))


def mutate(data: bytes, mutations: list[tuple[str, float, float, int, str]]) -> bytes:
    for op, where, other, index, char in mutations:
        if op in ("delete-char", "insert-char", "replace-char", "insert-bytes"):
            pos = int(where * len(data))
            if op == "delete-char":
                data = data[:pos] + data[pos + 1:]
            elif op == "insert-char":
                data = data[:pos] + char.encode("utf-8", "surrogatepass") + data[pos:]
            elif op == "replace-char":
                data = data[:pos] + char.encode("utf-8", "surrogatepass") + data[pos + 1:]
            else:
                data = data[:pos] + RAW[index % len(RAW)] + data[pos:]
        elif op in ("duplicate-line", "swap-lines"):
            lines = data.split(b"\n")
            a, b = int(where * (len(lines) - 1)), int(other * (len(lines) - 1))
            if op == "duplicate-line":
                lines.insert(a, lines[a])
            else:
                lines[a], lines[b] = lines[b], lines[a]
            data = b"\n".join(lines)
        else:
            tokens = TOKEN.findall(data.decode("utf-8", "surrogateescape"))
            pos = int(where * len(tokens))
            spare = SPARE_TOKENS[index % len(SPARE_TOKENS)]
            if op == "delete-token":
                del tokens[pos:pos + 1]
            elif op == "insert-token":
                tokens.insert(pos, " " + spare + " ")
            else:
                tokens[pos:pos + 1] = [spare]
            data = "".join(tokens).encode("utf-8", "surrogateescape")
    return data


def check(name: str, files: dict[str, bytes], data: bytes) -> None:
    result = parse_bytes(data, name)
    if result.ast is None:
        assert any(d.is_error for d in result.diagnostics), "refused without an error"
    with tempfile.TemporaryDirectory() as folder:
        for other, content in files.items():
            (Path(folder) / other).write_bytes(data if other == name else content)
        library = load_library(folder)
    keys = [d.sort_key() for d in library.diagnostics]
    assert keys == sorted(keys)
    for diagnostic in library.diagnostics:
        assert re.fullmatch(r"[EW][0-9]{3}", diagnostic.code), diagnostic
        assert diagnostic.message
    if result.ast is None:
        assert not library.ok


FUZZ = settings(max_examples=100, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


Mutations = list[tuple[str, float, float, int, str]]


@FUZZ
@given(sample=st.sampled_from(SAMPLES), mutations=st.lists(mutation, min_size=1, max_size=4))
def test_mutated_samples_give_only_diagnostics(sample: tuple[str, dict[str, bytes]],
                                               mutations: Mutations) -> None:
    name, files = sample
    check(name, files, mutate(files[name], mutations))


@FUZZ
@given(sample=st.sampled_from(SAMPLES), mutations=st.lists(mutation, min_size=5, max_size=20))
def test_heavily_mutated_samples_give_only_diagnostics(sample: tuple[str, dict[str, bytes]],
                                                       mutations: Mutations) -> None:
    name, files = sample
    check(name, files, mutate(files[name], mutations))


def test_unmutated_samples_load() -> None:
    for name, files in SAMPLES:
        check(name, files, files[name])
    with tempfile.TemporaryDirectory() as folder:
        (Path(folder) / "clean.hfa").write_text(CLEAN, encoding="utf-8")
        assert load_library(folder).diagnostics == []
