"""One mistake, one error (issue 24, section 2): a token deleted from a shipped library gives
its syntax error in the file it is in, and nothing made up elsewhere — the files that import
a file that did not parse are not checked against its unknown names. A deterministic sample
of deletions of the tokens that close or separate statements (`;`, `}`, `{`, `)`, `->`) over
every file of the shipped libraries; then single-token deletions, insertions and
substitutions of any token, spread over every file (``HITAB_MUTATIONS=all`` takes every token
of every file: a few thousand loads, minutes)."""

from __future__ import annotations

import os
import random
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


# ---- any token: deleted, inserted before, substituted -------------------------------------------

ANY_TOKEN = re.compile(r"//[^\n]*|\"[^\"\n]*\"|[A-Za-z_][A-Za-z_0-9]*|\d+(?:\.\d+)?|->|<=|>=|==|!="
                       r"|[;{}():,<>=+\-*/.\[\]]")
SWAPS = {";": ",", "{": "(", "}": ")", "(": "{", ")": "}", "->": "-", ",": ";", ":": ";",
         "<=": "=<", "==": "="}
INSERTS = (";", "}", "{", "->", "Foo", "state")
MUTATIONS_PER_FILE = 3  # of each kind, in the suite


def _mutations(every: bool = os.environ.get("HITAB_MUTATIONS") == "all",
               ) -> list[tuple[Path, Path, str, int, int, str]]:
    """(folder, file, kind, start, end, new text) per case: ``text[start:end]`` becomes
    ``new``. Deterministic (a seeded draw over each file's tokens, or every token)."""
    cases = []
    for folder in LIBRARIES:
        for path in sorted(folder.glob("*.hfa")):
            text = path.read_text(encoding="utf-8")
            tokens = [m for m in ANY_TOKEN.finditer(text) if not m.group(0).startswith("//")]
            draw = random.Random(f"{folder.name}/{path.name}")
            for kind in ("delete", "insert", "substitute"):
                chosen = tokens if every else draw.sample(tokens, min(MUTATIONS_PER_FILE,
                                                                      len(tokens)))
                for m in chosen:
                    token = m.group(0)
                    if kind == "delete":
                        cases.append((folder, path, kind, m.start(), m.end(), ""))
                    elif kind == "insert":
                        new = INSERTS[m.start() % len(INSERTS)]
                        cases.append((folder, path, kind, m.start(), m.start(), f" {new} "))
                    else:
                        new = SWAPS.get(token) or (token[:-1] + ("x" if token[-1] != "x"
                                                               else "y")
                                                   if token[0].isalpha() else None)
                        if new is not None:
                            cases.append((folder, path, kind, m.start(), m.end(), new))
    return cases


MUTATIONS = _mutations()
#: The cases the sweep over every token (17,542 of them) failed on 2026-12-25, always run:
#: a declaration's name a reserved word (E105: the file did not parse, its importers are not
#: checked), a controller over a kind renamed (what its subordinates offer is unknown, not
#: missing), a feature renamed (the aliases of its columns are unknown where they are read),
#: an HFA renamed (its layouts' levels: one error, in N places).
SWEPT = {"forage/controllers.hfa@691-substitute", "forage/controllers.hfa@2054-substitute",
         "forage/controllers.hfa@5709-substitute", "forage/controllers.hfa@5720-substitute",
         "forage/controllers.hfa@6766-substitute", "forage/forager.hfa@259-substitute",
         "forage/world.hfa@820-delete", "forage/world.hfa@878-delete",
         "forage/world.hfa@938-delete", "forage/world.hfa@1257-substitute",
         "forage/world.hfa@1468-substitute", "patrol/controller.hfa@298-substitute",
         "patrol/robot.hfa@382-substitute", "patrol/world.hfa@1756-substitute",
         "patrol/world.hfa@1877-substitute"}


def _case_id(case) -> str:
    _, path, kind, start, _, _ = case
    return f"{path.parent.name}/{path.name}@{start}-{kind}"


if os.environ.get("HITAB_MUTATIONS") != "all":
    MUTATIONS += [case for case in _mutations(every=True) if _case_id(case) in SWEPT]


@pytest.mark.parametrize("folder, path, kind, start, end, new", MUTATIONS,
                         ids=[_case_id(case) for case in MUTATIONS])
def test_one_token_changed_gives_its_error_and_at_most_three(folder, path, kind, start, end,
                                                             new) -> None:
    """At most 3 errors; each in the changed file, or (a declaration renamed: its uses
    elsewhere are unknown) hinting at the new name; the changed file's first error at the
    change or after it unless it hints at the new name (a use before the declaration). No
    error at all is right when the change leaves a valid library (an unused name renamed, a
    number's sign dropped), so it is allowed."""
    text = path.read_text(encoding="utf-8")
    broken = text[:start] + new + text[end:]
    errors = load_library(folder, unsaved={path: broken}).errors
    shown = [f"{e.location()}: {e.code} {e.message} (hint: {e.hint})" for e in errors]
    assert len(errors) <= 3, shown
    renamed = new.strip()

    def points_at_change(e) -> bool:
        return bool(renamed) and renamed[0].isalpha() and f"`{renamed}`" in (e.hint or "")

    assert all(Path(e.path).name == path.name or points_at_change(e) for e in errors), shown
    # At the change or after it, or at the head of the declaration it is in (an HFA with
    # its `start` deleted has no start state: said at its name).
    head = text.count("\n", 0, _declaration_start(text, start)) + 1
    here = [e for e in errors if Path(e.path).name == path.name]
    if here and not points_at_change(here[0]):
        assert here[0].span.line >= head, (head, shown)


def _declaration_start(text: str, at: int) -> int:
    """Where the top-level declaration holding offset ``at`` begins: the last line before it
    that starts at column 0 with a word (``hfa``, ``controller``, ``layout``, ...)."""
    for m in reversed(list(re.finditer(r"(?m)^[A-Za-z]", text[:at]))):
        return m.start()
    return 0
