"""Fuzz targets: one per reader of the package (BAD-INPUTS.md), each taking the bytes of one
input and failing only the way a reader must never fail — with an exception other than the
reader's own located error. Shared by tests/test_fuzz.py (hypothesis, bounded, in the suite)
and benchmarks/fuzz.py (longer runs, with figures).

- ``hfa``: a library file parsed and resolved against the forage library beside it
  (:func:`hitab_dsl.model.load_library` with the text unsaved over ``forager.hfa``);
- ``trace``: a trace read against the forage library;
- ``world``: a world config checked (forage or patrol);
- ``experiment``: an experiment file checked (its library the forage one);
- ``part``: a results part read (:func:`hitab_dsl.experiments.store.read_part`).

Each seed corpus is the shipped files of that kind, so mutations start from real inputs.
"""

from __future__ import annotations

import functools
import tempfile
from pathlib import Path
from typing import Callable

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ROOT / "library" / "forage"


@functools.lru_cache(maxsize=1)
def _forage():
    from hitab_dsl.model import load_library

    return load_library(LIBRARY)


@functools.lru_cache(maxsize=1)
def _scratch() -> Path:
    return Path(tempfile.mkdtemp(prefix="hitab-fuzz-"))


def hfa_target(data: bytes) -> None:
    """Parse and resolve: diagnostics only, never an exception."""
    from hitab_dsl.language.parser import parse_bytes
    from hitab_dsl.model import load_library

    result = parse_bytes(data, "fuzz.hfa")
    assert result.ok or result.diagnostics
    text = data.decode("utf-8", "replace")
    library = load_library(LIBRARY, unsaved={LIBRARY / "forager.hfa": text})
    assert library.ok or library.errors


def trace_target(data: bytes) -> None:
    from hitab_dsl.learning.traces import read_trace

    path = _scratch() / "fuzz.jsonl"
    path.write_bytes(data)
    header, examples, diagnostics = read_trace(path, _forage())
    assert header is not None or diagnostics


def world_target(data: bytes) -> None:
    from hitab_dsl.worlds.config import check_world_config

    config, diagnostics = check_world_config(data.decode("utf-8", "replace"), "fuzz.toml")
    assert config is not None or diagnostics


def experiment_target(data: bytes) -> None:
    from hitab_dsl.experiments.spec import check_experiment

    path = LIBRARY / "experiments" / "fuzz.toml"  # a path only: its ../ paths resolve
    experiment, diagnostics = check_experiment(data.decode("utf-8", "replace"), path)
    assert experiment is not None or diagnostics


def part_target(data: bytes) -> None:
    from hitab_dsl.experiments.store import DamagedPart, read_part

    path = _scratch() / "fuzz.parquet"
    path.write_bytes(data)
    try:
        rows = read_part(path)
    except DamagedPart as error:
        assert error.why
        return
    assert isinstance(rows, list)


def _part_seed() -> bytes:
    import io

    import pyarrow as pa
    import pyarrow.parquet as pq

    from hitab_dsl.experiments.store import SCHEMA

    row = {"experiment": "x", "treatment": "t", "run": 0, "status": "ok", "error": "",
           "seed_entropy": "1", "spawn_key": [1, 0], "ticks": [10], "values": [3], "final": 3,
           "engine": "batched", "steps": 10, "config_hash": "c", "library_hash": "l",
           "experiment_hash": "e", "versions": "{}", "seconds": 0.1}
    buffer = io.BytesIO()
    pq.write_table(pa.Table.from_pylist([row], schema=SCHEMA), buffer)
    return buffer.getvalue()


def seeds(kind: str) -> list[bytes]:
    """Real inputs of the kind, to mutate."""
    if kind == "hfa":
        files = sorted(ROOT.glob("library/*/*.hfa"))
    elif kind == "trace":
        files = sorted(ROOT.glob("library/forage/traces/*.jsonl"))
    elif kind == "world":
        files = sorted(ROOT.glob("library/*/worlds/*.toml"))
    elif kind == "experiment":
        files = sorted(ROOT.glob("library/forage/experiments/*.toml"))
    else:
        return [_part_seed()]
    return [path.read_bytes() for path in files]


TARGETS: dict[str, Callable[[bytes], None]] = {
    "hfa": hfa_target, "trace": trace_target, "world": world_target,
    "experiment": experiment_target, "part": part_target,
}


def mutate(data: bytes, edits: list[tuple[int, int, bytes]]) -> bytes:
    """``data`` with each (position, deleted length, inserted bytes) edit applied in turn,
    positions taken modulo the length: the fuzzers' way from a seed to a neighbour."""
    out = bytearray(data)
    for position, length, inserted in edits:
        at = position % (len(out) + 1)
        out[at:at + length] = inserted
    return bytes(out)
