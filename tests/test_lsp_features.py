"""The language server's pieces in-process, on arbitrary text (hypothesis): position conversions
round-trip, and completion, the index and formatting never raise, whatever is typed."""

from __future__ import annotations

from pathlib import Path

from hypothesis import given, settings
from hypothesis import strategies as st

from hitab_dsl.language.parser import parse_text
from hitab_dsl.lsp import features
from hitab_dsl.lsp.index import LibraryIndex, index_file

ROOT = Path(__file__).resolve().parents[1]
FORAGER = (ROOT / "library" / "forage" / "forager.hfa").read_text(encoding="utf-8")

#: Pieces of .hfa text, and a few characters that are not (emoji, NUL, a lone CR).
PIECES = st.sampled_from([
    "hfa ", "H", "(X: target)", " {", "}", "state ", "S", ": ", "start ", "Forward", ";", "\n",
    "from ", "->", " <= 0.5", "features ", "d = DistanceTo(X)", "raised(", "done", ")",
    "controller C over A", "layout L", "level 0: ", "runs ", "import \"", "//", "/*", "*/",
    "😀", "é", "\x00", "\r", " ", "not ", "any ", "learned", "provenance", "if ", "else ",
])
TEXTS = st.lists(PIECES, max_size=40).map("".join)


@given(st.text(max_size=30))
def test_positions_round_trip(line: str) -> None:
    for column in range(1, len(line) + 2):
        for units in (features.utf16_units, lambda s: len(s.encode("utf-8")), len):
            assert features.to_column(line, features.to_character(line, column, units),
                                      units) == column


@settings(max_examples=150, deadline=None)
@given(TEXTS, st.integers(0, 60), st.integers(0, 80))
def test_completion_never_raises(text: str, line: int, column: int) -> None:
    lines = text.split("\n")
    line = min(line, len(lines) - 1) + 1
    features.completions(text, line, column + 1, None, None)


def test_completion_with_an_index_on_every_line_of_a_shipped_file() -> None:
    result = parse_text(FORAGER)
    assert result.ast is not None
    path = ROOT / "library" / "forage" / "forager.hfa"
    index = LibraryIndex({path: index_file(path, result.ast, result.text)})
    offered = 0
    for number, row in enumerate(FORAGER.split("\n"), start=1):
        for column in range(1, len(row) + 2, 7):
            offered += len(features.completions(FORAGER, number, column, index, path.parent))
    assert offered > 1000


@settings(max_examples=100, deadline=None)
@given(TEXTS)
def test_index_formatting_and_outline_never_raise(text: str) -> None:
    result = parse_text(text)
    if result.ast is not None:
        file_index = index_file(Path("/x/t.hfa"), result.ast, result.text)
        features.document_symbols(file_index, result.text.split("\n"))
        LibraryIndex({file_index.path: file_index})
    edits = features.formatting(text)
    assert edits == [] or (result.ok and len(edits) == 1)
