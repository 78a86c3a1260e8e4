"""Every example in the docs runs: `hfa` blocks validate cleanly, `hfa-error CODE` blocks give CODE."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from hitab_dsl.language.parser import build_parser
from hitab_dsl.language.transformer import RESERVED_WORDS
from hitab_dsl.model import load_library

ROOT = Path(__file__).resolve().parents[1]
DOCS = sorted((ROOT / "docs").glob("*.md")) + [ROOT / "README.md", ROOT / "library" / "README.md"]
BLOCK = re.compile(r"^```(hfa(?:-error [EW]\d{3})?)\n(.*?)^```", re.M | re.S)


def _examples() -> list[tuple[str, str, str]]:
    found = []
    for doc in DOCS:
        if not doc.exists():
            continue
        text = doc.read_text(encoding="utf-8")
        for index, match in enumerate(BLOCK.finditer(text)):
            line = text.count("\n", 0, match.start()) + 1
            found.append((f"{doc.relative_to(ROOT)}:{line}", match.group(1), match.group(2)))
    return found


EXAMPLES = _examples()


def test_docs_have_examples() -> None:
    assert len([e for e in EXAMPLES if e[0].startswith("docs/language.md")]) >= 8


@pytest.mark.parametrize("where,kind,text", EXAMPLES, ids=[e[0] for e in EXAMPLES])
def test_example(where: str, kind: str, text: str, tmp_path: Path) -> None:
    path = tmp_path / "example.hfa"
    path.write_text(text, encoding="utf-8")
    library = load_library(path)
    if kind == "hfa":
        assert library.errors == [], f"{where}: " + "; ".join(
            f"{d.code} {d.span.line}:{d.span.column} {d.message}" for d in library.errors)
    else:
        code = kind.split()[1]
        assert code in {d.code for d in library.diagnostics}, f"{where}: expected {code}"


def test_reserved_words_documented_and_complete() -> None:
    text = (ROOT / "docs" / "language.md").read_text(encoding="utf-8")
    listed = re.search(r"Reserved words cannot be used as names \(`E105`\): `([^`]*)`", text)
    assert listed is not None
    assert set(listed.group(1).split()) == set(RESERVED_WORDS)
    keywords = set()
    for terminal in build_parser().terminals:
        if terminal.pattern.type == "str" and terminal.pattern.value.isalpha():
            keywords.add(terminal.pattern.value)
        elif terminal.name == "COUNT_KIND":
            keywords |= {"agents", "controllers"}
    assert keywords <= set(RESERVED_WORDS), keywords - set(RESERVED_WORDS)


def test_docs_point_only_to_what_a_clone_has() -> None:
    """No path on another machine, no file that is not in the repository; relative links
    resolve; the LICENSE matches pyproject's licence; the README says how to cite the paper."""
    import tomllib

    for doc in DOCS + [ROOT / "benchmarks" / "README.md"]:
        text = doc.read_text(encoding="utf-8")
        assert "/work/" not in text and "DESIGN.md" not in text, doc
        for target in re.findall(r"\]\(([^)#:]+)(?:#[^)]*)?\)", text):
            assert (doc.parent / target).exists(), f"{doc.relative_to(ROOT)} links to {target}"
    licence = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["license"]["text"]
    assert (ROOT / "LICENSE").read_text().startswith(f"{licence} License")
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "## Citing" in readme and "Learning from Demonstration with Swarm Hierarchies" in readme
