"""Structured fuzzing of every reader (tests/fuzzing.py): random bytes, and real files with
random edits (bytes deleted, inserted, replaced; tokens of the format spliced in), must give
the reader's own located errors, never another exception. Bounded here (a few seconds a
reader, under a minute in all); benchmarks/fuzz.py runs each for longer and records what it
found. Every crash found becomes a case in REGRESSIONS."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fuzzing import TARGETS, mutate, seeds

# Pieces of each format the mutations splice in: what breaks a parser is rarely a random
# byte, more often a brace, a quote, a keyword or a number out of range in the wrong place.
TOKENS = [b"{", b"}", b"(", b")", b";", b"\"", b"//", b"/*", b"\n", b"\r\n", b"\x00", b"\xff",
          b"hfa ", b"state ", b"start ", b"from ", b"any ", b"->", b"learned", b"if ", b"else",
          b"layout ", b"level ", b"over ", b"import ", b"[", b"]", b"=", b"[[boxes]]",
          b"1e309", b"-0", b"NaN", b"Infinity", b"9" * 40, b"true", b"\"id\": 1",
          b"\"tick\": -1", b"PAR1", b"\xef\xbb\xbf", b"\\u0000", b"\xe2\x80\xae"]
edit = st.tuples(st.integers(0, 1 << 20), st.integers(0, 8),
                 st.one_of(st.binary(max_size=6), st.sampled_from(TOKENS)))
SEEDS = {kind: seeds(kind) for kind in TARGETS}
BUDGET = {"hfa": 60, "trace": 80, "world": 200, "experiment": 40, "part": 150}

# Inputs that once failed a reader the wrong way (found by benchmarks/fuzz.py), kept so they
# never do again: tests/samples/fuzz/<reader>-<sha>.bin.
SAMPLES = Path(__file__).resolve().parent / "samples" / "fuzz"
REGRESSIONS = [(path.name.split("-", 1)[0], path.read_bytes())
               for path in sorted(SAMPLES.glob("*.bin"))]


@pytest.mark.parametrize("kind, data", REGRESSIONS, ids=[f"{k}-{i}" for i, (k, _) in
                                                         enumerate(REGRESSIONS)])
def test_a_crash_found_once_stays_fixed(kind, data) -> None:
    assert kind in TARGETS
    TARGETS[kind](data)


@pytest.mark.parametrize("kind", sorted(TARGETS))
def test_random_bytes_and_edited_real_files_give_located_errors(kind) -> None:
    @settings(max_examples=BUDGET[kind], deadline=None, database=None,
              suppress_health_check=list(HealthCheck), derandomize=True)
    @given(st.one_of(st.binary(max_size=400),
                     st.tuples(st.sampled_from(SEEDS[kind]), st.lists(edit, max_size=6))
                     .map(lambda pair: mutate(*pair))))
    def check(data: bytes) -> None:
        TARGETS[kind](data)

    check()
