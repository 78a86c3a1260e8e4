"""The canonical formatter: its three contracts on every .hfa file, on built-in samples covering
the whole grammar and on programs generated from the grammar itself.

Contracts: formatting is idempotent; it keeps the AST (spans aside); it keeps every comment,
verbatim and in order.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.lark import from_lark

from hitab_dsl.diagnostics import HitabError
from hitab_dsl.language import ast
from hitab_dsl.language.fmt import INDENT, call_text, expr_text, format_ast, format_text
from hitab_dsl.language.parser import ParseResult, build_parser, parse_text
from hitab_dsl.language.transformer import RESERVED_WORDS

ROOT = Path(__file__).resolve().parents[1]
FILES = sorted({*ROOT.glob("library/**/*.hfa"), *ROOT.glob("docs/**/*.hfa")})

# Every construct of grammars/hfa.lark, with comments in every kind of place and a layout no
# one would write by hand.
RICH = r'''/* Header block
   comment */
// second header line
format 1;
import "lib/base.hfa";   import "lib/other dir \"q\"\tx\n.hfa";
world arena; // the world
agent Bot;
flag done, stuck,
     lost;
target Home;
target Nearest = closest(IsBox and not raised(done));
behavior Wait;
behavior Move(Speed: float [-1.5, 2e3], To: target) once;
behavior Turn(Deg: int [0, 360], Left: bool) raises stuck, lost once raises done;
feature Seen: boolean;
feature Color: categorical {red, green,blue};
feature Dist(X: target): continuous [0.0, 1e2];
feature Raw: continuous;
feature Heading(X: target): angle;
feature Stuck = raised(stuck);
feature Untyped;
hfa Empty { }
hfa Inner(X: target, N: int) {  // opening comment
    // leading features
    features d = Dist(X), Heading(X), s = Seen(), C = Color;
    start state Go: Move(Speed = 1.5, To = X) raises done;  /* trailing block */ // and line
    state Idle: direct Wait;
    state Spin: Turn(90, true, Left = false, Deg = -3);
    any {
        // first rule comment
        raised(stuck) -> Idle;
        (d < 1 or d >= 2) and (s or not s) -> Spin;
        ((d <= 1 or d > 0) or d == 0) and ((s and s) and s) -> Go;
        not (s and s) or not (s or s) or not not s -> Go;
        d != 3 or Color in {red, blue} and true or false -> Idle; // same line
        Dist(X = Home) <= 0.000 or (((s))) -> Go;
        // last comment in any
    }
    from Idle { }
    from Go {
        Heading(X) < -0.25 -> Go; /* a */ /* b */
        Seen -> /* inside */ Idle;
    }
    from Spin learned {  // learned header
        provenance {
            // about examples
            examples 12;
            traces "a.jsonl", "b \"quoted\".jsonl";
            seed 42, -1.5e-3, fast;
            // after entries
        }
        // before tree
        if d <= 0.5 {  // split header
            -> Go samples 3;
        } else {
            if Heading(X) <= -1.25e+00 {
                -> {Go: 0.25, Idle: 0.75} samples 8;
            } else {
                -> {Spin: 1};
                // end of right
            }  // after inner split
        }
    }
    from Go learned {
        provenance { }
        -> Go;
    }
}   // after hfa

controller Boss over Bot | Other {
    feature AnyDone = any(raised(done));
    feature Far = mean(Dist(Home) > 10) within 5;
    target Pick = argmax(Seen);
    hfa Lead {
        start state A: direct Inner(X = Pick, N = 3);
    }
}
controller Nobody over Bot { }
layout Small {
    roots 1;
    agents 10;
    controllers 2;
    level 1: Boss runs Lead over 5;
    level 0: Bot runs Inner(Home, 2);
}
layout Nothing {}
/* trailing
 * block */
// end of file
'''

# The same kind of content squeezed together, comments between tokens and inside multi-line
# items, CRLF line ends and a tab.
COMPACT = (
    "behavior B;behavior C(n:int[1,9]);feature f:boolean;feature g(x:target):continuous[0,1];"
    "target T=closest(f);\r\n"
    "hfa H(x:target){features f,g(x);start state A:B;state Z:direct C(n=2);state W:B;any{f->A;}"
    "from A{ // rules of A\n not(f and g(x)<=5e1)or raised(r)->Z;/*x*/}"
    "from Z learned{provenance{k \"v\",1,w;}if g(x)<=1{->A samples 0;}else{/*e*/->{A:0.5,Z:1};}}"
    "from W learned/*to train*/;}\t// after H\n"
    "controller K over H{hfa M{state S:direct H(x=T);}}layout L{roots 1;level 0:H runs H(T);}"
)

SAMPLES = {"rich": RICH, "compact": COMPACT}


def _cases() -> list:
    cases = [pytest.param(text, id=name) for name, text in SAMPLES.items()]
    cases += [pytest.param(path.read_text(encoding="utf-8"), id=str(path.relative_to(ROOT)))
              for path in FILES]
    return cases


def _comment_texts(result: ParseResult) -> list[str]:
    assert result.ast is not None
    return [c.text for c in result.ast.comments]


def _check_contracts(text: str) -> str:
    source = parse_text(text)
    assert source.ok, source.diagnostics
    assert source.ast is not None
    formatted = format_ast(source.ast)
    again = parse_text(formatted)
    assert again.ok, (again.diagnostics, formatted)
    assert again.ast == source.ast, formatted
    assert _comment_texts(again) == _comment_texts(source), formatted
    assert again.ast is not None
    assert format_ast(again.ast) == formatted, formatted
    assert formatted.endswith("\n") and not formatted.endswith("\n\n")
    return formatted


@pytest.mark.parametrize("text", _cases())
def test_contracts_on_samples_and_library_files(text: str) -> None:
    formatted = _check_contracts(text)
    assert format_text(formatted) == formatted


def _constructs(node: object, seen: set[str]) -> None:
    """Names of the AST classes under ``node``, with the variant each one was written in."""
    if isinstance(node, tuple):
        for child in node:
            _constructs(child, seen)
        return
    if not dataclasses.is_dataclass(node):
        return
    name = type(node).__name__
    seen.add(name)
    for variant in ("kind", "operator", "single", "start", "direct", "once", "has_parentheses"):
        if hasattr(node, variant):
            seen.add(f"{name}.{variant}={getattr(node, variant)}")
    for f in dataclasses.fields(node):
        _constructs(getattr(node, f.name), seen)


def test_samples_cover_every_construct() -> None:
    seen: set[str] = set()
    for text in SAMPLES.values():
        result = parse_text(text)
        assert result.ast is not None
        _constructs(result.ast.items, seen)
    classes = {name for name, value in vars(ast).items()
               if isinstance(value, type) and dataclasses.is_dataclass(value)}
    variants = {
        *(f"ParamType.kind={k}" for k in ("target", "int", "float", "bool")),
        *(f"FeatureType.kind={k}" for k in ("boolean", "categorical", "continuous", "angle")),
        *(f"Comparison.operator={op}" for op in ("<", "<=", "==", "!=", ">=", ">")),
        *(f"CountDecl.kind={k}" for k in ("agents", "controllers")),
        *(f"{n}={b}" for n in ("Leaf.single", "StateDecl.start", "Binding.direct",
                               "BehaviorDecl.once", "Call.has_parentheses") for b in (True, False)),
    }
    assert (classes - {"Comment", "FileAst"} | variants) - seen == set()


def test_canonical_style() -> None:
    text = (
        "behavior A; behavior B;\nfeature f: boolean;\nfeature g: continuous [0, 1.50];\n"
        "hfa H { features f, g; start state S: A; state T: B;\n"
        "any { (f or g > 2) and not (f and f) -> T; } from S { } from T {f->S; g<=1e-3->T;}"
        " from S learned { provenance { n 1; } if g <= 0.50 { -> S samples 2; }"
        " else { -> {S: 0.25, T: 0.75}; } } }\n"
        "layout L { roots 1; level 0: H runs H; }\n"
    )
    assert format_text(text) == (
        "behavior A;\n"
        "behavior B;\n"
        "\n"
        "feature f: boolean;\n"
        "feature g: continuous [0, 1.50];\n"
        "\n"
        "hfa H {\n"
        "    features f, g;\n"
        "\n"
        "    start state S: A;\n"
        "    state T: B;\n"
        "\n"
        "    any {\n"
        "        (f or g > 2) and not (f and f) -> T;\n"
        "    }\n"
        "\n"
        "    from S { }\n"
        "\n"
        "    from T {\n"
        "        f -> S;\n"
        "        g <= 1e-3 -> T;\n"
        "    }\n"
        "\n"
        "    from S learned {\n"
        "        provenance {\n"
        "            n 1;\n"
        "        }\n"
        "        if g <= 0.50 {\n"
        "            -> S samples 2;\n"
        "        } else {\n"
        "            -> {S: 0.25, T: 0.75};\n"
        "        }\n"
        "    }\n"
        "}\n"
        "\n"
        "layout L {\n"
        "    roots 1;\n"
        "    level 0: H runs H;\n"
        "}\n"
    )
    assert INDENT == "    "


def test_comments_keep_their_places() -> None:
    text = (
        "// before A\nbehavior A; // after A\n"
        "hfa H { // header\n  state S: A;\n  from S {\n    // before rule\n    x -> S; /* r */\n"
        "    // last in block\n  }\n} // closing\n// end\n"
    )
    assert format_text(text) == (
        "// before A\n"
        "behavior A;  // after A\n"
        "\n"
        "hfa H {  // header\n"
        "    state S: A;\n"
        "\n"
        "    from S {\n"
        "        // before rule\n"
        "        x -> S;  /* r */\n"
        "        // last in block\n"
        "    }\n"
        "}  // closing\n"
        "\n"
        "// end\n"
    )


def test_comment_inside_an_item_moves_to_its_line_end() -> None:
    text = "hfa H {\n  state S: A;\n  from S {\n    a and // why\n    b -> S;\n  }\n}\n"
    assert "        a and b -> S;  // why\n" in format_text(text)


def test_line_comment_then_more_comments_on_one_line() -> None:
    # Nothing can follow a // comment on its line, so the comments after it go to the next line.
    text = "behavior A /* one */; // two\n/* three */ behavior B;\n"
    formatted = format_text(text)
    assert formatted == "behavior A;  /* one */ // two\n/* three */\nbehavior B;\n"
    assert format_text(formatted) == formatted


def test_expressions_use_minimal_parentheses() -> None:
    def condition(text: str) -> str:
        result = parse_text(f"hfa H {{ state S: A; from S {{ {text} -> S; }} }}")
        assert result.ok and result.ast is not None
        rules = result.ast.items[0].items[1].rules  # type: ignore[union-attr]
        return expr_text(rules[0].condition)

    assert condition("((a)) and (b or c)") == "a and (b or c)"
    assert condition("(a and b) or c") == "a and b or c"
    assert condition("(a or b) or c") == "(a or b) or c"
    assert condition("a and (b and c)") == "a and (b and c)"
    assert condition("not (a) and not (b or c)") == "not a and not (b or c)"
    assert condition("not (not a)") == "not not a"
    assert condition("f(1, k = -2.50) in {x,y}") == "f(1, k = -2.50) in {x, y}"
    assert condition("f() != true") == "f() != true"


def test_call_text() -> None:
    result = parse_text("hfa H { state S: direct Go(X = T, 3, n); }")
    assert result.ast is not None
    state = result.ast.items[0].items[0]  # type: ignore[union-attr]
    assert call_text(state.binding.call) == "Go(X = T, 3, n)"


def test_numbers_and_strings_are_kept_exactly() -> None:
    text = 'import "a\\"b\\tc\\nd";\n\nfeature f: continuous [-0.0, 1.000e+02];\n'
    assert format_text(text) == text


def test_nodes_built_by_a_program_take_no_comments() -> None:
    """A learned block made by training has no spans; the file's comments stay around it."""
    source = parse_text(RICH)
    assert source.ast is not None
    one = ast.NumberValue("1", 1.0)
    learned = ast.LearnedBlock(
        ast.Name("Spin"),
        (ast.ProvenanceEntry(ast.Name("examples"), (ast.NumberValue("3", 3.0),)),),
        ast.Split(ast.Call(ast.Name("d")), ast.NumberValue("0.25", 0.25),
                  ast.Leaf((ast.Probability(ast.Name("Go"), one),), single=True),
                  ast.Leaf((ast.Probability(ast.Name("Idle"), one),), samples=4)),
    )
    items = list(source.ast.items)
    index = next(i for i, item in enumerate(items)
                 if isinstance(item, ast.HfaDecl) and item.name.text == "Inner")
    inner = items[index]
    assert isinstance(inner, ast.HfaDecl)
    hfa_items = [learned if isinstance(i, ast.LearnedBlock) and i.state.text == "Spin" else i
                 for i in inner.items]
    items[index] = dataclasses.replace(inner, items=tuple(hfa_items))
    trained = ast.FileAst(tuple(items), source.ast.comments)
    formatted = format_ast(trained)
    assert "        if d <= 0.25 {\n            -> Go;\n" in formatted
    again = parse_text(formatted)
    assert again.ast == trained
    assert _comment_texts(again) == _comment_texts(source)
    assert format_text(formatted) == formatted


def test_format_text_refuses_broken_text() -> None:
    with pytest.raises(HitabError) as error:
        format_text("hfa H {", "broken.hfa")
    assert error.value.diagnostics[0].code == "E104"
    with pytest.raises(HitabError):
        format_text("behavior state;")  # a reserved word as a name


# ---- programs generated from the grammar ----------------------------------------------------

_NAMES = st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,8}", fullmatch=True).filter(
    lambda s: s not in RESERVED_WORDS)
_TEXT = st.characters(blacklist_categories=("Cc", "Cs"))  # what strings and comments may hold
_SPACE = st.sampled_from([" ", "  ", "\n", "\t", "\n\n    "])


def _token(strategy: st.SearchStrategy[str]) -> st.SearchStrategy[str]:
    """The generator joins tokens with nothing between them: give each a space before it."""
    return st.tuples(_SPACE, strategy).map("".join)


def _programs(start: str) -> st.SearchStrategy[str]:
    """Text derived from the grammar rule ``start``, every terminal drawn as lexable source."""
    parser = build_parser()
    terminals: dict[str, st.SearchStrategy[str]] = {
        t.name: _token(st.just(t.pattern.value))
        for t in parser.terminals if t.pattern.type == "str"
    }
    escapes = st.sampled_from(["\\\"", "\\n", "\\t", "\\\\"])
    string_body = st.lists(_TEXT.filter(lambda c: c not in '"\\\n') | escapes, max_size=6)
    terminals.update({
        "NAME": _token(_NAMES),
        "SIGNED_NUMBER": _token(st.from_regex(
            r"-?[0-9]{1,3}(\.[0-9]{1,3})?([eE][+-]?[0-9]{1,2})?", fullmatch=True)),
        "INT": _token(st.from_regex(r"[0-9]{1,3}", fullmatch=True)),
        "STRING": _token(string_body.map(lambda parts: '"' + "".join(parts) + '"')),
        "COMPARE": _token(st.sampled_from(["<=", ">=", "==", "!=", "<", ">"])),
        "COUNT_KIND": _token(st.sampled_from(["agents", "controllers"])),
        "WS": _SPACE,
        "LINE_COMMENT": st.text(_TEXT, max_size=10).map(lambda s: " //" + s + "\n"),
        "BLOCK_COMMENT": st.text(_TEXT | st.just("\n"), max_size=10)
        .filter(lambda s: "*/" not in s)
        .map(lambda s: " /*" + s + "*/"),
    })
    used, rules, ignored = parser.grammar.compile([start], ())
    names = {t.name for t in used} | set(ignored)
    names |= {s.name for rule in rules for s in rule.expansion if s.is_term}
    explicit = {name: strategy for name, strategy in terminals.items() if name in names}
    return from_lark(parser, start=start, explicit=explicit)


# Whole files, and files of one HFA or controller so that rules and learned trees come up often.
PROGRAMS = st.one_of(
    _programs("start"),
    _programs("hfa_decl"),
    _programs("controller_decl"),
    _programs("learned_block").map(lambda block: f"hfa H {{{block}\n}}"),
)


@settings(max_examples=100, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much,
                                 HealthCheck.data_too_large])
@given(PROGRAMS)
def test_generated_programs_round_trip(text: str) -> None:
    source = parse_text(text)
    assume(source.ok)  # reserved words as names (E105), overflowing numbers (E110), empty files
    _check_contracts(text)


_COMMENTS = st.sampled_from(
    [" /* c */ ", "// c\n", "\n// c\n", " /* a\n b */ ", "\n/* a */ // b\n", "/**/"])


_TOKEN = re.compile(r'"([^"\\\n]|\\.)*"|//[^\n]*|/\*(.|\n)*?\*/'
                    r"|-?[0-9]+(\.[0-9]+)?([eE][+-]?[0-9]+)?|[A-Za-z_][A-Za-z0-9_]*|->|[<>=!]=|\S")


def _token_ends(text: str) -> list[int]:
    """Where a comment can go: after any token, except inside a ``//`` comment's line."""
    return sorted({m.end() for m in _TOKEN.finditer(text) if not m.group().startswith("//")})


@settings(max_examples=50, deadline=None)
@given(st.sampled_from(sorted(SAMPLES)), st.data())
def test_comments_anywhere_in_samples(name: str, data: st.DataObject) -> None:
    """Comments between any two tokens of a sample survive, in order, and settle in one pass."""
    text = SAMPLES[name].replace("\r\n", "\n")
    ends = _token_ends(text)
    places = data.draw(st.lists(st.tuples(st.sampled_from(ends), _COMMENTS), max_size=8))
    for offset, comment in sorted(places, reverse=True):
        text = text[:offset] + comment + text[offset:]
    _check_contracts(text)


def test_shipped_library_is_canonically_formatted() -> None:
    """`hitab fmt --check library/` passes: what we ship is what fmt would write."""
    from hitab_dsl.cli.main import main

    root = Path(__file__).resolve().parents[1]
    assert main(["fmt", "--check", str(root / "library")]) == 0
