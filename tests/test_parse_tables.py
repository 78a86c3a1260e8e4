"""The parser's start-up path: generated LALR tables and the lexer, checked against lark's own.

hitab_dsl/language/parse_tables.py is data made by tools/make_parser_tables.py from
grammars/hfa.lark; it must be up to date, and literals only (no pickle, no code). The lexer of
hitab_dsl/language/parser.py must give exactly what lark's contextual lexer gives: the same
syntax trees and the same diagnostics, on every library file and on broken variants of them.
"""

from __future__ import annotations

import ast as python_ast
import random
import subprocess
import sys
from pathlib import Path

import pytest

from hitab_dsl.language import parse_tables
from hitab_dsl.language import parser as P

ROOT = Path(__file__).resolve().parents[1]
FILES = sorted((ROOT / "library").rglob("*.hfa")) + sorted((ROOT / "tests").rglob("*.hfa"))


def test_the_tables_are_up_to_date_with_the_grammar() -> None:
    result = subprocess.run([sys.executable, str(ROOT / "tools" / "make_parser_tables.py"),
                             "--check"], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr + result.stdout
    assert parse_tables.GRAMMAR_SHA256 == P.grammar_sha256()
    assert P._current_tables() is parse_tables, "the tables are not used"


def test_the_tables_are_data_only() -> None:
    source = (ROOT / "hitab_dsl" / "language" / "parse_tables.py").read_text(encoding="utf-8")
    tree = python_ast.parse(source)
    for node in tree.body:
        assert isinstance(node, (python_ast.Assign, python_ast.Expr)), python_ast.dump(node)[:80]
        if isinstance(node, python_ast.Assign):
            python_ast.literal_eval(node.value)  # literals only: raises on any call or name
    for word in ("pickle", "marshal", "base64", "zlib"):
        assert word not in source.replace("tools/make_parser_tables.py", ""), word


def _both(text: str) -> tuple[P.ParseResult, P.ParseResult]:
    fast = P.parse_text(text, "t.hfa")
    parser, _ = P._building_parser()
    P._lexer_for.cache_clear()
    original = P._Lexer.build
    P._Lexer.build = classmethod(lambda cls, parser: None)  # type: ignore[method-assign]
    try:
        plain = P.parse_text(text, "t.hfa")
    finally:
        P._Lexer.build = original  # type: ignore[method-assign]
        P._lexer_for.cache_clear()
    assert P._lexer_for(parser) is not None
    return fast, plain


# A keyword glued to more name characters (``hfaGoto``). lark's contextual lexer, where no
# name is allowed, splits it (``hfa`` + ``Goto``, silently accepting the typo); hitab reads
# the longest word, as the grammar's terminals do elsewhere, and reports E111 "unknown
# keyword `hfaGoto`". Only there may the two differ.
_KEYWORDS = sorted(P.RESERVED_WORDS, key=len, reverse=True)
_GLUED = P.re.compile(r"(?<![A-Za-z0-9_])(?:%s)[A-Za-z0-9_]" % "|".join(_KEYWORDS))


def _same(text: str) -> None:
    fast, plain = _both(text)
    glued = [m for m in _GLUED.finditer(text)
             if P.re.match(r"[A-Za-z_][A-Za-z0-9_]*", text[m.start():]).group()  # type: ignore[union-attr]
             not in P.RESERVED_WORDS]
    if glued and fast.diagnostics != plain.diagnostics:
        assert any(d.is_error for d in fast.diagnostics), "a glued keyword accepted"
        return
    assert fast.diagnostics == plain.diagnostics, text[:200]
    assert fast.ast == plain.ast
    if fast.ast is not None:
        assert fast.ast.comments == plain.ast.comments


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(ROOT)))
def test_the_lexer_gives_what_larks_gives(path: Path) -> None:
    text = path.read_text(encoding="utf-8")
    _same(text)
    # Broken variants: cut short, a character deleted, a token doubled, junk inserted.
    rng = random.Random(str(path.name))
    for _ in range(6):
        at = rng.randrange(len(text))
        for variant in (text[:at], text[:at] + text[at + 1:], text[:at] + text[at:at + 6] * 2
                        + text[at + 6:], text[:at] + rng.choice(["$", "@", "1x", "\"", "/*",
                                                                 "state", "== ", "-", "12"])
                        + text[at:]):
            _same(variant)
