"""A Pygments lexer for .hfa text, so that ```` ```hfa ```` blocks highlight in Jupyter Markdown,
Sphinx and MkDocs (registered under the ``pygments.lexers`` entry point group, name ``hfa``).

It is a plain regular-expression lexer: highlighting must work on half-written and broken text,
so it never parses, and it imports nothing but Pygments (which loads it only when asked for an
``hfa`` lexer). The keywords are the grammar's reserved words; a test keeps the two lists equal
and lexes every shipped library file without an Error token.
"""

from __future__ import annotations

from pygments.lexer import RegexLexer, bygroups, words
from pygments.token import (Comment, Keyword, Name, Number, Operator, Punctuation, String,
                            Whitespace)

#: Words that start a declaration; the name after one is what it declares.
DECLARATIONS = ("format", "import", "world", "agent", "flag", "target", "behavior", "feature",
                "hfa", "controller", "layout", "state")
#: Feature and parameter types.
TYPES = ("boolean", "categorical", "continuous", "angle", "int", "float", "bool")
CONSTANTS = ("true", "false")
#: The other reserved words.
KEYWORDS = ("once", "raises", "within", "features", "start", "direct", "any", "from", "learned",
            "provenance", "if", "else", "samples", "not", "and", "or", "in", "raised", "over",
            "roots", "agents", "controllers", "level", "runs")

_NAME = r"[A-Za-z_][A-Za-z0-9_]*"


class HfaLexer(RegexLexer):
    """The HiTAB behavior language (.hfa files)."""

    name = "HFA"
    aliases = ["hfa"]
    filenames = ["*.hfa"]
    mimetypes = ["text/x-hfa"]

    tokens = {
        "root": [
            (r"[ \t\n\r\f\ufeff]+", Whitespace),
            (r"//[^\n]*", Comment.Single),
            (r"/\*", Comment.Multiline, "comment"),
            (r'"([^"\\\n]|\\.)*"', String.Double),
            (r"-?[0-9]+(\.[0-9]+)?([eE][+-]?[0-9]+)?\b", Number),
            (r"(hfa|behavior|feature|controller|layout)(\s+)(" + _NAME + ")",
             bygroups(Keyword.Declaration, Whitespace, Name.Class)),
            (r"(agent|target|world)(\s+)(" + _NAME + r")(?=\s*[;=])",
             bygroups(Keyword.Declaration, Whitespace, Name.Class)),
            (r"(state)(\s+)(" + _NAME + ")",
             bygroups(Keyword.Declaration, Whitespace, Name.Label)),
            (words(DECLARATIONS, suffix=r"\b"), Keyword.Declaration),
            (words(TYPES, suffix=r"\b"), Keyword.Type),
            (words(CONSTANTS, suffix=r"\b"), Keyword.Constant),
            (words(KEYWORDS, suffix=r"\b"), Keyword),
            (_NAME, Name),
            (r"->|<=|>=|==|!=|<|>|=|\|", Operator),
            (r"[{}()\[\];:,.]", Punctuation),
        ],
        "comment": [
            (r"[^*]+", Comment.Multiline),
            (r"\*/", Comment.Multiline, "#pop"),
            (r"\*", Comment.Multiline),
        ],
    }


def reserved_words() -> frozenset[str]:
    """Every word the lexer treats as a keyword (the test compares them with the grammar's)."""
    return frozenset(DECLARATIONS + TYPES + CONSTANTS + KEYWORDS)
