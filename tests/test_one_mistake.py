"""One mistake, one error (issue 24, section 2): a token deleted from a shipped library gives
its syntax error in the file it is in, and nothing made up elsewhere — the files that import
a file that did not parse are not checked against its unknown names. A deterministic sample
of deletions of the tokens that close or separate statements (`;`, `}`, `{`, `)`, `->`) over
every file of the shipped libraries."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from hitab_dsl.model import load_library

ROOT = Path(__file__).resolve().parents[1]
LIBRARIES = [ROOT / "library" / "forage", ROOT / "library" / "patrol"]
TOKEN = re.compile(r";|\}|\{|\)|->")
PER_FILE = 4  # deletions per file, spread over it


def _cases() -> list[tuple[Path, Path, int]]:
    cases = []
    for folder in LIBRARIES:
        for path in sorted(folder.glob("*.hfa")):
            text = path.read_text(encoding="utf-8")
            spots = [m.start() for m in TOKEN.finditer(text)
                     if not text[text.rfind("\n", 0, m.start()) + 1:m.start()].lstrip()
                     .startswith("//")]
            step = max(1, len(spots) // PER_FILE)
            cases += [(folder, path, at) for at in spots[::step][:PER_FILE]]
    return cases


CASES = _cases()


@pytest.mark.parametrize("folder, path, at", CASES,
                         ids=[f"{p.parent.name}/{p.name}@{a}" for _, p, a in CASES])
def test_a_deleted_token_gives_its_error_and_no_made_up_ones(folder, path, at) -> None:
    text = path.read_text(encoding="utf-8")
    token = TOKEN.match(text, at).group(0)
    broken = text[:at] + text[at + len(token):]
    library = load_library(folder, unsaved={path: broken})
    errors = library.errors
    assert errors, f"deleting `{token}` went unnoticed"
    assert len(errors) <= 3, [f"{e.location()}: {e.message}" for e in errors]
    assert all(Path(e.path).name == path.name for e in errors), \
        [f"{e.location()}: {e.message}" for e in errors]
    # The first error is the syntax error, at the deletion or after it (where the parser
    # finds out), never before it.
    line = text.count("\n", 0, at) + 1
    first = errors[0]
    assert first.code.startswith("E1") and first.span.line >= line - 1, \
        (line, f"{first.location()}: {first.message}")
