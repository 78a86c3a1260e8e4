"""One error family for every stage: a diagnostic has a stable code, a place, a message and a hint.

Codes are grouped by stage (documented in docs/language.md, "Diagnostics"):

- ``E1xx`` text and grammar, ``E2xx`` semantics, ``E3xx`` hierarchy layouts, ``E4xx`` library files;
- ``W2xx``/``W3xx``/``W4xx`` warnings of the same groups: accepted, but reported.
"""

from __future__ import annotations

import difflib
import enum
from dataclasses import dataclass, field
from typing import Iterable, NamedTuple, Sequence


class Span(NamedTuple):
    """A place in a source file: 1-based line and column of the first and last character.

    A named tuple rather than a dataclass: a parse makes one per node, and tuples of ints are
    cheap to build and are not tracked by the garbage collector."""

    line: int
    column: int
    end_line: int
    end_column: int


NOWHERE = Span(0, 0, 0, 0)


class Severity(enum.Enum):
    ERROR = "error"
    WARNING = "warning"


@dataclass(frozen=True)
class Related:
    """A second place that explains a diagnostic (the other duplicate, the opening brace...)."""

    path: str
    span: Span
    message: str


@dataclass(frozen=True)
class Diagnostic:
    code: str
    message: str
    path: str
    span: Span = NOWHERE
    hint: str | None = None
    related: tuple[Related, ...] = ()

    @property
    def severity(self) -> Severity:
        return Severity.WARNING if self.code.startswith("W") else Severity.ERROR

    @property
    def is_error(self) -> bool:
        return self.severity is Severity.ERROR

    def sort_key(self) -> tuple[str, int, int, str]:
        return (self.path, self.span.line, self.span.column, self.code)

    def location(self) -> str:
        if self.span.line == 0:
            return self.path
        return f"{self.path}:{self.span.line}:{self.span.column}"

    def to_json(self) -> dict[str, object]:
        return {
            "code": self.code,
            "severity": self.severity.value,
            "message": self.message,
            "path": self.path,
            "line": self.span.line,
            "column": self.span.column,
            "end_line": self.span.end_line,
            "end_column": self.span.end_column,
            "hint": self.hint,
            "related": [
                {"path": r.path, "line": r.span.line, "column": r.span.column, "message": r.message}
                for r in self.related
            ],
        }


@dataclass
class DiagnosticSink:
    """Collects diagnostics of one pass; checks keep going after an error (build, then check)."""

    items: list[Diagnostic] = field(default_factory=list)

    def add(self, diagnostic: Diagnostic) -> None:
        self.items.append(diagnostic)

    def error(self, code: str, message: str, path: str, span: Span = NOWHERE, *,
              hint: str | None = None, related: Sequence[Related] = ()) -> None:
        self.items.append(Diagnostic(code, message, path, span, hint, tuple(related)))

    warning = error  # the code's first letter says which it is

    def extend(self, diagnostics: Iterable[Diagnostic]) -> None:
        self.items.extend(diagnostics)

    @property
    def has_errors(self) -> bool:
        return any(d.is_error for d in self.items)

    def sorted(self) -> list[Diagnostic]:
        return sorted(set(self.items), key=Diagnostic.sort_key)


class HitabError(Exception):
    """Raised by API calls that cannot go on; carries the diagnostics that explain why."""

    def __init__(self, diagnostics: Sequence[Diagnostic]):
        self.diagnostics = tuple(diagnostics)
        first = self.diagnostics[0] if self.diagnostics else None
        text = f"{first.location()}: {first.message}" if first else "unknown error"
        more = len(self.diagnostics) - 1
        super().__init__(text + (f" (and {more} more)" if more > 0 else ""))


def close_matches(word: str, candidates: Iterable[str], limit: int = 3) -> list[str]:
    """Names near ``word``: case-insensitive difflib matches, best first."""
    pool = sorted(set(candidates))
    lowered = {c.lower(): c for c in pool}
    found = difflib.get_close_matches(word.lower(), list(lowered), n=limit, cutoff=0.6)
    return [lowered[f] for f in found]


def did_you_mean(word: str, candidates: Iterable[str]) -> str | None:
    matches = close_matches(word, candidates)
    if not matches:
        return None
    if len(matches) == 1:
        return f"did you mean `{matches[0]}`?"
    return "did you mean " + ", ".join(f"`{m}`" for m in matches[:-1]) + f" or `{matches[-1]}`?"


_CONTROL_PICTURES = {c: 0x2400 + c for c in range(32) if c != 9} | {127: 0x2421}
"""Control characters in a shown source line become their Unicode pictures (one column each)."""

SHOWN_LINE = 100
"""Longer source lines are shown as a window of this many characters around the caret."""


def shorten(text: str, limit: int = 40) -> str:
    """``text`` for a message: at most ``limit`` characters, the length said when cut."""
    if len(text) <= limit:
        return text
    return f"{text[:limit - 12]}... ({len(text):,} characters)"


def format_text(diagnostic: Diagnostic, source_lines: Sequence[str] | None = None) -> str:
    """gcc-style text: ``file:line:col: error[E123]: message``, the source line, a caret, a hint."""
    out = [f"{diagnostic.location()}: {diagnostic.severity.value}[{diagnostic.code}]: "
           f"{diagnostic.message}"]
    span = diagnostic.span
    if source_lines is not None and 0 < span.line <= len(source_lines):
        line = source_lines[span.line - 1].rstrip("\n")
        width = 1
        if span.end_line == span.line and span.end_column > span.column:
            width = span.end_column - span.column
        line = line.translate(_CONTROL_PICTURES)  # a CR or NUL shown, not obeyed
        column = span.column
        if len(line) > SHOWN_LINE:  # a window around the place, not thousands of characters
            start = max(0, min(column - 1 - SHOWN_LINE // 3, len(line) - SHOWN_LINE))
            line = ("..." if start else "") + line[start:start + SHOWN_LINE] + (
                "..." if start + SHOWN_LINE < len(line) else "")
            column = column - start + (3 if start else 0)
            width = max(1, min(width, SHOWN_LINE - (column - 1) + 3))
        out.append(f"  {span.line:>4} | {line}")
        out.append("       | " + " " * (column - 1) + "^" + "~" * (width - 1))
    for related in diagnostic.related:
        where = related.path if related.span.line == 0 else (
            f"{related.path}:{related.span.line}:{related.span.column}")
        out.append(f"  note: {where}: {related.message}")
    if diagnostic.hint:
        out.append(f"  hint: {diagnostic.hint}")
    return "\n".join(out)

