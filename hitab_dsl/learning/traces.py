"""Demonstration traces: JSON Lines files of training examples, and what they teach per state.

A trace is the record of one demonstration of one HFA (DESIGN.md section 4):

- **line 1, the header**: ``{"format": "hitab-trace", "version": 2, "library_hash": ...,
  "hfa": "Goto", "hfa_signature": ..., "recording": {"rule": "stays", ...}, "created_by":
  "hitab_dsl 0.1.0"}``, optionally with ``"seed"`` (a non-negative integer), ``"world"`` and
  ``"notes"`` (strings). ``recording`` is the recording rule that made the examples
  (:class:`~hitab_dsl.learning.recording.RecordingRule`); version 1 traces have none and were
  all made by the paper's rule, which is how they are read. ``library_hash``
  (:func:`library_hash`) fixes the library text the demonstration ran against;
  ``hfa_signature`` (:func:`hfa_signature`) fixes what an example of the HFA means: its
  parameters, its states in order and its feature columns in order.
- **every following line, one example**: ``{"id", "tick", "agent", "hfa", "bindings", "from",
  "to", "features", "kind"}`` — :class:`~hitab_dsl.learning.examples.Example` with ``source``
  written ``from`` and ``target`` written ``to``. ``features`` maps every column key of the HFA
  to a number (booleans 0/1, categoricals the index of the value; docs/semantics.md S2).
  ``kind`` is ``switch``, ``default``, ``stay`` (version 2) or ``correction``.

Lines are written with sorted keys, one object per line, each ending in a newline; floats are
written with ``repr`` so they read back as the identical float. The schema of both kinds of
line ships as ``hitab_dsl/schemas/trace.schema.json`` (:func:`schema`).

Ticks: the examples of one agent come in tick order. Several examples of one agent may share a
tick — a switch ⟨S_t, f_t, S_t+1⟩ and its default ⟨S_t+1, f_t, S_t+1⟩ are recorded on the same
tick, and so can two switches the demonstrator made between two ticks (each from the state the
previous one entered) — but two examples of the same agent, tick, kind *and* source state are a
duplicate (T141), and a tick smaller than one already seen for the agent is an error (T140).

Reading (:func:`read_trace`) never raises for a bad file: every problem becomes a
:class:`~hitab_dsl.diagnostics.Diagnostic` with a stable code (:data:`CODES`), the line
(column 1) and a hint, all of a file in one pass, sorted by line. The format/version check
comes first: a file with a missing or unknown header, or from a newer version, gets that error
and its JSON-level errors only — nothing else of it can be trusted.

Warnings carry a ``W`` first letter, as everywhere in hitab_dsl (``Diagnostic.severity`` reads
it): ``WT110`` is the stale-library override that ``T110`` would otherwise be, ``WT124`` a
truncated last line dropped on request. ``WT2xx`` are the findings of :func:`analyse`.

:func:`analyse` is the per-state report of ``hitab traces check``, as data: examples by kind,
contradictions, leave-one-out accuracy of a ``DecisionTreeClassifier(random_state=0)``,
states with too few examples, constant and duplicated features.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import numbers
import os
import re
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import IO, Any, Iterable, Mapping, Sequence

import numpy as np

from hitab_dsl.atomic import atomic_write
from hitab_dsl.atomic import open_stream
from hitab_dsl.reading import InputTooLarge, UnreadableInput, package_text, read_capped
from hitab_dsl.diagnostics import Diagnostic, Related, Span, did_you_mean
from hitab_dsl.learning.examples import Example, ExampleKind
from hitab_dsl.learning.recording import PAPER, STAYS, RecordingError, RecordingRule, as_rule
from hitab_dsl.model import model as m

TRACE_FORMAT = "hitab-trace"
TRACE_VERSION = 2
"""The newest trace format version this hitab_dsl reads (version 2 added the header's
``recording`` and the ``stay`` kind; version 1 traces are read as recorded by the paper's rule).
It writes the oldest version that says what a trace holds: version 1 for the paper's rule
(:func:`make_header`), so a paper-rule trace is byte for byte what earlier releases wrote and
the shipped traces, which the trained libraries name by hash, regenerate exactly."""
MAX_TRACE_BYTES = 64 * 1024 * 1024
"""Default size limit of :func:`read_trace`, checked before reading (T101)."""
SIGNATURE_VERSION = 1

HEADER_REQUIRED = ("format", "version", "library_hash", "hfa", "hfa_signature", "created_by")
HEADER_REQUIRED_SINCE = {"recording": 2}  # keys a header must have from that version on
HEADER_OPTIONAL = ("seed", "world", "notes")
EXAMPLE_KEYS = ("id", "tick", "agent", "hfa", "bindings", "from", "to", "features", "kind")

CODES: dict[str, str] = {
    # The file as a whole.
    "T100": "the trace cannot be read (missing, a directory, no permission)",
    "T101": "the trace is larger than the size limit (checked before reading)",
    "T102": "invalid UTF-8 on a line (byte offset given)",
    "T103": "empty file: no header",
    # The header (line 1).
    "T104": "line 1 is not a trace header, or a header line appears after line 1",
    "T105": "unknown format (not `hitab-trace`)",
    "T106": "unsupported version: newer than this hitab_dsl reads (both named), or invalid",
    "T107": "header field missing, unknown, or of the wrong type",
    "T108": "the header's HFA is not in the library (close matches)",
    "T109": "the HFA changed since recording: hfa_signature differs",
    "T110": "the library changed since recording: library_hash differs (WT110 with allow_stale)",
    "T111": "the trace records another HFA than the one asked for",
    "T112": "the header's `recording` is not a recording rule (its rule or parameters)",
    "T113": "traces recorded by different rules given together (WT113 with --mix-recordings)",
    "T114": "--recording asks for examples the trace's own rule cannot give",
    # JSON Lines.
    "T120": "not one JSON object: syntax error, blank line, another value, nesting too deep",
    "T121": "NaN, Infinity or -Infinity token",
    "T122": "duplicate key in an object",
    "T123": "a number that is not finite as a 64-bit float (1e999, a huge integer)",
    "T124": "truncated last line: no final newline and not valid JSON (WT124 when dropped)",
    # One example.
    "T130": "example key missing or unknown, or id/tick/agent/from/to/features of the wrong type",
    "T131": "the example's hfa differs from the header's",
    "T132": "unknown state in from/to (close matches)",
    "T133": "unknown feature key (close matches)",
    "T134": "missing feature keys",
    "T135": "a feature value that is not a number (true, \"true\", null, a list...)",
    "T136": "a feature value outside its column's domain (boolean not 0/1, categorical index)",
    "T137": "bindings: unknown or missing parameter, wrong type, unknown target, out of range",
    "T138": "unknown kind (not switch, default, stay or correction; stay from version 2)",
    # Between examples.
    "T140": "an agent's tick smaller than one of its earlier examples",
    "T141": "duplicate example: same agent, tick, kind and source state",
    "T142": "duplicate id",
    # Warnings: accepted, reported.
    "WT110": "library_hash differs, accepted because of allow_stale / --allow-stale",
    "WT124": "truncated last line dropped (drop_truncated_last_line / --drop-truncated)",
    "WT113": "traces recorded by different rules, accepted because of --mix-recordings",
    "WT201": "a state with fewer examples than the minimum (none: it stays in itself)",
    "WT202": "contradictory examples: identical features in one state, different next states",
    "WT203": "a feature constant over a state's examples",
    "WT204": "two features equal over a state's examples",
    "WT205": "near-contradictions: close features in one state, different next states",
    "WT206": "a state's leave-one-out accuracy is under the minimum",
}

_HEX64 = re.compile(r"^[0-9a-f]{64}$")


def schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of one trace line: a header or an example."""
    text = package_text("schemas/trace.schema.json")
    return json.loads(text)


def _created_by() -> str:
    try:
        return f"hitab_dsl {metadata.version('hitab_dsl')}"
    except metadata.PackageNotFoundError:  # running from a source tree that is not installed
        return "hitab_dsl unknown"


# ---- hashes ---------------------------------------------------------------------------------


def _sha256_json(value: object) -> str:
    text = json.dumps(value, sort_keys=True, ensure_ascii=True, separators=(",", ":"),
                      allow_nan=False)
    return hashlib.sha256(text.encode("ascii")).hexdigest()


def library_hash(library: m.Library, hfa: str | m.HfaDef | None = None) -> str:
    """SHA-256 (hex) of a library.

    With ``hfa`` (what trace headers record): the hash of what that HFA's examples mean — every
    HFA it runs or directs, recursively, the world primitives (flags, targets, behaviors,
    features) those name, and for a controller's HFA the controller's features and targets, as
    resolved data without source positions, but not the HFA's own rules and learned trees,
    which training rewrites. Comments, formatting, unrelated HFAs (a trained copy saved beside
    the original, say) and primitives it never names (one added for another HFA) leave it
    unchanged.

    Without ``hfa``: the library's whole text — the sorted (path, text) pairs of its files,
    paths relative to the folder that holds them all, so the hash depends on neither the
    working directory nor where the library lives."""
    if hfa is not None:
        return _hfa_closure_hash(library, library.hfa(hfa) if isinstance(hfa, str) else hfa)
    paths = list(library.files)
    root = os.path.commonpath([os.path.dirname(os.path.abspath(p)) for p in paths]) if paths \
        else "."
    pairs = sorted((Path(os.path.relpath(os.path.abspath(p), root)).as_posix(), text)
                   for p, text in library.files.items())
    return _sha256_json({"library": SIGNATURE_VERSION, "files": [list(p) for p in pairs]})


def _hfa_closure_hash(library: m.Library, hfa: m.HfaDef) -> str:
    from hitab_dsl.bundle.compile import bundle
    from hitab_dsl.graphs.build import uses_graph

    document = _without_sources(bundle(library))
    graph = uses_graph(library)
    closure = sorted({hfa.qualified} | nx_descendants(graph, hfa.qualified))
    hfas = {q: document["hfas"][q] for q in closure if q in document["hfas"]}
    own = dict(hfas[hfa.qualified])
    for key in ("rules", "any_rules", "learned"):
        own.pop(key, None)
    hfas[hfa.qualified] = own
    meaning: dict[str, object] = {"hfas": hfas}
    if hfa.scope is not None:
        scope = dict(document["controllers"][hfa.scope])
        scope.pop("hfas", None)
        meaning["controller"] = scope
    # The primitives named by what is in so far: features first (a flag feature names its
    # flag), then behaviors (they name the flags they raise), then targets and flags.
    for kind in ("features", "behaviors", "targets"):
        named = _strings(meaning)
        meaning[kind] = {k: v for k, v in document[kind].items() if k in named}
    named = _strings(meaning)
    meaning["flags"] = [f for f in document["flags"] if f in named]
    return _sha256_json({"closure": SIGNATURE_VERSION, "hfa": hfa.qualified,
                         "world": document["world"], **meaning})


def _strings(value: object) -> set[str]:
    """Every string value in a JSON-like structure (what it names)."""
    found: set[str] = set()
    stack = [value]
    while stack:
        item = stack.pop()
        if isinstance(item, str):
            found.add(item)
        elif isinstance(item, dict):
            stack.extend(item.values())
        elif isinstance(item, (list, tuple)):
            stack.extend(item)
    return found


def nx_descendants(graph: "object", node: str) -> set[str]:
    import networkx as nx

    return set(nx.descendants(graph, node)) if node in graph else set()  # type: ignore[arg-type]


def _without_sources(value: object) -> object:
    if isinstance(value, dict):
        return {k: _without_sources(v) for k, v in value.items() if k not in ("source", "files")}
    if isinstance(value, list):
        return [_without_sources(v) for v in value]
    return value


def hfa_signature(hfa: m.HfaDef) -> str:
    """SHA-256 (hex) of what an example of ``hfa`` means: its qualified name, its parameters
    (name and type), its state names in order and its columns (key, type, categorical values)
    in order. Rules, learned trees, ranges and comments do not enter it."""
    return _sha256_json({
        "signature": SIGNATURE_VERSION,
        "hfa": hfa.qualified,
        "params": [[p.name, p.kind] for p in hfa.params],
        "states": list(hfa.states),
        "columns": [[c.key, c.kind, list(c.values)] for c in hfa.columns],
    })


# ---- header ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class TraceHeader:
    """Line 1 of a trace. Build one with :func:`make_header`."""

    library_hash: str
    hfa: str  # qualified name
    hfa_signature: str
    created_by: str
    seed: int | None = None
    world: str | None = None
    notes: str | None = None
    format: str = TRACE_FORMAT
    version: int = TRACE_VERSION
    recording: RecordingRule = PAPER  # the rule that made the examples (version 1: the paper's)

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"format": self.format, "version": self.version,
                               "library_hash": self.library_hash, "hfa": self.hfa,
                               "hfa_signature": self.hfa_signature, "created_by": self.created_by}
        if self.version >= HEADER_REQUIRED_SINCE["recording"]:
            out["recording"] = self.recording.to_json()
        for key in HEADER_OPTIONAL:
            value = getattr(self, key)
            if value is not None:
                out[key] = value
        return out


def make_header(library: m.Library, hfa: str | m.HfaDef, *, seed: int | None = None,
                world: str | None = None, notes: str | None = None,
                recording: RecordingRule | str = PAPER) -> TraceHeader:
    """The header of a trace of ``hfa`` (a name as :meth:`Library.hfa` takes, or the def)
    whose examples were recorded by ``recording`` (a rule or its text). The paper's rule gets
    version 1, which means that rule and has no ``recording`` key; any other version 2."""
    definition = library.hfa(hfa) if isinstance(hfa, str) else hfa
    rule = as_rule(recording)
    return TraceHeader(library_hash=library_hash(library, definition), hfa=definition.qualified,
                       hfa_signature=hfa_signature(definition), created_by=_created_by(),
                       seed=seed, world=world, notes=notes, recording=rule,
                       version=1 if rule == PAPER else TRACE_VERSION)


# ---- writing --------------------------------------------------------------------------------


def example_to_json(example: Example) -> dict[str, Any]:
    """One example line as a JSON object (``source``/``target`` become ``from``/``to``)."""
    kind = example.kind.value if isinstance(example.kind, ExampleKind) else \
        ExampleKind(example.kind).value
    return {
        "id": int(example.id), "tick": int(example.tick), "agent": int(example.agent),
        "hfa": example.hfa, "bindings": dict(example.bindings),
        "from": example.source, "to": example.target,
        "features": {k: float(v) for k, v in example.features.items()},
        "kind": kind,
    }


def _line(obj: Mapping[str, Any]) -> str:
    # allow_nan=False: a NaN or infinity is refused here (ValueError), never written.
    return json.dumps(obj, sort_keys=True, ensure_ascii=True, allow_nan=False) + "\n"


def write_trace(path: str | Path, header: TraceHeader, examples: Iterable[Example]) -> None:
    """Write a whole trace atomically (temporary file + os.replace). Raises ValueError for a
    non-finite feature value or an unknown kind (never writes what the reader would reject)."""
    parts = [_line(header.to_json())]
    parts.extend(_line(example_to_json(e)) for e in examples)
    atomic_write(path, "".join(parts))


class TraceWriter:
    """Appends examples to a trace as they are recorded; each line is flushed as it is written,
    so a crash keeps every example before it (a line cut short reads back as T124, which
    ``--drop-truncated`` drops).

    ::

        with TraceWriter("demo.jsonl", make_header(lib, "Goto")) as trace:
            trace.append(example)

    Refuses to overwrite an existing file unless ``overwrite=True``. ``fsync=True`` also syncs
    every line to disk (survives a power cut, costs a disk round trip per example); the file
    is always synced on :meth:`close`.
    """

    def __init__(self, path: str | Path, header: TraceHeader, *, overwrite: bool = False,
                 fsync: bool = False):
        self.path = Path(path)
        self.header = header
        self.count = 0
        self._fsync = fsync
        self._ids: set[int] = set()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._handle: IO[str] | None = open_stream(self.path, overwrite=overwrite)
        self._write(_line(header.to_json()))

    def _write(self, text: str) -> None:
        if self._handle is None:
            raise ValueError(f"trace {self.path} is closed")
        self._handle.write(text)
        self._handle.flush()
        if self._fsync:
            os.fsync(self._handle.fileno())

    def append(self, example: Example) -> None:
        if example.hfa != self.header.hfa:
            raise ValueError(f"example {example.id} is of hfa `{example.hfa}`; this trace "
                             f"records `{self.header.hfa}`")
        if example.id in self._ids:
            raise ValueError(f"example id {example.id} already written to {self.path}")
        line = _line(example_to_json(example))  # raises before anything is written
        self._write(line)
        self._ids.add(example.id)
        self.count += 1

    def close(self) -> None:
        if self._handle is not None:
            self._handle.flush()
            os.fsync(self._handle.fileno())
            self._handle.close()
            self._handle = None

    def __enter__(self) -> "TraceWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---- reading --------------------------------------------------------------------------------


class _Rejected(ValueError):
    """Raised from inside json.loads by the hooks; carries the code and message."""

    def __init__(self, code: str, message: str, hint: str | None = None):
        super().__init__(message)
        self.code = code
        self.message = message
        self.hint = hint


def _reject_constant(token: str) -> float:
    raise _Rejected("T121", f"`{token}` is not a JSON number",
                    "JSON has no NaN or infinity; a feature must be a finite number")


def _finite_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise _Rejected("T123", f"number `{_short(text)}` overflows a 64-bit float",
                        "feature values must be finite numbers")
    return value


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise _Rejected("T122", f"duplicate key `{key}`",
                            "each key appears once per object; JSON readers would keep only "
                            "one of the values")
        out[key] = value
    return out


_DECODER = json.JSONDecoder(parse_constant=_reject_constant, parse_float=_finite_float,
                            object_pairs_hook=_no_duplicates)
_KINDS = tuple(k.value for k in ExampleKind)
_KINDS_V1 = ("switch", "default", "correction")
_JSON_TYPES = {list: "array", str: "string", int: "number", float: "number", bool: "boolean",
               type(None): "null"}
_FREE_KINDS = frozenset({"continuous", "angle"})  # column kinds whose every finite value is valid
_EXAMPLE_KEY_SET = frozenset(EXAMPLE_KEYS)


def _loads(text: str) -> Any:
    return _DECODER.decode(text)


def _short(value: object, width: int = 40) -> str:
    text = value if isinstance(value, str) else json.dumps(value, ensure_ascii=True,
                                                            default=repr)
    return text if len(text) <= width else text[:width - 3] + "..."


def _show(value: object) -> str:
    """A JSON value as it was written: ``true``, ``"true"``, ``null``, ``[1]``."""
    try:
        return _short(json.dumps(value, ensure_ascii=True))
    except (TypeError, ValueError):
        return _short(repr(value))


def _finite(value: Any) -> bool:
    try:
        return math.isfinite(float(value))
    except OverflowError:  # an integer beyond the float range
        return False


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: object) -> bool:
    if type(value) is float or type(value) is int:  # the common case, fast
        return True
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


class _Reader:
    def __init__(self, path: str, library: m.Library, *, hfa: str | None,
                 drop_truncated: bool, allow_stale: bool, max_bytes: int):
        self.path = path
        self.library = library
        self.want_hfa = hfa
        self.drop_truncated = drop_truncated
        self.allow_stale = allow_stale
        self.max_bytes = max_bytes
        self.diagnostics: list[Diagnostic] = []
        self.header: TraceHeader | None = None
        self.hfa: m.HfaDef | None = None
        self.hfa_name: str | None = None
        self.version = TRACE_VERSION
        self._offsets: list[int] = []  # byte offset of each line's start
        self._columns: dict[str, m.Column] | None = None  # the HFA's, by key
        self._target_names: set[str] | None = None

    def add(self, code: str, message: str, line: int = 0, hint: str | None = None,
            related: Sequence[Related] = ()) -> None:
        span = Span(line, 1, line, 1) if line else Span(0, 0, 0, 0)
        self.diagnostics.append(Diagnostic(code, message, self.path, span, hint, tuple(related)))

    # -- the file --

    def read(self) -> tuple[TraceHeader | None, list[Example], list[Diagnostic]]:
        data = self._bytes()
        if data is None:
            return None, [], self._sorted()
        lines = self._lines(data)
        if not lines:
            if not self.diagnostics:
                self.add("T103", "empty trace: no header line", 1,
                         'a trace starts with {"format": "hitab-trace", "version": 2, ...}')
            elif self.drop_truncated:
                self.add("T103", "no header line: line 1 was cut short and dropped", 1,
                         "the recording stopped before its header was written")
            return None, [], self._sorted()
        parsed: dict[int, Any] = {}
        for number, raw in lines:
            obj = self._parse(number, raw)
            if obj is not None:
                parsed[number] = obj
        if 1 not in parsed or not self._header(parsed[1]):
            return self.header, [], self._sorted()
        examples = []
        for number, raw in lines[1:]:
            if number in parsed:
                example = self._example(number, parsed[number])
                if example is not None:
                    examples.append(example)
        rejected = self._between(examples)
        return self.header, [e for e in examples if e.line not in rejected], self._sorted()

    def _sorted(self) -> list[Diagnostic]:
        return sorted(dict.fromkeys(self.diagnostics), key=Diagnostic.sort_key)

    def _bytes(self) -> bytes | None:
        try:
            return read_capped(self.path, self.max_bytes)
        except InputTooLarge as error:
            self.add("T101", f"trace is {error.size:,} bytes, larger than the limit of "
                     f"{self.max_bytes:,} bytes; not read",
                     hint="split the demonstration into several traces, or raise max_bytes")
        except UnreadableInput as error:
            self.add("T100", f"cannot read the trace: it {error.reason}",
                     hint="a trace is a regular JSON Lines file")
        except OSError as error:
            self.add("T100", f"cannot read the trace: {error.strerror or error}")
        return None

    def _lines(self, data: bytes) -> list[tuple[int, bytes]]:
        """(line number, raw bytes) of every line worth parsing; handles a truncated end."""
        offset = 3 if data.startswith(b"\xef\xbb\xbf") else 0
        raw = data[offset:].split(b"\n")
        ends_with_newline = raw[-1] == b""
        if ends_with_newline:
            raw.pop()
        position = offset
        for piece in raw:
            self._offsets.append(position)
            position += len(piece) + 1
        lines = list(enumerate(raw, start=1))
        if lines and not ends_with_newline and self._truncated(lines[-1][1]):
            number = lines[-1][0]
            if self.drop_truncated:
                self.add("WT124", f"line {number} is cut short (no final newline, not valid "
                         "JSON): dropped", number,
                         "the recording probably stopped mid-line; everything before it is kept")
            else:
                self.add("T124", f"line {number} is cut short: the file does not end in a "
                         "newline and the line is not valid JSON", number,
                         "the recording probably stopped mid-line; --drop-truncated "
                         "(drop_truncated_last_line=True) drops it and keeps the rest")
            lines.pop()
        return lines

    @staticmethod
    def _truncated(raw: bytes) -> bool:
        try:
            _loads(raw.decode("utf-8"))
        except _Rejected:
            return False  # complete JSON with a bad value: reported as such
        except (UnicodeDecodeError, ValueError, RecursionError):
            return True
        return False

    def _parse(self, number: int, raw: bytes) -> Any:
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as error:
            at = self._offsets[number - 1] + error.start
            self.add("T102", f"invalid UTF-8: byte 0x{raw[error.start]:02x} at byte offset "
                     f"{at} of the file", number, "traces are UTF-8 text")
            return None
        if not text.strip():
            self.add("T120", "blank line", number,
                     "a trace has one JSON object per line and no blank lines")
            return None
        try:
            value = _loads(text)
        except _Rejected as error:
            self.add(error.code, error.message, number, error.hint)
            return None
        except RecursionError:
            self.add("T120", "JSON nested too deeply", number,
                     "trace lines are flat objects; this is not a trace")
            return None
        except ValueError as error:  # JSONDecodeError, or an integer too long to convert
            message = error.msg if isinstance(error, json.JSONDecodeError) else str(error)
            column = f" at character {error.colno}" if isinstance(error, json.JSONDecodeError) \
                else ""
            self.add("T120", f"not valid JSON: {message}{column}", number,
                     "each line is one JSON object")
            return None
        if not isinstance(value, dict):
            self.add("T120", f"a JSON {_JSON_TYPES.get(type(value), 'value')} where an "
                     "object belongs", number,
                     "each line is one JSON object")
            return None
        return value

    # -- the header --

    def _header(self, obj: dict[str, Any]) -> bool:
        """Check line 1; False when nothing after it can be checked."""
        if "format" not in obj:
            if {"from", "to"} <= set(obj) or "features" in obj:
                self.add("T104", "line 1 is an example, not the trace header", 1,
                         'a trace starts with {"format": "hitab-trace", "version": 2, ...}; '
                         "write traces with hitab_dsl.learning.traces")
            else:
                self.add("T104", "line 1 is not a trace header: it has no `format`", 1,
                         'a trace starts with {"format": "hitab-trace", "version": 2, ...}')
            return False
        if obj["format"] != TRACE_FORMAT:
            self.add("T105", f"unknown format {_show(obj['format'])}", 1,
                     f'a trace header says "format": "{TRACE_FORMAT}"')
            return False
        version = obj.get("version")
        if "version" not in obj:
            self.add("T106", "the header has no `version`", 1,
                     f'add "version": {TRACE_VERSION}')
            return False
        if not _is_int(version) or version < 1:
            self.add("T106", f"invalid version {_show(version)}", 1,
                     f"versions are positive integers; this hitab_dsl reads {TRACE_VERSION}")
            return False
        if version > TRACE_VERSION:
            self.add("T106", f"trace format version {version} is newer than this hitab_dsl "
                     f"reads (version {TRACE_VERSION})", 1,
                     "upgrade hitab_dsl to read it")
            return False
        since = [k for k, v in HEADER_REQUIRED_SINCE.items() if version >= v]
        known = HEADER_REQUIRED + tuple(since) + HEADER_OPTIONAL
        ok = True
        for key in obj:
            if key not in known:
                hint = did_you_mean(key, known)
                if key in HEADER_REQUIRED_SINCE:
                    hint = (f"`{key}` is a key of version {HEADER_REQUIRED_SINCE[key]} headers; "
                            f"write \"version\": {HEADER_REQUIRED_SINCE[key]}")
                self.add("T107", f"unknown header key `{key}`", 1,
                         hint or "header keys: " + ", ".join(known))
        for key in HEADER_REQUIRED + tuple(since):
            if key not in obj:
                hint = "write traces with hitab_dsl.learning.traces.make_header"
                if key == "recording":
                    hint = ('say which rule recorded the examples, e.g. "recording": {"rule": '
                            '"paper"}; `hitab traces header` writes a header')
                self.add("T107", f"the header has no `{key}`", 1, hint)
                ok = False
        recording = PAPER
        if "recording" in obj and "recording" in since:
            try:
                recording = RecordingRule.from_json(obj["recording"])
            except RecordingError as error:
                self.add("T112", f"`recording`: {error}", 1,
                         'e.g. "recording": {"rule": "paper"} or '
                         + json.dumps(STAYS.to_json(), sort_keys=True))
                ok = False
        self.version = version
        for key in ("library_hash", "hfa_signature"):
            if key in obj and not (isinstance(obj[key], str) and _HEX64.match(obj[key])):
                self.add("T107", f"`{key}` must be 64 lowercase hex digits (SHA-256), got "
                         f"{_show(obj[key])}", 1)
                ok = False
        for key in ("hfa", "created_by", "world", "notes"):
            if key in obj and not isinstance(obj[key], str):
                self.add("T107", f"`{key}` must be a string, got {_show(obj[key])}", 1)
                ok = ok and key not in ("hfa", "created_by")
        if "seed" in obj and not (_is_int(obj["seed"]) and obj["seed"] >= 0):
            self.add("T107", f"`seed` must be a non-negative integer, got {_show(obj['seed'])}", 1)
        name = obj.get("hfa")
        if not isinstance(name, str):
            return False
        self.hfa_name = name
        if ok:
            self.header = TraceHeader(
                library_hash=obj["library_hash"], hfa=name, hfa_signature=obj["hfa_signature"],
                created_by=obj["created_by"],
                seed=obj["seed"] if _is_int(obj.get("seed")) else None,
                world=obj["world"] if isinstance(obj.get("world"), str) else None,
                notes=obj["notes"] if isinstance(obj.get("notes"), str) else None,
                version=version, recording=recording)
        every = self.library.all_hfas()
        self.hfa = every.get(name)
        if self.hfa is not None:
            self._columns = {c.key: c for c in self.hfa.columns}
        if self.hfa is None:
            self.add("T108", f"unknown HFA `{name}`: the library has no such HFA", 1,
                     did_you_mean(name, every) or "HFAs of the library: " + ", ".join(every))
        if self.want_hfa is not None:
            try:
                wanted = self.library.hfa(self.want_hfa).qualified
            except KeyError:
                wanted = self.want_hfa
            if wanted != name:
                self.add("T111", f"this trace records HFA `{name}`, not `{wanted}`", 1,
                         "give the traces of one HFA, or leave out --hfa")
        if self.hfa is None:
            return True  # the examples still get their structural checks
        signature = obj.get("hfa_signature")
        if isinstance(signature, str) and signature != hfa_signature(self.hfa):
            self.add("T109", f"HFA `{name}` changed since this trace was recorded: its "
                     "parameters, states or feature columns differ (hfa_signature)", 1,
                     "re-record the demonstration against the current HFA; the lines below "
                     "were checked against the current HFA")
        recorded = obj.get("library_hash")
        if isinstance(recorded, str) and recorded != library_hash(self.library, self.hfa):
            if self.allow_stale:
                self.add("WT110", "the library changed since this trace was recorded "
                         "(library_hash differs); accepted because of allow_stale", 1,
                         "the HFA's signature was checked separately; other parts of the "
                         "library (features, behaviors) may mean something else now")
            else:
                self.add("T110", "the library changed since this trace was recorded "
                         "(library_hash differs)", 1,
                         "if the changes do not affect this demonstration, pass --allow-stale "
                         "(allow_stale=True); the override is reported")
        return True

    # -- one example --

    def _example(self, line: int, obj: dict[str, Any]) -> Example | None:
        before = len(self.diagnostics)
        if "format" in obj:
            self.add("T104", f"a second header at line {line}", line,
                     "traces cannot be concatenated; give each file to `hitab traces check`")
            return None
        if obj.keys() != _EXAMPLE_KEY_SET:
            self._keys(line, obj)
        for key in ("id", "tick", "agent"):
            if key in obj and not (_is_int(obj[key]) and obj[key] >= 0):
                self.add("T130", f"`{key}` must be a non-negative integer, got "
                         f"{_show(obj[key])}", line)
        if "hfa" in obj:
            if not isinstance(obj["hfa"], str):
                self.add("T130", f"`hfa` must be a string, got {_show(obj['hfa'])}", line)
            elif self.hfa_name is not None and obj["hfa"] != self.hfa_name:
                self.add("T131", f"example of hfa `{obj['hfa']}` in a trace of `{self.hfa_name}`",
                         line, "a trace records one HFA (the header's)")
        for key in ("from", "to"):
            if key not in obj:
                continue
            state = obj[key]
            if not isinstance(state, str):
                self.add("T130", f"`{key}` must be a state name, got {_show(state)}", line)
            elif self.hfa is not None and state not in self.hfa.states:
                self.add("T132", f"unknown state `{state}` in `{key}`: not a state of "
                         f"`{self.hfa.qualified}`", line,
                         did_you_mean(state, self.hfa.states)
                         or "states: " + ", ".join(self.hfa.states))
        if "kind" in obj:
            kind = obj["kind"]
            kinds = _KINDS if self.version >= 2 else _KINDS_V1
            if not isinstance(kind, str) or kind not in kinds:
                hint = (did_you_mean(kind, kinds) if isinstance(kind, str) else None) \
                    or "kinds: " + ", ".join(kinds)
                if kind in _KINDS:
                    hint = f"`{kind}` examples come with version 2 traces"
                self.add("T138", f"unknown kind {_show(kind)}", line, hint)
        features: dict[str, float] = {}
        if "features" in obj:
            if isinstance(obj["features"], dict):
                features = self._features(line, obj["features"])
            else:
                self.add("T130", f"`features` must be an object, got {_show(obj['features'])}",
                         line)
        if "bindings" in obj:
            if isinstance(obj["bindings"], dict):
                self._bindings(line, obj["bindings"])
            else:
                self.add("T130", f"`bindings` must be an object, got {_show(obj['bindings'])}",
                         line)
        if len(self.diagnostics) > before:
            return None
        return Example(id=obj["id"], tick=obj["tick"], agent=obj["agent"], hfa=obj["hfa"],
                       bindings=dict(obj["bindings"]), source=obj["from"], target=obj["to"],
                       features=features, kind=ExampleKind(obj["kind"]), trace=self.path,
                       line=line)

    def _keys(self, line: int, obj: dict[str, Any]) -> None:
        for key in obj:
            if key not in _EXAMPLE_KEY_SET:
                self.add("T130", f"unknown key `{key}`", line,
                         did_you_mean(key, EXAMPLE_KEYS) or "keys: " + ", ".join(EXAMPLE_KEYS))
        missing = [k for k in EXAMPLE_KEYS if k not in obj]
        if missing:
            self.add("T130", "missing key" + ("s " if len(missing) > 1 else " ")
                     + ", ".join(f"`{k}`" for k in missing), line,
                     "an example has " + ", ".join(EXAMPLE_KEYS))

    def _features(self, line: int, given: dict[str, Any]) -> dict[str, float]:
        columns = self._columns
        out: dict[str, float] = {}
        for key, value in given.items():
            column = None
            if columns is not None:
                column = columns.get(key)
                if column is None:
                    self.add("T133", f"unknown feature `{key}`: `{self.hfa.qualified}` has no "
                             "such column", line,
                             did_you_mean(key, columns) or "columns: " + ", ".join(columns))
                    continue
            if type(value) is float and (column is None or column.kind in _FREE_KINDS):
                out[key] = value  # the common case: finite (the decoder checked), any value
                continue
            if isinstance(value, bool):
                self.add("T135", f"feature `{key}` is the boolean {_show(value)}; a number "
                         "belongs here", line, f"write {int(value)} (booleans read 0 or 1)")
                continue
            if isinstance(value, str):
                hint = "feature values are numbers, not strings"
                if value.strip().lower() in ("true", "false"):
                    hint = f"write {1 if value.strip().lower() == 'true' else 0} " \
                           "(booleans read 0 or 1)"
                elif column is not None and value in column.values:
                    hint = f"write {column.values.index(value)} (categoricals read the " \
                           "index of the value)"
                self.add("T135", f"feature `{key}` is the string {_show(value)}; a number "
                         "belongs here", line, hint)
                continue
            if not _is_number(value):
                self.add("T135", f"feature `{key}` is {_show(value)}; a number belongs here",
                         line, "every column of the HFA has a finite number in every example")
                continue
            try:
                number = float(value)
            except OverflowError:
                number = math.inf
            if not math.isfinite(number):
                self.add("T123", f"feature `{key}` = {_short(str(value))} is not finite as a "
                         "64-bit float", line, "feature values must be finite numbers")
                continue
            if column is not None and not self._in_domain(line, column, number):
                continue
            out[key] = number
        if columns is not None:
            missing = [k for k in columns if k not in given]
            if missing:
                self.add("T134", "missing feature" + ("s " if len(missing) > 1 else " ")
                         + ", ".join(f"`{k}`" for k in missing), line,
                         "every example has a value for every column of the HFA")
        return out

    def _in_domain(self, line: int, column: m.Column, number: float) -> bool:
        if column.kind == "boolean" and number not in (0.0, 1.0):
            self.add("T136", f"boolean feature `{column.key}` = {number!r}; booleans read 0 "
                     "or 1", line)
            return False
        if column.kind == "categorical" and not (number.is_integer()
                                                 and 0 <= number < len(column.values)):
            choices = ", ".join(f"{i}={v}" for i, v in enumerate(column.values))
            self.add("T136", f"categorical feature `{column.key}` = {number!r} is not the "
                     "index of one of its values", line, f"values: {choices}")
            return False
        return True

    def _bindings(self, line: int, given: dict[str, Any]) -> None:
        if self.hfa is None:
            return
        params = {p.name: p for p in self.hfa.params}
        for name, value in given.items():
            param = params.get(name)
            if param is None:
                self.add("T137", f"binding of unknown parameter `{name}`", line,
                         did_you_mean(name, params) or (
                             "parameters: " + ", ".join(params) if params
                             else f"`{self.hfa.qualified}` has no parameters"))
                continue
            problem = self._binding_problem(param, value)
            if problem:
                self.add("T137", f"parameter `{name}` ({param.kind}) bound to {_show(value)}: "
                         f"{problem[0]}", line, problem[1])
        missing = [p for p in params if p not in given]
        if missing:
            self.add("T137", "unbound parameter" + ("s " if len(missing) > 1 else " ")
                     + ", ".join(f"`{p}`" for p in missing), line,
                     "bindings record how the HFA's parameters were bound while recording")

    def _targets(self) -> set[str]:
        """Names a target parameter may be bound to: the library's targets and, for a
        controller's HFA, the controller's, by plain or qualified name."""
        if self._target_names is None:
            lib = self.library
            names = set(lib.targets) | {t.name for t in lib.targets.values()}
            if self.hfa is not None and self.hfa.scope in lib.controllers:
                scoped = lib.controllers[self.hfa.scope].targets.values()
                names |= {t.name for t in scoped} | {t.qualified for t in scoped}
            self._target_names = names
        return self._target_names

    def _binding_problem(self, param: m.ParamDef, value: Any) -> tuple[str, str | None] | None:
        if param.kind == "target":
            if not isinstance(value, str):
                return "a target name belongs here", None
            targets = self._targets()
            if value not in targets:
                return "no such target", did_you_mean(value, targets) or \
                    "targets: " + ", ".join(sorted(targets))
            return None
        if param.kind == "bool":
            return None if isinstance(value, bool) else ("write true or false", None)
        if param.kind == "int" and not _is_int(value):
            return "an integer belongs here", None
        if param.kind == "float" and not _is_number(value):
            return "a number belongs here", None
        if param.low is not None and not param.low <= value <= param.high:
            return f"outside [{param.low:g}, {param.high:g}]", None
        return None

    # -- between examples --

    def _between(self, examples: list[Example]) -> set[int]:
        """Checks across lines; returns the lines of the examples they reject."""
        rejected: set[int] = set()
        ids: dict[int, int] = {}
        latest: dict[int, tuple[int, int]] = {}  # agent -> (largest tick, its line)
        seen: dict[tuple[int, int, str, str], int] = {}
        for e in examples:
            line = e.line or 0
            if e.id in ids:
                self.add("T142", f"id {e.id} is used twice", line,
                         "ids are unique within a trace",
                         [Related(self.path, Span(ids[e.id], 1, ids[e.id], 1), "first used here")])
                rejected.add(line)
            else:
                ids[e.id] = line
            if e.agent in latest and e.tick < latest[e.agent][0]:
                tick, where = latest[e.agent]
                self.add("T140", f"tick {e.tick} of agent {e.agent} comes after its tick {tick}",
                         line, "an agent's examples are written in tick order",
                         [Related(self.path, Span(where, 1, where, 1), f"tick {tick} here")])
                rejected.add(line)
            elif e.agent not in latest or e.tick > latest[e.agent][0]:
                latest[e.agent] = (e.tick, line)
            key = (e.agent, e.tick, e.kind.value, e.source)
            if key in seen:
                self.add("T141", f"duplicate {e.kind.value} example: agent {e.agent}, tick "
                         f"{e.tick}, from `{e.source}` again", line,
                         "a switch and its default share a tick; two examples of one kind from "
                         "one state on one tick do not",
                         [Related(self.path, Span(seen[key], 1, seen[key], 1), "first here")])
                rejected.add(line)
            else:
                seen[key] = line
        return rejected


def read_trace(path: str | Path, library: m.Library, *, hfa: str | None = None,
               drop_truncated_last_line: bool = False, allow_stale: bool = False,
               max_bytes: int = MAX_TRACE_BYTES,
               ) -> tuple[TraceHeader | None, list[Example], list[Diagnostic]]:
    """Read one trace against ``library``; never raises for a bad file.

    Returns the header (None when line 1 is missing or unusable), the examples of every line
    that passed its checks (with ``trace`` and ``line`` set), and every diagnostic, sorted by
    line. Any error diagnostic means the trace as a whole is not fit for training; the
    examples are returned anyway so that a report can still be made. ``hfa`` (optional, any
    name :meth:`Library.hfa` takes) requires the trace to record that HFA (T111).
    """
    reader = _Reader(str(path), library, hfa=hfa, drop_truncated=drop_truncated_last_line,
                     allow_stale=allow_stale, max_bytes=max_bytes)
    return reader.read()


# ---- analysis -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Contradiction:
    """Examples in one source state with feature vectors the tree cannot tell apart (equal
    after the float32 cast a tree applies) but different next states."""

    state: str
    features: dict[str, float]  # the shared vector, by column key
    examples: tuple[Example, ...]  # in input order

    @property
    def count(self) -> int:
        return len(self.examples)

    @property
    def ticks(self) -> list[int]:
        return sorted(e.tick for e in self.examples)

    @property
    def targets(self) -> dict[str, list[int]]:
        """Next state (in the order first seen) -> the sorted ticks of the examples going there."""
        out: dict[str, list[int]] = {}
        for e in self.examples:
            out.setdefault(e.target, []).append(e.tick)
        return {k: sorted(v) for k, v in out.items()}

    def to_json(self) -> dict[str, Any]:
        return {"state": self.state, "features": dict(self.features), "count": self.count,
                "ticks": self.ticks, "targets": self.targets,
                "examples": [{"id": e.id, "agent": e.agent, "tick": e.tick, "to": e.target,
                              "trace": e.trace, "line": e.line} for e in self.examples]}


@dataclass(frozen=True)
class NearContradiction:
    """Two examples of one source state with different next states whose features are close:
    no column further apart than ``distance``, a share of its declared range (booleans and
    categoricals equal). The tick before a switch and the switch itself are the boundary the
    demonstrator showed, not a contradiction, and are never listed."""

    state: str
    distance: float
    first: Example
    second: Example

    def to_json(self) -> dict[str, Any]:
        return {"state": self.state, "distance": self.distance,
                "examples": [{"id": e.id, "agent": e.agent, "tick": e.tick, "to": e.target,
                              "kind": e.kind.value, "features": dict(e.features),
                              "trace": e.trace, "line": e.line}
                             for e in (self.first, self.second)]}


@dataclass(frozen=True)
class Suggestion:
    """What to demonstrate next, for one state: ``kind`` is ``"never-leaves"`` (no example
    leaves it: its tree stays for ever), ``"never-entered"`` (no example switches into it),
    ``"unshown"`` (a hand-written rule goes to ``to`` and no example does), or
    ``"uncovered"`` (values of ``column`` no example of the state has: ``ranges`` of a
    continuous column, ``values`` of a boolean or categorical one)."""

    state: str
    kind: str
    text: str
    column: str | None = None
    ranges: tuple[tuple[float, float], ...] = ()
    values: tuple[str, ...] = ()
    to: str | None = None

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"state": self.state, "kind": self.kind, "text": self.text}
        if self.column is not None:
            out["column"] = self.column
        if self.ranges:
            out["ranges"] = [list(r) for r in self.ranges]
        if self.values:
            out["values"] = list(self.values)
        if self.to is not None:
            out["to"] = self.to
        return out


@dataclass(frozen=True)
class StateReport:
    state: str
    flag_state: bool
    counts: dict[str, int]  # by kind: "switch", "default", "correction" (all three present)
    targets: dict[str, int]  # next state -> number of examples, in HFA state order
    loo_accuracy: float | None  # leave-one-out accuracy; None when skipped
    loo_correct: int | None
    loo_skipped: str | None  # why there is no LOO accuracy
    contradictions: tuple[Contradiction, ...]
    constant_features: dict[str, float]  # column key -> its only value
    duplicated_features: tuple[tuple[str, str], ...]  # column pairs equal in every example
    few_examples: bool  # fewer than the minimum (flag states are never flagged)
    loo_missed: tuple[int, ...] | None = None  # ids the leave-one-out got wrong (None: skipped)
    near_contradictions: tuple[NearContradiction, ...] = ()  # closest first
    low_accuracy: bool = False  # leave-one-out accuracy under the minimum
    suggestions: tuple[Suggestion, ...] = ()

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def to_json(self) -> dict[str, Any]:
        return {"state": self.state, "flag_state": self.flag_state, "counts": dict(self.counts),
                "total": self.total, "targets": dict(self.targets),
                "loo_accuracy": self.loo_accuracy, "loo_correct": self.loo_correct,
                "loo_skipped": self.loo_skipped,
                "contradictions": [c.to_json() for c in self.contradictions],
                "constant_features": dict(self.constant_features),
                "duplicated_features": [list(p) for p in self.duplicated_features],
                "few_examples": self.few_examples,
                "loo_missed": list(self.loo_missed) if self.loo_missed is not None else None,
                "near_contradictions": [c.to_json() for c in self.near_contradictions],
                "low_accuracy": self.low_accuracy,
                "suggestions": [g.to_json() for g in self.suggestions]}


@dataclass(frozen=True)
class Report:
    """What the examples of one HFA teach, state by state (HFA declaration order)."""

    hfa: str
    examples: int  # examples analysed (those that passed the checks)
    rejected: int  # examples left out: other HFA, unknown states, bad features
    min_examples: int
    random_state: int
    states: tuple[StateReport, ...]
    diagnostics: tuple[Diagnostic, ...] = field(default=())  # errors for rejected, WT2xx
    near: float = 0.0  # near-contradictions: within this share of each column's range
    min_accuracy: float = 0.0  # leave-one-out accuracies under this are warned (WT206)

    def state(self, name: str) -> StateReport:
        for s in self.states:
            if s.state == name:
                return s
        raise KeyError(name)

    @property
    def contradictions(self) -> list[Contradiction]:
        return [c for s in self.states for c in s.contradictions]

    @property
    def near_contradictions(self) -> list[NearContradiction]:
        return [c for s in self.states for c in s.near_contradictions]

    @property
    def suggestions(self) -> list[Suggestion]:
        """What to demonstrate next, state by state."""
        return [g for s in self.states for g in s.suggestions]

    def to_json(self) -> dict[str, Any]:
        return {"hfa": self.hfa, "examples": self.examples, "rejected": self.rejected,
                "min_examples": self.min_examples, "random_state": self.random_state,
                "near": self.near, "min_accuracy": self.min_accuracy,
                "states": [s.to_json() for s in self.states],
                "suggestions": [g.to_json() for g in self.suggestions],
                "diagnostics": [d.to_json() for d in self.diagnostics]}


def check_examples(examples: Iterable[Example], hfa: m.HfaDef) -> tuple[list[Example],
                                                                        list[Diagnostic]]:
    """Examples built in memory (a live session, not a file) checked as the reader checks a
    line's meaning: the HFA, known source and target states, exactly the HFA's columns, finite
    numbers. Returns the good examples and an error for each bad one."""
    keys = [c.key for c in hfa.columns]
    good: list[Example] = []
    problems: list[Diagnostic] = []
    for e in examples:
        where = e.trace or "<examples>"
        span = Span(e.line, 1, e.line, 1) if e.line else Span(0, 0, 0, 0)
        found: list[tuple[str, str, str | None]] = []
        if e.hfa != hfa.qualified:
            found.append(("T131", f"example {e.id} is of hfa `{e.hfa}`, not `{hfa.qualified}`",
                          None))
        for role, state in (("source", e.source), ("target", e.target)):
            if state not in hfa.states:
                found.append(("T132", f"example {e.id}: unknown {role} state `{state}`",
                              did_you_mean(str(state), hfa.states)))
        unknown = [k for k in e.features if k not in keys]
        missing = [k for k in keys if k not in e.features]
        if unknown:
            found.append(("T133", f"example {e.id}: unknown features "
                          + ", ".join(f"`{k}`" for k in unknown), None))
        if missing:
            found.append(("T134", f"example {e.id}: missing features "
                          + ", ".join(f"`{k}`" for k in missing), None))
        for k, v in e.features.items():
            if not _is_number(v):
                found.append(("T135", f"example {e.id}: feature `{k}` is {v!r}, not a number",
                              None))
            elif not _finite(v):
                found.append(("T123", f"example {e.id}: feature `{k}` is {v!r}",
                              "scikit-learn would learn a missing-value route from it"))
        for code, message, hint in found:
            problems.append(Diagnostic(code, message, where, span, hint))
        if not found:
            good.append(e)
    return good, problems


LOO_LIMIT = 2000
"""States with more examples than this get no leave-one-out accuracy by default: it fits one
tree per example (about 7 s at 2,000 examples on this machine, growing with the square)."""


NEAR = 0.01
"""Near-contradictions: examples within this share of every column's declared range."""
MIN_ACCURACY = 0.8
"""Leave-one-out accuracies under this are warned (WT206)."""
LOO_WARNED_FROM = 10
"""States with fewer examples are not warned for their leave-one-out accuracy (with a
handful of examples each one left out is a boundary of its own; WT201 covers thin states)."""
NEAR_SHOWN = 5
"""Near-contradictions kept per state (the closest)."""
COVERAGE_BINS = 10
"""A continuous column's declared range is cut in this many bins to say which no example of
a state reaches."""


def analyse(examples: Iterable[Example], hfa: m.HfaDef, *, min_examples: int = 3,
            random_state: int = 0, loo_limit: int | None = LOO_LIMIT, near: float = NEAR,
            min_accuracy: float = MIN_ACCURACY) -> Report:
    """Per state of ``hfa``: examples by kind and next state, contradictions, leave-one-out
    accuracy of ``DecisionTreeClassifier(random_state=random_state)`` fitted on the state's
    examples, too few examples, constant and duplicated features; near-contradictions
    (examples with different next states within ``near`` of each column's declared range);
    and suggestions of what to demonstrate next (:class:`Suggestion`: states never left or
    never entered, transitions of hand-written rules no example shows, values of each column
    no example of the state covers). Examples that do not fit the HFA
    (:func:`check_examples`) are left out and reported as errors in ``diagnostics``; the
    findings are ``WT2xx`` warnings there, pointing at the trace line or the state in the .hfa
    (a leave-one-out accuracy under ``min_accuracy`` is WT206). States with more than
    ``loo_limit`` examples skip the leave-one-out (None: never skip).
    """
    from hitab_dsl.learning.ranges import column_ranges

    given = list(examples)
    good, diagnostics = check_examples(given, hfa)
    keys = [c.key for c in hfa.columns]
    ranges = list(column_ranges(hfa).values())
    by_state: dict[str, list[Example]] = {s: [] for s in hfa.states}
    for e in good:
        by_state[e.source].append(e)
    entered = {e.target for e in good if e.target != e.source}
    states = []
    for name, state in hfa.states.items():
        report = _state_report(name, state, by_state[name], keys, list(hfa.states),
                               min_examples, random_state, loo_limit)
        report = dataclasses.replace(
            report, near_contradictions=_near_contradictions(name, by_state[name], ranges, near,
                                                             report.loo_missed),
            low_accuracy=(report.loo_accuracy is not None and report.loo_accuracy < min_accuracy
                          and report.total >= LOO_WARNED_FROM),
            suggestions=_suggestions(name, state, hfa, by_state[name], ranges, entered))
        states.append(report)
        diagnostics.extend(_state_diagnostics(report, state, hfa, min_examples, min_accuracy))
    return Report(hfa=hfa.qualified, examples=len(good), rejected=len(given) - len(good),
                  min_examples=min_examples, random_state=random_state, states=tuple(states),
                  diagnostics=tuple(sorted(diagnostics, key=Diagnostic.sort_key)), near=near,
                  min_accuracy=min_accuracy)


def _near_contradictions(name: str, group: list[Example], ranges: list[Any], near: float,
                         missed: tuple[int, ...] | None) -> tuple[NearContradiction, ...]:
    """The closest pairs with different next states within ``near`` (not identical vectors:
    those are contradictions; not an agent's tick before a switch and the switch) that the
    other examples do not explain: one of the two is among those the leave-one-out got wrong
    (``missed``; None when it was skipped: every close pair). Close pairs on either side of a
    threshold shown many times are each predicted right by the rest, and are not listed."""
    if len(group) < 2 or not ranges or near <= 0 or missed == ():
        return ()
    doubtful = set(missed) if missed is not None else None
    # Distances as the tree sees the values (float32, and an angle's -pi and pi far apart: no
    # split can join them), as shares of the declared ranges.
    X = _matrix(group, [r.key for r in ranges]).astype(np.float32).astype(np.float64)
    scale = np.array([(r.width or 1.0) if not r.discrete else 1.0 for r in ranges])
    discrete = np.array([r.discrete for r in ranges])
    targets = np.array([e.target for e in group], dtype=object)
    found: list[tuple[float, int, int]] = []
    for i in range(len(group) - 1):
        d = np.abs(X[i + 1:] - X[i]) / scale
        d[:, discrete] = np.where(d[:, discrete] > 0, np.inf, 0.0)
        worst = d.max(axis=1)
        hits = np.flatnonzero((worst <= near) & (worst > 0) & (targets[i + 1:] != targets[i]))
        a = group[i]
        for j in hits:
            b = group[i + 1 + j]
            if a.agent == b.agent and a.trace == b.trace and abs(a.tick - b.tick) <= 1:
                continue  # the last tick kept and the switch: the boundary itself
            if doubtful is not None and a.id not in doubtful and b.id not in doubtful:
                continue
            found.append((float(worst[j]), i, i + 1 + int(j)))
    found.sort()
    return tuple(NearContradiction(name, d, group[i], group[j]) for d, i, j in found[:NEAR_SHOWN])


def _suggestions(name: str, state: m.StateDef, hfa: m.HfaDef, group: list[Example],
                 ranges: list[Any], entered: set[str]) -> tuple[Suggestion, ...]:
    out: list[Suggestion] = []
    if name != hfa.start and name not in entered:
        what = (f"raising `{', '.join(state.raises)}`" if state.is_flag_state and state.raises
                else "it")
        out.append(Suggestion(name, "never-entered", f"`{name}` is never entered: show a switch "
                              f"into {what} from the state it should follow"))
    if state.is_flag_state or (not group and name in hfa.rules):
        return tuple(out)
    if group and all(e.target == name for e in group) and len(hfa.states) > 1:
        out.append(Suggestion(name, "never-leaves", f"no example leaves `{name}`: its tree "
                              "stays there for ever; show a switch away from it"))
    elif not group and (name == hfa.start or name in entered) and len(hfa.states) > 1:
        out.append(Suggestion(name, "never-leaves", f"`{name}` has no examples and no rules: "
                              "once entered it stays; show what to do there"))
    shown = {e.target for e in group}
    for rule in hfa.rules.get(name, []) + list(hfa.any_rules):
        if rule.target != name and rule.target not in shown and group:
            out.append(Suggestion(name, "unshown", f"the hand-written rules go from `{name}` "
                                  f"to `{rule.target}`; no example does", to=rule.target))
            shown.add(rule.target)
    if not group:
        return tuple(out)
    for j, r in enumerate(ranges):
        values = np.array([float(e.features[r.key]) for e in group])
        if r.discrete:
            count = 2 if r.kind == "boolean" else len(r.values)
            seen = {int(round(v)) for v in values}
            missing = [i for i in range(count) if i not in seen]
            if missing and len(seen) < count:
                names = [("false", "true")[i] if r.kind == "boolean" else r.values[i]
                         for i in missing]
                out.append(Suggestion(name, "uncovered", f"`{r.key}` is never "
                                      + " or ".join(names) + f" in `{name}`", column=r.key,
                                      values=tuple(names)))
            continue
        if not r.bounded or not r.width:
            continue
        edges = np.linspace(float(r.low), float(r.high), COVERAGE_BINS + 1)
        bins = np.clip(np.searchsorted(edges, values, side="right") - 1, 0, COVERAGE_BINS - 1)
        empty = [b for b in range(COVERAGE_BINS) if b not in set(bins.tolist())]
        if not empty:
            continue
        spans: list[tuple[float, float]] = []
        for b in empty:
            lo, hi = float(edges[b]), float(edges[b + 1])
            if spans and spans[-1][1] == lo:
                spans[-1] = (spans[-1][0], hi)
            else:
                spans.append((lo, hi))
        shown_spans = ", ".join(f"[{_g(lo)}, {_g(hi)}]" for lo, hi in spans)
        out.append(Suggestion(name, "uncovered", f"no example of `{name}` has `{r.key}` in "
                              + shown_spans, column=r.key, ranges=tuple(spans)))
    return tuple(out)


def suggestion_lines(report: Report) -> list[str]:
    """The report's suggestions as text: states never left, never entered and transitions never
    shown first, then per state the values no example covers, on one line."""
    lines = [f"{g.state}: {g.text}" for g in report.suggestions if g.kind != "uncovered"]
    for s in report.states:
        parts = []
        for g in s.suggestions:
            if g.kind != "uncovered":
                continue
            if g.ranges:
                parts.append(f"{g.column} in " + " or ".join(
                    f"[{lo:.3g}, {hi:.3g}]" for lo, hi in g.ranges))
            else:
                parts.append(f"{g.column} " + " or ".join(g.values))
        if parts:
            lines.append(f"{s.state}: never shown with " + "; ".join(parts))
    return lines


def _g(value: float) -> str:
    return f"{value:.3g}"


def _matrix(group: list[Example], keys: list[str]) -> np.ndarray:
    return np.array([[float(e.features[k]) for k in keys] for e in group],
                    dtype=np.float64).reshape(len(group), len(keys))


def _state_report(name: str, state: m.StateDef, group: list[Example], keys: list[str],
                  order: list[str], min_examples: int, random_state: int,
                  loo_limit: int | None) -> StateReport:
    counts = {k.value: 0 for k in ExampleKind}
    for e in group:
        counts[e.kind.value] += 1
    tally: dict[str, int] = {}
    for e in group:
        tally[e.target] = tally.get(e.target, 0) + 1
    targets = {s: tally[s] for s in order if s in tally}
    X = _matrix(group, keys)
    X32 = X.astype(np.float32)
    # Contradictions: vectors equal as the tree sees them (float32), different next states.
    buckets: dict[bytes, list[int]] = {}
    for i in range(len(group)):
        buckets.setdefault(X32[i].tobytes(), []).append(i)
    contradictions = []
    for rows in buckets.values():
        if len({group[i].target for i in rows}) > 1:
            first = group[rows[0]]
            contradictions.append(Contradiction(
                state=name, features={k: float(first.features[k]) for k in keys},
                examples=tuple(group[i] for i in rows)))
    constant: dict[str, float] = {}
    duplicated: list[tuple[str, str]] = []
    if len(group) >= 2:
        for j, key in enumerate(keys):
            if np.all(X32[:, j] == X32[0, j]):
                constant[key] = float(X[0, j])
        varying = [j for j, key in enumerate(keys) if key not in constant]
        for a_index, a in enumerate(varying):
            for b in varying[a_index + 1:]:
                if np.array_equal(X32[:, a], X32[:, b]):
                    duplicated.append((keys[a], keys[b]))
    accuracy: float | None = None
    correct: int | None = None
    skipped: str | None = None
    missed: tuple[int, ...] | None = None  # ids of the examples the leave-one-out got wrong
    if not group:
        skipped = "no examples"
    elif len(group) == 1:
        skipped = "one example: nothing to leave out"
    elif len(targets) == 1:
        skipped = f"one label: every example goes to `{next(iter(targets))}` (a one-leaf tree)"
    elif not keys:
        skipped = "the HFA observes no features"
    elif loo_limit is not None and len(group) > loo_limit:
        skipped = (f"{len(group)} examples, more than the limit of {loo_limit} "
                   "(leave-one-out fits one tree per example)")
    else:
        right = _leave_one_out(X, [e.target for e in group], random_state)
        correct = int(right.sum())
        accuracy = correct / len(group)
        missed = tuple(e.id for e, ok in zip(group, right) if not ok)
    return StateReport(state=name, flag_state=state.is_flag_state, counts=counts,
                       targets=targets, loo_accuracy=accuracy, loo_correct=correct,
                       loo_skipped=skipped, contradictions=tuple(contradictions),
                       constant_features=constant, duplicated_features=tuple(duplicated),
                       few_examples=len(group) < min_examples and not state.is_flag_state,
                       loo_missed=missed)


def _leave_one_out(X: np.ndarray, y: list[str], random_state: int) -> np.ndarray:
    """For each example, whether a tree fitted on all the others predicts it right."""
    from sklearn.tree import DecisionTreeClassifier  # lazy: scikit-learn takes ~1 s to import

    labels = np.array(y, dtype=object)
    right = np.zeros(len(labels), dtype=bool)
    for i in range(len(labels)):
        keep = np.arange(len(labels)) != i
        tree = DecisionTreeClassifier(random_state=random_state).fit(X[keep], labels[keep])
        right[i] = tree.predict(X[i:i + 1])[0] == labels[i]
    return right


def _state_diagnostics(report: StateReport, state: m.StateDef, hfa: m.HfaDef,
                       min_examples: int, min_accuracy: float = MIN_ACCURACY) -> list[Diagnostic]:
    out = []
    name, where = report.state, hfa.path or "<hfa>"
    if report.few_examples:
        if report.total == 0:
            message = (f"state `{name}` of `{hfa.qualified}` has no examples: without a rule "
                       "it stays in itself")
        else:
            message = (f"state `{name}` of `{hfa.qualified}` has {report.total} example"
                       f"{'s' if report.total != 1 else ''}, fewer than {min_examples}")
        out.append(Diagnostic("WT201", message, where, state.span,
                              f"demonstrate more transitions out of `{name}`"))
    for c in report.contradictions:
        first = c.examples[0]
        shown = ", ".join(f"{k}={v!r}" for k, v in c.features.items())
        goes = "; ".join(f"`{t}` (tick{'s' if len(ts) > 1 else ''} "
                         f"{', '.join(map(str, ts))})" for t, ts in c.targets.items())
        related = tuple(Related(e.trace or "<examples>", Span(e.line or 0, 1, e.line or 0, 1),
                                f"tick {e.tick}, agent {e.agent}: to `{e.target}`")
                        for e in c.examples[1:])
        out.append(Diagnostic(
            "WT202", f"{c.count} examples in state `{name}` have identical features ({shown}) "
            f"but go to {goes}", first.trace or where,
            Span(first.line, 1, first.line, 1) if first.line else state.span,
            "the tree will learn a mixed leaf here; drop the wrong example or observe a feature "
            "that tells them apart", related))
    for key, value in report.constant_features.items():
        out.append(Diagnostic(
            "WT203", f"feature `{key}` is constant ({value!r}) over the {report.total} examples "
            f"of state `{name}`: no split can use it", where, state.span,
            "record examples where it varies; with constant or duplicated features, which "
            "split wins a tie depends on random_state (stored with the tree)"))
    for a, b in report.duplicated_features:
        out.append(Diagnostic(
            "WT204", f"features `{a}` and `{b}` are equal in every example of state `{name}`",
            where, state.span,
            "which of them the tree tests depends on random_state (stored with the tree)"))
    if report.near_contradictions:
        c = report.near_contradictions[0]
        a, b = c.first, c.second
        pairs = "; ".join(f"ticks {x.first.tick} (to `{x.first.target}`) and {x.second.tick} "
                          f"(to `{x.second.target}`)" for x in report.near_contradictions)
        out.append(Diagnostic(
            "WT205", f"state `{name}`: examples with different next states lie within "
            f"{c.distance:.2%} of each feature's range of each other: {pairs}",
            a.trace or where, Span(a.line, 1, a.line, 1) if a.line else state.span,
            "the tree draws a boundary between each pair; if the demonstration was meant to be "
            "the same there, drop the wrong one (unlearn it by tick)",
            (Related(b.trace or "<examples>", Span(b.line or 0, 1, b.line or 0, 1),
                     f"tick {b.tick}, agent {b.agent}: to `{b.target}`"),)))
    if report.low_accuracy:
        out.append(Diagnostic(
            "WT206", f"state `{name}`: a tree fitted on its other examples predicts only "
            f"{report.loo_correct} of {report.total} ({report.loo_accuracy:.0%}) left out, "
            f"under {min_accuracy:.0%}", where, state.span,
            "the examples disagree or are too few for what the state must tell apart; see its "
            "near-contradictions and what to demonstrate next (hitab traces check)"))
    return out


__all__ = [
    "CODES", "Contradiction", "LOO_LIMIT", "MAX_TRACE_BYTES", "MIN_ACCURACY", "NEAR",
    "NearContradiction", "Report", "StateReport", "Suggestion", "TRACE_FORMAT", "suggestion_lines",
    "TRACE_VERSION", "TraceHeader", "TraceWriter", "analyse", "check_examples",
    "example_to_json", "hfa_signature", "library_hash", "make_header", "read_trace", "schema",
    "write_trace",
]
