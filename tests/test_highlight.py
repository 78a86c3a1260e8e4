"""The Pygments lexer for .hfa (hitab_dsl.language.highlight): registered by entry point, lossless,
no Error token on any shipped library file or documented example, keywords the grammar's."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
from pygments import highlight, lex
from pygments.formatters import HtmlFormatter
from pygments.lexers import find_lexer_class_for_filename, get_lexer_by_name
from pygments.token import Comment, Error, Keyword, Name, Number, String

from hitab_dsl.language.highlight import HfaLexer, reserved_words
from hitab_dsl.language.transformer import RESERVED_WORDS

ROOT = Path(__file__).resolve().parents[1]
LIBRARY_FILES = sorted(ROOT.glob("library/**/*.hfa"))
DOC_BLOCKS = [(f"{doc.relative_to(ROOT)}:{n}", block)
              for doc in sorted(ROOT.glob("docs/*.md")) + [ROOT / "README.md"]
              for n, block in enumerate(re.findall(r"^```hfa[^\n]*\n(.*?)^```",
                                                   doc.read_text(encoding="utf-8"), re.M | re.S))]


def test_there_are_files_to_lex() -> None:
    assert len(LIBRARY_FILES) >= 15 and len(DOC_BLOCKS) >= 8


@pytest.mark.parametrize("path", LIBRARY_FILES, ids=[p.relative_to(ROOT).as_posix()
                                                     for p in LIBRARY_FILES])
def test_every_shipped_file_lexes_without_an_error_token(path: Path) -> None:
    text = path.read_text(encoding="utf-8")
    tokens = list(lex(text, HfaLexer()))
    errors = [(kind, value) for kind, value in tokens if kind in Error]
    assert not errors, errors[:5]
    assert "".join(value for _, value in tokens) == text  # lossless: nothing dropped


@pytest.mark.parametrize("where,text", DOC_BLOCKS, ids=[w for w, _ in DOC_BLOCKS])
def test_every_documented_example_lexes_without_an_error_token(where: str, text: str) -> None:
    assert not [v for k, v in lex(text, HfaLexer()) if k in Error]


def test_tokens_are_classified() -> None:
    text = ('import "world.hfa";\n// a comment\nhfa Goto(X: target) {\n'
            "    start state Ahead: Forward;\n    from Ahead { bearing > 0.3 -> Ahead; }\n}\n")
    tokens = [(k, v) for k, v in lex(text, HfaLexer()) if v.strip()]
    assert (String.Double, '"world.hfa"') in tokens
    assert (Comment.Single, "// a comment") in tokens
    assert (Name.Class, "Goto") in tokens and (Name.Label, "Ahead") in tokens
    assert (Keyword.Type, "target") in tokens or (Keyword.Declaration, "target") in tokens
    assert (Keyword, "from") in tokens and (Number, "0.3") in tokens
    assert (Name, "bearing") in tokens
    # What the language does not have is an Error token, so the test above means something.
    assert any(k in Error for k, _ in lex("hfa H { @ }", HfaLexer()))


def test_keywords_are_the_grammars_reserved_words() -> None:
    assert reserved_words() == RESERVED_WORDS


def test_the_entry_point_resolves() -> None:
    """`hfa` blocks highlight wherever Pygments looks lexers up by name (Jupyter Markdown,
    Sphinx, MkDocs' codehilite) or by file name."""
    assert type(get_lexer_by_name("hfa")) is HfaLexer
    assert find_lexer_class_for_filename("library/forage/world.hfa") is HfaLexer
    html = highlight("hfa Wander { start state S: Forward; }", get_lexer_by_name("hfa"),
                     HtmlFormatter())
    assert '<span class="kd">hfa</span>' in html and '<span class="nc">Wander</span>' in html


def test_the_lexer_imports_nothing_heavy() -> None:
    code = ("import sys, hitab_dsl.language.highlight; print(sorted(m for m in sys.modules if "
            "m.split('.')[0] in ('lark', 'numpy', 'networkx') or m.startswith('hitab_dsl.model')))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            check=True)
    assert result.stdout.strip() == "[]"


def test_a_notebook_markdown_cell_highlights_hfa_when_exported() -> None:
    """nbconvert (HTML export, and the site builders built on it) highlights ```hfa blocks of
    Markdown cells with this lexer."""
    import nbformat
    from nbconvert import HTMLExporter

    notebook = nbformat.v4.new_notebook()
    notebook.cells.append(nbformat.v4.new_markdown_cell(
        "```hfa\nhfa Wander { start state S: Forward; }\n```\n"))
    html, _ = HTMLExporter().from_notebook_node(notebook)
    assert '<span class="kd">hfa</span><span class="w"> </span><span class="nc">Wander</span>' \
        in html
