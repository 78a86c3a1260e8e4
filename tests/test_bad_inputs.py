"""A catalogue of bad .hfa inputs: each gets its stable code at an exact line:col.

Covers the groups "Grammar", "Semantics", "Hierarchy layouts" and "Library files" of
docs BAD-INPUTS. Every case also checks that no Python exception escapes ``load_library`` and
that the diagnostics come sorted by position.

Items of those groups that cannot arise in the .hfa language, and why:

- 20 (rules of one state that both match with no order): rules of a block are ordered, the first
  match wins, so there is always an order; what is checked is a rule that can never fire (W219).
- 23 (library checked against its world): ``world NAME;`` only names the world; this package has
  no world implementations to compare signatures with. Only "two worlds" (E239) is checkable.
- 38 cycles: a layout is a list of numbered levels running strictly top-down, so no cycle can be
  written; an agent under two controllers or none cannot be written either, since each level is
  split into equal groups (``over N``) under exactly one unit of the level above. A controller
  with no subordinates is ``over 0`` (E305); ``controller C over {}`` is not in the grammar.
- "undefined layout" (13): nothing in a .hfa file refers to a layout by name (run configs do).
- 50 (structurally invalid learned tree): trees are nested text, so children out of range,
  pointing backwards or shared cannot be written; a feature index out of range is a split on a
  feature the HFA does not observe (E211); a non-finite threshold is E110.
"""

from __future__ import annotations

import pickle
from pathlib import Path

import pytest
from lark import Lark

from hitab_dsl.diagnostics import Diagnostic
from hitab_dsl.language.parser import MAX_FILE_BYTES, MAX_NESTING, grammar_text
from hitab_dsl.model import load_library
from hitab_dsl.model.model import Library

# ---- helpers -------------------------------------------------------------------------------------


def case(id: str, source: str | bytes | dict[str, str | bytes | None], code: str, line: int,
         column: int, *, message: tuple[str, ...] = (), hint: tuple[str, ...] = (),
         related: tuple[str, int, int] | None = None, file: str = "t.hfa",
         load: str | None = None) -> object:
    """One bad input.

    ``source`` is the text of ``t.hfa``, or a dict of files (None: a directory) written to a
    fresh folder. ``load`` is what to load (default: ``t.hfa``, or the folder for a dict).
    ``file`` is the file the main diagnostic must be in. ``message``/``hint`` are substrings;
    ``related`` is (file, line, column) of the first related note.
    """
    return pytest.param(source, code, line, column, message, hint, related, file, load, id=id)


def write(tmp_path: Path, source: str | bytes | dict[str, str | bytes | None],
          load: str | None) -> Path:
    files = source if isinstance(source, dict) else {"t.hfa": source}
    for name, content in files.items():
        target = tmp_path / name
        if content is None:
            target.mkdir(parents=True, exist_ok=True)
            continue
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(content if isinstance(content, bytes) else content.encode("utf-8"))
    if load is not None:
        return tmp_path / load
    return tmp_path if isinstance(source, dict) else tmp_path / "t.hfa"


def load(path: Path) -> Library:
    library = load_library(path)  # no try/except: any exception fails the test
    keys = [d.sort_key() for d in library.diagnostics]
    assert keys == sorted(keys), "diagnostics are not sorted by position"
    return library


def show(diagnostics: list[Diagnostic]) -> str:
    return "\n".join(f"{d.code} {d.path}:{d.span.line}:{d.span.column} {d.message} "
                     f"(hint: {d.hint})" for d in diagnostics)


# ---- samples that must stay clean ----------------------------------------------------------------

CLEAN = (Path(__file__).parent / "samples" / "clean.hfa").read_text(encoding="utf-8")

H = "behavior F;\nfeature D: continuous;\nhfa H {\n  features D;\n  start state A: F;\n"
"""Lines 1-5 of many cases: an HFA `H` observing `D`, its start state `A` on line 5."""


def _tree(depth: int) -> str:
    return "-> A;" if depth == 0 else f"if D <= {depth} {{ {_tree(depth - 1)} }} else {{ -> A; }}"


ACCEPTED = [
    pytest.param(CLEAN, id="clean-sample"),
    pytest.param("\ufeffbehavior F;\r\nhfa H {\r\n  start state A: F;\r\n}\r\n", id="bom-and-crlf"),
    pytest.param("behavior\tF;\t// tabs are whitespace\n", id="tabs"),
    pytest.param('// caf\u00e9 \u2014 d\u00e9j\u00e0 vu\n/* \u043e */\nbehavior F;\n',
                 id="non-ascii-in-comments"),
    pytest.param(H + "  from A { " + "not " * 30 + "(" * 31 + "D > 1" + ")" * 31
                 + " -> A; }\n}\n", id="nesting-at-the-limit"),
    pytest.param(H + "  from A learned { provenance { }\n    " + _tree(MAX_NESTING - 2)
                 + "\n  }\n}\n", id="learned-tree-at-the-limit"),
    pytest.param(H + "  from A { " + " and ".join(["D > 1"] * 3000) + " -> A; }\n}\n",
                 id="long-flat-and-chain"),
]


@pytest.mark.parametrize("text", ACCEPTED)
def test_accepted_without_diagnostics(tmp_path: Path, text: str) -> None:
    library = load(write(tmp_path, text, None))
    assert library.diagnostics == [], show(library.diagnostics)


def test_a_syntax_error_does_not_hide_the_ones_after_it(tmp_path: Path) -> None:
    """Parsing starts again at the next top-level declaration after each syntax error, so
    every broken declaration is reported, at its place, in order; the declarations between
    them are not (they parse), and the file's names stay unknown rather than missing: no
    resolution error comes from the file, nor from a file that imports it."""
    broken = ("behavior Forward;\nbehavior RotateLeft;\n\n"
              "hfa A {\n    start state S: Forward\n    state T: RotateLeft;\n}\n\n"
              "hfa Fine {\n    start state S: Forward;\n}\n\n"
              "feature F: boolan;\n\n"
              "hfa B {\n    start state S: Forward;\n    from S { F -> S }\n}\n\n"
              "hfa C {\n    start state S: Forward;\n")
    library = load(write(tmp_path, {"t.hfa": broken,
                                    "user.hfa": 'import "t.hfa";\nhfa U { start state S: Fine; }\n'},
                         None))
    assert [(d.code, Path(d.path).name, d.span.line, d.span.column)
            for d in library.diagnostics] == [
        ("E100", "t.hfa", 6, 5), ("E111", "t.hfa", 13, 12), ("E100", "t.hfa", 17, 21),
        ("E104", "t.hfa", 21, 27)], show(library.diagnostics)
    assert library.diagnostics[1].hint == "did you mean `boolean`?"
    assert "hfa `C` opened at line 20" in library.diagnostics[3].message


def test_a_declaration_left_open_is_one_error_and_the_next_one_parses(tmp_path: Path) -> None:
    """A missing `}`: the next declaration's keyword is the error, and parsing goes on from
    it, so the mistakes after it are found and the open block is not blamed twice."""
    broken = ("behavior Forward;\nhfa A {\n    start state S: Forward;\n\n"
              "hfa B {\n    start state S: Forward;\n}\nfeature G: bolean;\n")
    library = load(write(tmp_path, broken, None))
    assert [(d.code, d.span.line, d.span.column) for d in library.diagnostics] == [
        ("E100", 5, 1), ("E111", 8, 12)], show(library.diagnostics)
    assert "hfa `A` opened at line 2 is not closed" in library.diagnostics[0].hint


def test_later_syntax_errors_are_capped(tmp_path: Path) -> None:
    from hitab_dsl.language.parser import MAX_LATER_SYNTAX_ERRORS

    broken = "".join(f"feature F{i}: bolean;\n" for i in range(60))
    library = load(write(tmp_path, broken, None))
    assert len(library.diagnostics) == 1 + MAX_LATER_SYNTAX_ERRORS
    assert [d.span.line for d in library.diagnostics] == list(range(1, 2 + MAX_LATER_SYNTAX_ERRORS))


def test_bom_and_crlf_do_not_shift_positions(tmp_path: Path) -> None:
    library = load(write(tmp_path, "\ufeffbehavoir F;\r\nbehavior G\r\nbehavior K;\r\n", None))
    assert [(d.code, d.span.line, d.span.column) for d in library.diagnostics] == [
        ("E111", 1, 1), ("E100", 3, 1)]  # the second mistake too, found parsing on from line 2
    library = load(write(tmp_path, "\ufeffbehavior F;\r\nbehavior G\r\nbehavior K;\r\n", None))
    assert [(d.code, d.span.line, d.span.column) for d in library.diagnostics] == [
        ("E100", 3, 1)]


def test_grammar_builds_in_lark_strict_mode() -> None:
    """Item 11: no hidden ambiguities (strict mode turns any conflict into an error)."""
    Lark(grammar_text(), parser="lalr", lexer="contextual", strict=True)


# ---- the catalogue -------------------------------------------------------------------------------

PARAMS = "target Box;\nbehavior Move(Speed: float [0, 2], Turns: int, Fast: bool, To: target);\n"
"""Lines 1-2 of the parameter cases; the state binding them is on line 3, `Move` at column 24."""

LEARNED = H + "  state B: F;\n  from A learned {\n    provenance { }\n"
"""Lines 1-8 of the learned-tree cases; the tree is on line 9."""
LEARNED_END = "  }\n  from B { true -> A; }\n}\n"

CTRL = "agent Ant;\nbehavior F;\nbehavior Forward;\nfeature Near: boolean;\n"
"""Lines 1-4 of the controller cases; `controller Boss over Ant {` is line 5."""

KINDS = ("agent Ant;\nbehavior F;\n"
         "controller Boss over Ant { hfa Lead { start state A: direct F; } }\n"
         "controller Top over Boss { hfa Rule { start state A: direct Lead; } }\n")
"""Lines 1-4 of the layout cases; the layout is line 5 and `layout L { roots 1; ` ends at col 20."""

GRAMMAR = [
    # 1. misspelled keywords, with the closest keyword as a suggestion
    case("misspelled-top-level-keyword", "behavoir Forward;\n", "E111", 1, 1,
         message=("behavoir",), hint=("did you mean `behavior`?",)),
    case("misspelled-keyword-in-hfa", "behavior F;\nhfa H {\n  start state A: F;\n"
         "  form A { true -> A; }\n}\n", "E111", 4, 3, hint=("`from`",)),
    case("misspelled-type", "feature D: continous;\n", "E111", 1, 12, hint=("`continuous`",)),
    # 2. missing ; } ) name the literal token expected
    case("missing-semicolon", "behavior Forward\nbehavior Stop;\n", "E100", 2, 1,
         message=("unexpected `behavior`", "expected one of", "';'")),
    case("missing-rbrace", "behavior F;\nhfa H {\n  start state A: F;\nbehavior G;\n", "E100",
         4, 1, message=("expected", "'}'"), hint=("hfa `H` opened at line 2 is not closed",),
         related=("t.hfa", 2, 1)),
    case("missing-rbrace-controller", CTRL + "controller Boss over Ant {\n"
         "  hfa Lead { start state A: direct F; }\nlayout L { roots 1; level 0: Ant runs F; }\n",
         "E100", 7, 1, message=("'}'",), hint=("controller `Boss` opened at line 5",)),
    case("missing-rparen-in-params", "feature D(X: target: continuous;\n", "E100", 1, 20,
         message=("expected one of ')', ','",)),
    case("missing-rparen-in-condition", H + "  from A { (D > 1 -> A; }\n}\n", "E100", 6, 19,
         message=("unexpected `->`", "expected ')'")),
    # 3. end of file inside a block names the block and the line it opened
    case("eof-inside-hfa", "behavior F;\nhfa Goto {\n  start state A: F;\n", "E104", 3, 19,
         message=("file ended inside hfa `Goto` opened at line 2",), hint=("'}'",)),
    case("eof-inside-controller", "agent A;\ncontroller C over A {\n"
         "  hfa X { start state S: direct F; }\n", "E104", 3, 36,
         message=("controller `C` opened at line 2",)),
    case("eof-inside-layout", "layout L {\n  roots 1;\n", "E104", 2, 10,
         message=("layout `L` opened at line 1",)),
    case("eof-inside-statement", "behavior F", "E104", 1, 10, hint=("';'",)),
    # 4. unterminated string or comment: at its opening
    case("unterminated-string", 'import "other.hfa;\nbehavior F;\n', "E112", 1, 8),
    case("unterminated-comment", "behavior F;\n/* never closed\nbehavior G;\n", "E113", 2, 1),
    case("unterminated-comment-inside-hfa", "behavior F;\nhfa H {\n  /* oops\n"
         "  start state A: F;\n}\n", "E113", 3, 3),
    # 5. bad identifiers and reserved words as names
    case("leading-digit", "behavior 2Go;\n", "E106", 1, 10, message=("cannot start with a digit",)),
    case("hyphen-in-name", "behavior go-left;\n", "E106", 1, 12, message=("`-`",)),
    case("dollar-in-name", "behavior go$left;\n", "E106", 1, 12, message=("`$`",)),
    case("dot-in-name", "target a.b;\n", "E106", 1, 9, message=("`.`",)),
    case("reserved-word-behavior", "behavior state;\n", "E105", 1, 10,
         message=("`state` is a reserved word",)),
    case("reserved-word-layout-as-target", "target layout;\n", "E105", 1, 8),
    case("reserved-word-as-state", "behavior F;\nhfa H { start state any: F; }\n", "E105", 2, 21),
    case("reserved-word-as-hfa", "behavior F;\nhfa if { start state A: F; }\n", "E105", 2, 5),
    # 6. control characters, NUL, invalid UTF-8
    case("nul-byte", b"behavior F;\nbehavior\x00G;\n", "E102", 2, 9, message=("NUL byte",)),
    case("control-character", b"behavior F;\x07\n", "E102", 1, 12, message=("U+0007",)),
    case("invalid-utf8", b"behavior F;\nbehavior G\xff;\n", "E101", 2, 11,
         message=("byte offset 22", "0xff")),
    # docs/language.md allows LF and CRLF line ends only: a lone CR is reported, not read as one.
    case("lone-cr-line-ends", "behavior F;\rhfa H {\r  start state A: F;\r}\r", "E102", 1, 12,
         message=("lone CR is not a line end",), hint=("LF or CRLF",)),
    case("truncated-utf8", b"behavior F; // \xe2\x82", "E101", 1, 16,
         message=("byte offset 15",)),
    case("invalid-utf8-after-bom-and-crlf", b"\xef\xbb\xbfbehavior F;\r\nbehavior G\xc0;\r\n",
         "E101", 2, 11, message=("byte offset 26",)),
    case("invalid-utf8-after-bom", b"\xef\xbb\xbfbehavior G\xff;\n", "E101", 1, 11,
         message=("byte offset 13",)),
    # 7. confusables and other non-ASCII outside strings and comments
    case("cyrillic-confusable", "behavior F\u043eo;\n", "E103", 1, 11,
         message=("U+043E", "looks like `o`"), hint=("retype it as `o`",)),
    case("greek-confusable-in-keyword", "behavi\u03bfr F;\n", "E103", 1, 7,
         message=("looks like `o`",)),
    case("em-dash", "feature D: continuous [0, 1\u2014];\n", "E103", 1, 28, message=("EM DASH",)),
    # 8. nesting and size limits (the oversized file is its own test below)
    case("5000-nested-parentheses", H + "  from A { " + "(" * 5000 + "D" + ")" * 5000
         + " -> A; }\n}\n", "E107", 6, 74, message=(f"deeper than {MAX_NESTING}",)),
    case("5000-nested-braces", "behavior F;\nhfa H {\n" + "{" * 5000 + "\n}\n", "E107", 3, 64),
    case("3000-nested-nots", H + "  from A { " + "not " * 3000 + "(D > 1) -> A; }\n}\n", "E107",
         6, 12 + 4 * (MAX_NESTING - 2), message=("`not`",)),
    # 9. nothing to compile
    case("empty-file", "", "E109", 1, 1),
    case("only-whitespace", "  \n\n\t\n", "E109", 1, 1),
    case("only-comments", "// nothing\n/* here\n either */\n", "E109", 1, 1),
    # 10. numbers that overflow, nan, inf
    case("number-overflow", "feature D: continuous [0, 1e999];\n", "E110", 1, 27,
         message=("1e999",)),
    case("nan-in-range", "feature D: continuous [0, nan];\n", "E110", 1, 27, message=("`nan`",)),
    case("minus-inf-in-range", "feature D: continuous [-inf, 1];\n", "E110", 1, 24),
    case("nan-in-comparison", H + "  from A { D < nan -> A; }\n}\n", "E110", 6, 16),
    case("inf-as-argument", PARAMS + "hfa H { start state A: Move(Speed = inf, Turns = 2, "
         "Fast = true, To = Box); }\n", "E110", 3, 37),
    case("overflowing-threshold", H + "  from A learned { provenance { } if D <= 2e308 "
         "{ -> A; } else { -> A; } }\n}\n", "E110", 6, 43),
    case("nan-threshold", H + "  from A learned { provenance { } if D <= nan "
         "{ -> A; } else { -> A; } }\n}\n", "E110", 6, 43),
]

SEMANTICS = [
    # 12. duplicates, also ignoring case; the note points at the first
    case("duplicate-behavior", "behavior Forward;\nbehavior Forward;\n", "E201", 2, 10,
         message=("duplicate behavior or HFA `Forward`",), related=("t.hfa", 1, 10)),
    case("case-only-duplicate", "behavior Forward;\nbehavior forward;\n", "E201", 2, 10,
         message=("differs only by case from `Forward`",), related=("t.hfa", 1, 10)),
    case("hfa-named-like-behavior", "behavior Go;\nhfa Go { start state A: Go; }\n", "E201", 2, 5,
         related=("t.hfa", 1, 10)),
    case("case-only-duplicate-state", "behavior F;\nhfa H {\n  start state A: F;\n"
         "  state a: F;\n}\n", "E201", 4, 9, related=("t.hfa", 3, 15)),
    case("duplicate-parameter", "behavior Go(X: target, x: target);\n", "E201", 1, 24,
         related=("t.hfa", 1, 13)),
    case("duplicate-categorical-value", "feature K: categorical {red, Red};\n", "E236", 1, 30,
         related=("t.hfa", 1, 25)),
    case("duplicate-feature-column", "behavior F;\nfeature D: continuous;\nhfa H {\n"
         "  features D, D;\n  start state A: F;\n  from A { D > 1 -> A; }\n}\n", "E201", 4, 15,
         related=("t.hfa", 4, 12)),
    # 13. undefined names, with close matches
    case("undefined-behavior", "behavior Forward;\nhfa H {\n  start state A: Froward;\n}\n",
         "E202", 3, 18, hint=("did you mean `Forward`?",)),
    case("undefined-feature", "behavior F;\nfeature Dist: continuous;\nhfa H {\n"
         "  features Dsit;\n  start state A: F;\n}\n", "E202", 4, 12, hint=("`Dist`",)),
    case("undefined-target", "target Deposit;\nbehavior Go(X: target);\n"
         "hfa H { start state A: Go(X = Depot); }\n", "E202", 3, 31,
         message=("unknown target `Depot`",), hint=("`Deposit`",)),
    case("undefined-state-in-rule", "behavior F;\nhfa H {\n  start state Go: F;\n"
         "  state Stop: F;\n  from Go { true -> Stpo; }\n}\n", "E202", 5, 21,
         message=("unknown state `Stpo`",), hint=("`Stop`",)),
    case("undefined-state-of-block", "behavior F;\nhfa H {\n  start state Going: F;\n"
         "  from Gonig { true -> Going; }\n}\n", "E202", 4, 8, hint=("`Going`",)),
    case("undefined-hfa", "behavior F;\nhfa Goto { start state A: F; }\n"
         "hfa H { start state B: Gotoo; }\n", "E202", 3, 24, hint=("`Goto`",)),
    case("undefined-controller-in-layout", "agent Ant;\nbehavior F;\n"
         "controller Boss over Ant { hfa Lead { start state A: direct F; } }\n"
         "layout L { roots 1; level 1: Bos runs Lead over 2; level 0: Ant runs F; }\n",
         "E202", 4, 30, message=("agent kind or controller `Bos`",), hint=("`Boss`",)),
    case("undefined-subordinate-kind", CTRL + "controller Boss over Ants {\n"
         "  hfa Lead { start state A: direct F; }\n}\n", "E202", 5, 22, hint=("`Ant`",)),
    case("undefined-flag", "flag finished;\nbehavior F raises finsihed;\n", "E202", 2, 19,
         hint=("`finished`",)),
    case("case-of-a-name", "behavior Forward;\nhfa H { start state A: forward; }\n", "E202", 2, 24,
         hint=("case-sensitive", "`Forward`")),
    case("defined-in-a-file-not-imported", {
        "a.hfa": "behavior Forward;\n",
        "b.hfa": "hfa H { start state S: Forward; }\n",
    }, "E202", 1, 24, file="b.hfa", message=("not visible here",),
         hint=("a.hfa", 'import "a.hfa";')),
    # 14. start states
    case("no-start-state", "behavior F;\nhfa H {\n  state A: F;\n}\n", "E203", 2, 5),
    case("two-start-states", "behavior F;\nhfa H {\n  start state A: F;\n  start state B: F;\n"
         "  from A { true -> B; }\n  from B { true -> A; }\n}\n", "E204", 4, 3,
         related=("t.hfa", 3, 3)),
    # 15. recursion prints the cycle
    case("recursion-a-b-a", "hfa A { start state S: B; }\nhfa B { start state T: A; }\n",
         "E205", 1, 21, message=("A -> B -> A",)),
    case("recursion-three-deep", "hfa A { start state S: B; }\nhfa B { start state T: C; }\n"
         "hfa C { start state U: A; }\n", "E205", 1, 21, message=("A -> B -> C -> A",)),
    case("direct-self-recursion", "behavior F;\nhfa A {\n  start state S: F;\n  state T: A;\n"
         "  from S { true -> T; }\n}\n", "E205", 4, 9, message=("A -> A",)),
    # 16. parameters and arguments
    case("parameter-unbound", PARAMS + "hfa H { start state A: Move(Speed = 1, Turns = 2, "
         "Fast = true); }\n", "E206", 3, 24, message=("`To`", "not bound")),
    case("parameter-bound-twice", PARAMS + "hfa H { start state A: Move(1, 2, true, Box, "
         "To = Box); }\n", "E207", 3, 46, message=("`To`", "bound twice")),
    case("keyword-bound-twice", PARAMS + "hfa H { start state A: Move(Speed = 1, Speed = 2, "
         "Turns = 2, Fast = true, To = Box); }\n", "E207", 3, 40),
    case("int-parameter-given-float", PARAMS + "hfa H { start state A: Move(Speed = 1, "
         "Turns = 2.5, Fast = true, To = Box); }\n", "E208", 3, 48, message=("is int",)),
    case("target-parameter-given-number", PARAMS + "hfa H { start state A: Move(Speed = 1, "
         "Turns = 2, Fast = true, To = 3); }\n", "E208", 3, 69, message=("takes a target",)),
    case("bool-parameter-given-number", PARAMS + "hfa H { start state A: Move(Speed = 1, "
         "Turns = 2, Fast = 1, To = Box); }\n", "E208", 3, 58),
    case("parameter-out-of-range", PARAMS + "hfa H { start state A: Move(Speed = 3, Turns = 2, "
         "Fast = true, To = Box); }\n", "E209", 3, 37, message=("[0, 2]",)),
    case("too-many-arguments", PARAMS + "hfa H { start state A: Move(1, 2, true, Box, 5); }\n",
         "E210", 3, 46, message=("takes 4 arguments, got 5",)),
    case("unknown-keyword-argument", PARAMS + "hfa H { start state A: Move(Speed = 1, "
         "Turns = 2, Fast = true, To = Box, Tunrs = 1); }\n", "E210", 3, 74,
         hint=("`Turns`",)),
    case("arguments-to-a-plain-behavior", "behavior F;\nhfa H { start state A: F(1); }\n",
         "E210", 2, 24, message=("takes no arguments",)),
    case("feature-with-too-many-arguments", "target Box;\nbehavior F;\n"
         "feature DistanceTo(X: target): continuous;\nhfa H {\n"
         "  features DistanceTo(Box, Box);\n  start state A: F;\n}\n", "E210", 5, 28),
    # 17. features of the HFA
    case("rule-uses-undeclared-feature", "behavior F;\nfeature Near: boolean;\n"
         "feature Far: boolean;\nhfa H {\n  features Near;\n  start state A: F;\n"
         "  from A { Near and Far -> A; }\n}\n", "E211", 7, 21,
         hint=("add `Far` to the `features` line",)),
    case("declared-feature-unused", "behavior F;\nfeature Near: boolean;\nfeature Far: boolean;\n"
         "hfa H {\n  features Near, Far;\n  start state A: F;\n  from A { Near -> A; }\n}\n",
         "W212", 5, 18, message=("`Far`",)),
    # 18. categorical values
    case("categorical-value-outside-domain", "behavior F;\n"
         "feature Kind: categorical {red, green};\nhfa H {\n  features Kind;\n  start state A: F;\n  from A { Kind == blue -> A; }\n}\n",
         "E213", 6, 20, hint=("red, green",)),
    case("categorical-membership-misspelled", "behavior F;\n"
         "feature Kind: categorical {red, green};\nhfa H {\n  features Kind;\n"
         "  start state A: F;\n  from A { Kind in {red, gren} -> A; }\n}\n", "E213", 6, 26,
         hint=("`green`",)),
    case("categorical-with-less-than", "behavior F;\nfeature Kind: categorical {red, green};\n"
         "hfa H {\n  features Kind;\n  start state A: F;\n  from A { Kind < red -> A; }\n}\n",
         "E214", 6, 12, message=("no order", "`<`")),
    # 19. leaf distributions
    case("leaf-does-not-sum-to-one", LEARNED + "    if D <= 1 { -> {A: 0.5, B: 0.4}; } "
         "else { -> B; }\n" + LEARNED_END, "E215", 9, 17, message=("sum to 0.9",)),
    case("leaf-names-unknown-state", LEARNED + "    if D <= 1 { -> {A: 0.5, C: 0.5}; } "
         "else { -> B; }\n" + LEARNED_END, "E202", 9, 29, message=("unknown state `C`",)),
    case("single-leaf-unknown-state", LEARNED + "    if D <= 1 { -> b; } else { -> B; }\n"
         + LEARNED_END, "E202", 9, 20, hint=("`B`",)),
    case("probability-above-one", LEARNED + "    if D <= 1 { -> {A: 1.5, B: -0.5}; } "
         "else { -> B; }\n" + LEARNED_END, "E217", 9, 24, message=("1.5",)),
    case("split-on-unobserved-feature", LEARNED + "    if E <= 1 { -> A; } else { -> B; }\n"
         + LEARNED_END, "E211", 9, 8),
    # 20. one block per state; rules that can never fire
    case("two-blocks-for-one-state", "behavior F;\nhfa H {\n  start state A: F;\n"
         "  from A { true -> A; }\n  from A { false -> A; }\n}\n", "E220", 5, 3,
         related=("t.hfa", 4, 3)),
    case("rules-and-learned-tree-for-one-state", LEARNED + "    -> B;\n  }\n"
         "  from A { D > 1 -> B; }\n  from B { true -> A; }\n}\n", "E220", 11, 3,
         related=("t.hfa", 7, 3)),
    case("shadowed-rule", "behavior F;\nfeature Near: boolean;\nhfa H {\n  features Near;\n"
         "  start state A: F;\n  state B: F;\n  from A { Near -> B; Near -> A; }\n"
         "  from B { true -> A; }\n}\n", "W219", 7, 23, related=("t.hfa", 7, 12)),
    case("rule-after-true", "behavior F;\nfeature Near: boolean;\nhfa H {\n  features Near;\n"
         "  start state A: F;\n  state B: F;\n  from A { true -> B; Near -> A; }\n"
         "  from B { true -> A; }\n}\n", "W219", 7, 23),
    # docs/language.md: a rule is reported when an earlier rule always matches first, not only
    # when it repeats it: a looser threshold on the same feature (hitab_dsl/model/implication.py).
    case("rule-implied-by-a-looser-threshold", "behavior F;\nfeature Dist: continuous;\n"
         "hfa H {\n  features Dist;\n  start state A: F;\n  state B: F;\n"
         "  from A { Dist < 5 -> B; Dist < 3 -> A; }\n  from B { true -> A; }\n}\n",
         "W219", 7, 27, related=("t.hfa", 7, 12)),
    case("rule-implied-by-a-category-set", "behavior F;\nfeature C: categorical {r, g, b};\n"
         "feature N: boolean;\nhfa H {\n  features C, N;\n  start state A: F;\n  state B: F;\n"
         "  from A { C in {r, g} or N -> B; C == g and not N -> A; }\n"
         "  from B { true -> A; }\n}\n", "W219", 8, 35),
    # 21. reachability and flags
    case("unreachable-state", "behavior F;\nhfa H {\n  start state A: F;\n  state B: F;\n"
         "  from A { true -> A; }\n  from B { true -> A; }\n}\n", "W221", 4, 9,
         message=("`B`", "never be reached")),
    case("state-with-no-way-out", "behavior F;\nhfa H {\n  start state A: F;\n  state B: F;\n"
         "  from A { true -> B; }\n}\n", "W222", 4, 9, message=("`B`", "no way out")),
    case("flag-the-child-never-raises", "flag finished;\nbehavior F;\n"
         "behavior G raises finished;\nhfa H {\n  start state A: F;\n  state B: G;\n"
         "  from A { raised(finished) -> B; }\n  from B { raised(finished) -> A; }\n}\n",
         "W223", 7, 12, message=("state `A` can never raise `finished`",)),
    case("flag-no-state-raises", "flag finished;\nbehavior F;\nhfa H {\n  start state A: F;\n"
         "  state B: F;\n  any { raised(finished) -> B; }\n  from B { true -> A; }\n}\n",
         "W223", 6, 9, message=("no state of hfa `H` can raise `finished`",)),
    case("undeclared-flag-in-condition", "behavior F;\nhfa H {\n  start state A: F;\n"
         "  from A { raised(finishd) -> A; }\n}\n", "E202", 4, 19,
         message=("unknown flag",)),
    # 22. shadowing world primitives
    case("parameter-shadows-target", "target X;\nbehavior Go(T: target);\n"
         "hfa H(X: target) { start state A: Go(T = X); }\n", "W224", 3, 7),
    case("controller-target-shadows-world-target", "target Box;\n" + CTRL
         + "controller Boss over Ant {\n  target Box = closest(Near);\n"
         "  hfa Lead { start state A: direct F; }\n}\n", "W224", 7, 10,
         related=("t.hfa", 1, 8)),
    # controllers: aggregates and direct
    case("aggregate-in-non-controller-feature", "feature Near: boolean;\n"
         "feature AnyNear = any(Near);\n", "E229", 2, 19),
    case("unknown-aggregate-function", CTRL + "controller Boss over Ant {\n"
         "  feature N = meen(Near);\n  hfa Lead { start state A: direct F; }\n}\n",
         "E228", 6, 15, hint=("`mean`",)),
    case("aggregate-of-feature-subordinate-lacks", CTRL + "controller Boss over Ant {\n"
         "  feature N = any(Nearr);\n  hfa Lead { start state A: direct F; }\n}\n",
         "E240", 6, 19, message=("expose no feature `Nearr`",), hint=("`Near`",)),
    # docs/language.md: mean/min/max aggregate numeric features only (fraction for booleans).
    case("mean-of-a-boolean-feature", CTRL + "controller Boss over Ant {\n"
         "  feature N = mean(Near);\n  hfa Lead { start state A: direct F; }\n}\n",
         "E232", 6, 20, message=("`Near` is boolean",), hint=("fraction(Near)",)),
    case("direct-outside-controller", "behavior F;\nhfa H { start state A: direct F; }\n",
         "E226", 2, 24),
    case("direct-of-unknown-subordinate-behavior", CTRL + "controller Boss over Ant {\n"
         "  hfa Lead { start state A: direct Froward; }\n}\n", "E227", 6, 36,
         hint=("`Forward`",)),
    case("controller-state-without-direct", CTRL + "controller Boss over Ant {\n"
         "  hfa Lead { start state A: F; }\n}\n", "E202", 6, 29, hint=("write `direct F`",)),
    case("controller-observes-agent-feature", CTRL + "controller Boss over Ant {\n"
         "  hfa Lead { features Near; start state A: direct F; }\n}\n", "E202", 6, 23,
         hint=("any(Near)",)),
]

LAYOUTS = [
    case("levels-out-of-order", KINDS + "layout L { roots 1; level 0: Ant runs F; "
         "level 1: Boss runs Lead over 3; }\n", "E302", 5, 21,
         message=("expected 1, 0, got 0, 1",)),
    case("level-missing", KINDS + "layout L { roots 1; level 2: Top runs Rule over 2; "
         "level 0: Ant runs F; }\n", "E302", 5, 21, message=("expected 2, 1, 0",)),
    case("no-levels", KINDS + "layout L { roots 1; }\n", "E302", 5, 8),
    case("agent-kind-above-level-0", KINDS + "layout L { roots 1; level 1: Ant runs F over 3; "
         "level 0: Ant runs F; }\n", "E303", 5, 30, message=("needs a controller",)),
    case("controller-at-level-0", KINDS + "layout L { roots 1; level 1: Boss runs Lead over 3; "
         "level 0: Boss runs Lead; }\n", "E303", 5, 62, message=("level 0 is the agents",)),
    case("wrong-subordinate-kind", KINDS + "layout L { roots 1; level 2: Top runs Rule over 2; "
         "level 1: Top runs Rule over 3; level 0: Ant runs F; }\n", "E304", 5, 61,
         message=("`Top` is over Boss", "level 1 runs `Top`")),
    case("missing-over", KINDS + "layout L { roots 1; level 1: Boss runs Lead; "
         "level 0: Ant runs F; }\n", "E305", 5, 21, hint=("over 5",)),
    case("over-0", KINDS + "layout L { roots 1; level 1: Boss runs Lead over 0; "
         "level 0: Ant runs F; }\n", "E305", 5, 50, message=("no subordinates",)),
    case("over-on-level-0", KINDS + "layout L { roots 1; level 1: Boss runs Lead over 2; "
         "level 0: Ant runs F over 2; }\n", "E305", 5, 78),
    case("totals-do-not-add-up", KINDS + "layout L { roots 2; agents 12; "
         "level 1: Boss runs Lead over 5; level 0: Ant runs F; }\n", "E307", 5, 28,
         message=("declares 12 agents but its levels give 10 (2 x 5)",),
         hint=("agents 10;",)),
    case("controller-total-does-not-add-up", KINDS + "layout L { roots 2; controllers 3; "
         "level 1: Boss runs Lead over 5; level 0: Ant runs F; }\n", "E307", 5, 33,
         message=("declares 3 controllers but its levels give 2",)),
    case("roots-0", KINDS + "layout L { roots 0; level 1: Boss runs Lead over 5; "
         "level 0: Ant runs F; }\n", "E306", 5, 18),
    case("roots-missing", KINDS + "layout L { level 1: Boss runs Lead over 5; "
         "level 0: Ant runs F; }\n", "E306", 5, 8),
    case("unknown-kind-at-level", KINDS + "layout L { roots 1; level 1: Bosss runs Lead over 5; "
         "level 0: Ant runs F; }\n", "E202", 5, 30, hint=("`Boss`",)),
    case("unknown-hfa-of-controller", KINDS + "layout L { roots 1; level 1: Boss runs Laed "
         "over 5; level 0: Ant runs F; }\n", "E308", 5, 40, hint=("`Lead`",)),
    # docs/language.md: an agent level running a controller's HFA is E308 (not "unknown").
    case("agent-level-runs-a-controller-hfa", KINDS + "layout L { roots 1; level 1: Boss runs "
         "Lead over 5; level 0: Ant runs Lead; }\n", "E308", 5, 71,
         message=("agent kind `Ant` cannot run `Lead`", "controller `Boss`")),
    case("layout-too-large", KINDS + "layout L { roots 1000; level 2: Top runs Rule over 1000; "
         "level 1: Boss runs Lead over 1000; level 0: Ant runs F; }\n", "E309", 5, 8,
         message=("1001001000 units",)),
]

LIBRARY_FILES = [
    case("pickle-bytes", pickle.dumps({"tree": [1, 2, 3]}), "E402", 1, 1,
         message=("unsafe format", "pickle", "libraries are data only")),
    case("joblib-zip-bytes", b"PK\x03\x04joblib", "E402", 1, 1, message=("zip",)),
    case("newer-format", "format 99;\nbehavior F;\n", "E405", 1, 1,
         message=("format 99", "format 1")),
    case("format-0", "format 0;\nbehavior F;\n", "E405", 1, 1),
    case("same-name-in-two-files", {
        "a.hfa": "behavior F;\nbehavior Go;\n",
        "b.hfa": "behavior G;\nbehavior Go;\n",
    }, "E407", 2, 10, file="b.hfa", message=("defined in two files",), related=("a.hfa", 2, 10)),
    case("case-variant-in-two-files", {
        "a.hfa": "behavior Go;\n",
        "b.hfa": "behavior go;\n",
    }, "E407", 1, 10, file="b.hfa", related=("a.hfa", 1, 10)),
    case("import-not-found", {
        "a.hfa": 'import "lib/motion.hfa";\nbehavior F;\n',
        "b.hfa": "behavior G;\n",
    }, "E403", 1, 8, file="a.hfa", message=("`lib/motion.hfa`",), hint=("a.hfa, b.hfa",)),
    case("empty-library-directory", {"sub": None}, "E408", 0, 0, file="sub", load="sub"),
    case("directory-named-like-a-file", {"a.hfa": "behavior F;\n", "x.hfa": None}, "E401", 0, 0,
         file="x.hfa"),
    case("missing-file", {}, "E401", 0, 0, file="missing.hfa", load="missing.hfa"),
    case("two-worlds", {
        "a.hfa": "world forage;\nbehavior F;\n",
        "b.hfa": "world patrol;\nbehavior G;\n",
    }, "E239", 1, 7, file="b.hfa", related=("a.hfa", 1, 7)),
]


@pytest.mark.parametrize("source, code, line, column, message, hint, related, file, load_path",
                         GRAMMAR + SEMANTICS + LAYOUTS + LIBRARY_FILES)
def test_bad_input(tmp_path: Path, source: str | bytes | dict[str, str | bytes | None], code: str,
                   line: int, column: int, message: tuple[str, ...], hint: tuple[str, ...],
                   related: tuple[str, int, int] | None, file: str, load_path: str | None) -> None:
    library = load(write(tmp_path, source, load_path))
    found = [d for d in library.diagnostics if d.code == code]
    assert found, f"no {code}; got:\n{show(library.diagnostics)}"
    main = found[0]
    assert Path(main.path).name == file
    assert (main.span.line, main.span.column) == (line, column), show(library.diagnostics)
    for part in message:
        assert part in main.message, main.message
    for part in hint:
        assert main.hint and part in main.hint, main.hint
    if related is not None:
        assert main.related, "no related note"
        note = main.related[0]
        assert (Path(note.path).name, note.span.line, note.span.column) == related
    if code.startswith("E1") and code != "E110" or code in ("E402",):
        # A text-level error stops that file: exactly one diagnostic, nothing else guessed.
        assert len(library.diagnostics) == 1, show(library.diagnostics)
    assert not library.ok if main.is_error else True


def test_every_grammar_case_is_an_error_not_a_warning() -> None:
    for param in GRAMMAR + LAYOUTS + LIBRARY_FILES:
        assert param.values[1].startswith("E"), param.id


def test_catalogue_size() -> None:
    assert len(GRAMMAR + SEMANTICS + LAYOUTS + LIBRARY_FILES) >= 45


def test_oversized_file(tmp_path: Path) -> None:
    path = tmp_path / "big.hfa"
    path.write_bytes(b"behavior F;\n// " + b"x" * MAX_FILE_BYTES + b"\n")
    library = load(path)
    assert [(d.code, d.span.line, d.span.column) for d in library.diagnostics] == [
        ("E108", 1, 1)]
    assert str(MAX_FILE_BYTES) in library.diagnostics[0].message


def test_import_cycle_and_self_import_are_fine(tmp_path: Path) -> None:
    (tmp_path / "a.hfa").write_text('import "b.hfa";\nbehavior Forward;\n')
    (tmp_path / "b.hfa").write_text('import "a.hfa";\nimport "b.hfa";\n'
                                    "hfa H { start state S: Forward; }\n")
    assert load(tmp_path / "b.hfa").diagnostics == []


def test_all_semantic_problems_in_one_pass(tmp_path: Path) -> None:
    """Build first, check after: several independent mistakes are all reported."""
    text = ("behavior Forward;\nbehavior Forward;\nhfa H {\n  start state A: Froward;\n}\n"
            "hfa G {\n  state B: Forward;\n}\n")
    library = load(write(tmp_path, text, None))
    assert [(d.code, d.span.line) for d in library.diagnostics] == [
        ("E201", 2), ("E202", 4), ("E203", 6)]


def test_pickle_file_in_a_library_folder_is_refused(tmp_path: Path) -> None:
    """BAD-INPUTS 48: a .pkl/.joblib beside the .hfa files is an error, not silently skipped."""
    import pickle as _pickle

    (tmp_path / "a.hfa").write_text("behavior Forward;\n", encoding="utf-8")
    (tmp_path / "model.joblib").write_bytes(_pickle.dumps([1, 2]))
    library = load_library(tmp_path)
    codes = [(d.code, Path(d.path).name) for d in library.errors]
    assert codes == [("E402", "model.joblib")]
    assert "data only" in library.errors[0].message
