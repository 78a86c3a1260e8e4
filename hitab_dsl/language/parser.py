"""Text -> typed AST, with every text-level mistake turned into a located, hinted diagnostic.

The stages: bytes are decoded (invalid UTF-8 is reported by byte offset), a BOM and CRLF are
accepted, control and non-ASCII characters outside strings and comments are reported, nesting
and size limits are checked, then the LALR parser (built once per process, strict mode) and
:class:`~hitab_dsl.language.transformer.AstBuilder` run. A syntax error stops the parse of that
file (LALR has no reliable recovery); semantic checks in :mod:`hitab_dsl.model` report all.
"""

from __future__ import annotations

import errno
import functools
import gc
import hashlib
import os
import re
import threading
import unicodedata
from dataclasses import dataclass
from typing import Any, Iterator
from pathlib import Path

from lark import __version__ as lark_version
from lark import Lark, Token, UnexpectedCharacters, UnexpectedEOF, UnexpectedInput, UnexpectedToken

from hitab_dsl.diagnostics import Diagnostic, Related, Span
from hitab_dsl.reading import (InputTooLarge, UnreadableInput, own_source, package_text,
                               read_capped)
from hitab_dsl.language import ast
from hitab_dsl.language.transformer import RESERVED_WORDS, AstBuilder, callbacks

MAX_FILE_BYTES = 8 * 1024 * 1024
"""Larger .hfa files are refused before parsing (E108)."""

MAX_NESTING = 64
"""Deepest allowed nesting of ``{}`` and ``()`` (E107): deep enough for any learned tree a
demonstration produces, shallow enough that no later stage can hit Python's recursion limit."""

_BLOCK_KEYWORDS = ("hfa", "controller", "layout", "from", "any", "if", "else", "provenance")

# Letters that look like ASCII ones; the common cause of "the name is right but not found".
_CONFUSABLES = {
    "\u0430": "a", "\u0435": "e", "\u043e": "o", "\u0440": "p", "\u0441": "c", "\u0443": "y",
    "\u0445": "x", "\u0410": "A", "\u0412": "B", "\u0415": "E", "\u041a": "K", "\u041c": "M",
    "\u041d": "H", "\u041e": "O", "\u0420": "P", "\u0421": "C", "\u0422": "T", "\u0425": "X",
    "\u03bf": "o", "\u039f": "O", "\u0391": "A", "\u0392": "B", "\u0395": "E", "\u0397": "H",
    "\u0399": "I", "\u039a": "K", "\u039c": "M", "\u039d": "N", "\u03a1": "P", "\u03a4": "T",
    "\u03a7": "X", "\u0131": "i", "\u2010": "-", "\u2212": "-", "\u201c": '"', "\u201d": '"',
    "\u00a0": " ",
}


def _grammar_path() -> Path:
    """``hitab_dsl/grammars/hfa.lark`` in a wheel; ``grammars/hfa.lark`` in a checkout."""
    here = Path(__file__).resolve()
    shipped = here.parents[1] / "grammars" / "hfa.lark"
    return shipped if shipped.is_file() else here.parents[2] / "grammars" / "hfa.lark"


def grammar_text() -> str:
    """The grammar shipped in the wheel (``hitab_dsl/grammars``) or, in a checkout, ``grammars/``."""
    path = _grammar_path()
    if path.is_file():
        return own_source(path).decode("utf-8")
    return package_text("grammars/hfa.lark")  # an unusual install (a zip): the import system


def grammar_sha256() -> str:
    return hashlib.sha256(grammar_text().encode("utf-8")).hexdigest()


@functools.lru_cache(maxsize=1)
def build_parser() -> Lark:
    """An LALR parser built from the grammar text, for reporting and tools: the grammar must
    build in strict mode, which makes any conflict an error. Parsing uses the same tables
    (:func:`_building_parser`)."""
    return _build(None)


@functools.lru_cache(maxsize=1)
def _building_parser() -> tuple[Lark, AstBuilder]:
    """The one parser of the process, which builds the AST while it parses (no parse tree; see
    transformer.py). Loaded from the generated tables (parse_tables.py) when they were made
    from this grammar by this lark version; otherwise built from the grammar."""
    builder = AstBuilder()
    options = dict(transformer=callbacks(builder), lexer_callbacks=_COMMENT_CALLBACKS)
    tables = _current_tables()
    if tables is not None:
        return Lark._load_from_dict(tables.DATA, tables.MEMO, **options), builder
    return Lark(grammar_text(), **_TABLE_OPTIONS, **options), builder


@functools.lru_cache(maxsize=1)
def _lexer_for(parser: Lark) -> "_Lexer | None":
    return _Lexer.build(parser)


def _current_tables():  # type: ignore[no-untyped-def]
    try:
        from hitab_dsl.language import parse_tables
    except ImportError:
        return None
    if parse_tables.LARK_VERSION != lark_version or parse_tables.GRAMMAR_SHA256 != grammar_sha256():
        return None
    return parse_tables


_TABLE_OPTIONS = dict(parser="lalr", lexer="contextual", strict=True, propagate_positions=False,
                      keep_all_tokens=True, maybe_placeholders=False)
"""How the parse tables are built (the transformer and the comment callbacks are given when
they are loaded: they are code, not data)."""


def tables_source() -> str:
    """The text of parse_tables.py for the current grammar and lark (tools/make_parser_tables.py
    writes it): literals only, reproducible byte for byte."""
    import pprint

    from lark.grammar import Rule
    from lark.lexer import TerminalDef

    parser = Lark(grammar_text(), **_TABLE_OPTIONS)
    data, memo = parser.memo_serialize([TerminalDef, Rule])
    data["parser"]["parser"] = _canonical_table(data["parser"]["parser"])
    return (
        '"""The LALR tables of grammars/hfa.lark, as data. Generated by tools/make_parser_tables.py;\n'
        'do not edit. Used only while GRAMMAR_SHA256 and LARK_VERSION match (parser.py)."""\n\n'
        "# fmt: off\n"
        f"GRAMMAR_SHA256 = {grammar_sha256()!r}\n"
        f"LARK_VERSION = {lark_version!r}\n"
        f"DATA = {pprint.pformat(data, width=100, sort_dicts=False)}\n"
        f"MEMO = {pprint.pformat(memo, width=100, sort_dicts=False)}\n")


def _canonical_table(table: dict) -> dict:  # type: ignore[type-arg]
    """The serialized LALR table with its symbols numbered by name and its states in the order
    a breadth-first walk from the start state meets them (shifts in symbol order). lark numbers
    both in the iteration order of sets of objects hashed by identity, which changes from run
    to run; renumbered, the same grammar gives the same text."""
    names = table["tokens"]
    symbol = {old: new for new, (old, _) in enumerate(sorted(names.items(), key=lambda t: t[1]))}
    states = table["states"]
    order: dict[int, int] = {}
    queue = [state for _, state in sorted(table["start_states"].items())]
    while queue:
        state = queue.pop(0)
        if state in order:
            continue
        order[state] = len(order)
        for token, (action, argument) in sorted(states[state].items(), key=lambda t: symbol[t[0]]):
            if action == 0 and argument not in order:  # a shift (or a goto): another state
                queue.append(argument)
    missing = set(states) - set(order)
    if missing:  # cannot happen in an LALR automaton; never write a table that loses states
        raise RuntimeError(f"LALR states not reachable from the start: {sorted(missing)}")
    renumbered = {}
    for old in sorted(order, key=order.__getitem__):
        actions = sorted(states[old].items(), key=lambda t: symbol[t[0]])
        renumbered[order[old]] = {symbol[token]: (action, order[argument] if action == 0
                                                  else argument)
                                  for token, (action, argument) in actions}
    return {"tokens": {new: names[old] for old, new in sorted(symbol.items(), key=lambda t: t[1])},
            "states": renumbered,
            "start_states": {k: order[v] for k, v in sorted(table["start_states"].items())},
            "end_states": {k: order[v] for k, v in sorted(table["end_states"].items())}}


def _build(builder: AstBuilder | None) -> Lark:
    return Lark(
        grammar_text(),
        parser="lalr",
        lexer="contextual",
        strict=True,
        propagate_positions=builder is None,
        keep_all_tokens=builder is not None,
        maybe_placeholders=builder is None,
        transformer=callbacks(builder) if builder is not None else None,
        lexer_callbacks=_COMMENT_CALLBACKS,
    )


_comment_sink = threading.local()
_parse_lock = threading.Lock()


def _keep_comment(token: Token) -> Token:
    sink = getattr(_comment_sink, "items", None)
    if sink is not None:
        sink.append(ast.Comment(str(token), Span(token.line, token.column, token.end_line,
                                                 token.end_column)))
    return token


_COMMENT_CALLBACKS = {"LINE_COMMENT": _keep_comment, "BLOCK_COMMENT": _keep_comment}


@dataclass(frozen=True)
class ParseResult:
    path: str
    text: str  # decoded and normalized; what spans point into
    ast: ast.FileAst | None
    diagnostics: tuple[Diagnostic, ...]

    @property
    def ok(self) -> bool:
        return self.ast is not None and not any(d.is_error for d in self.diagnostics)


def parse_file(path: str | Path, *, text: str | None = None) -> ParseResult:
    """Parse the file at ``path``; ``text``, when given, is parsed instead of what the file
    holds (a file about to be written, checked before it is). Only regular files are read
    (:func:`hitab_dsl.reading.read_capped`): a FIFO, a device or a symlink loop is E401, never
    a hang or a traceback."""
    display = str(path)
    if text is not None:
        size = len(text.encode("utf-8"))
        if size > MAX_FILE_BYTES:  # the limit a file on disk would meet
            return _failed(display, "", _diag(
                "E108", f"file would be {size} bytes; .hfa files may be at most "
                f"{MAX_FILE_BYTES} bytes", display, Span(1, 1, 1, 1),
                "split the library into several files"))
        return parse_text(text, display)
    try:
        data = read_capped(path, MAX_FILE_BYTES)
    except InputTooLarge as error:
        return _failed(display, "", _diag(
            "E108", f"file is {error.size} bytes; .hfa files may be at most {MAX_FILE_BYTES} "
            "bytes", display, Span(1, 1, 1, 1), "split the library into several files"))
    except UnreadableInput as error:
        if error.errno == errno.EISDIR:
            return _failed(display, "", _diag("E401", "expected a .hfa file, found a directory",
                                              display, hint="pass the directory as a library"))
        return _failed(display, "", _diag(
            "E401", f"cannot read file: it {error.reason}", display,
            hint="a .hfa file must be a regular file"))
    except OSError as error:
        if isinstance(error, FileNotFoundError) and os.path.islink(path):
            return _failed(display, "", _diag(
                "E401", f"cannot read file: it is a symlink to `{os.readlink(path)}`, which "
                "does not exist", display, hint="remove the link, or restore what it points to"))
        return _failed(display, "", _diag(
            "E401", f"cannot read file: {error.strerror or error}", display,
            hint="check the path and its permissions"))
    return parse_bytes(data, display)


def parse_bytes(data: bytes, path: str = "<text>") -> ParseResult:
    if len(data) > MAX_FILE_BYTES:
        return _failed(path, "", _diag(
            "E108", f"file is {len(data)} bytes; .hfa files may be at most {MAX_FILE_BYTES} bytes",
            path, Span(1, 1, 1, 1), "split the library into several files"))
    unsafe = _unsafe_format(data)
    if unsafe:
        return _failed(path, "", _diag("E402", f"unsafe format: {unsafe}; libraries are data only",
                                       path, Span(1, 1, 1, 1),
                                       "rewrite it as .hfa text; nothing in a library is ever "
                                       "unpickled or executed"))
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as error:
        # Normalized like the text itself, so a BOM or CR line ends do not shift the position.
        before = _normalize(data[: error.start].decode("utf-8", errors="replace"))
        line = before.count("\n") + 1
        column = len(before) - (before.rfind("\n") + 1) + 1
        return _failed(path, "", _diag(
            "E101", f"invalid UTF-8 at byte offset {error.start} (byte 0x{data[error.start]:02x})",
            path, Span(line, column, line, column + 1), "save the file as UTF-8"))
    return parse_text(text, path)


def parse_text(text: str, path: str = "<text>") -> ParseResult:
    text = _normalize(text)
    problem = _scan_characters(text, path) or _scan_nesting(text, path)
    if problem:
        return _failed(path, text, problem)
    if not text.strip() or not _has_code(text):
        return _failed(path, text, _diag("E109", "file is empty: nothing to compile", path,
                                         Span(1, 1, 1, 1),
                                         "declare a behavior, feature, hfa, controller or layout"))
    parser, builder = _building_parser()
    with _parse_lock:
        _comment_sink.items = []
        builder.problems = []
        # The parse allocates one object per token and rule and frees none until the end, so
        # the cyclic garbage collector would only rescan a growing heap: pause it meanwhile.
        collecting = gc.isenabled()
        gc.disable()
        try:
            lexer = _lexer_for(parser)
            file_ast = lexer.parse(parser, text) if lexer is not None else parser.parse(text)
        except UnexpectedInput as error:
            first = _syntax_diagnostic(error, text, path)
            later = _later_syntax_errors(parser, lexer, text, path, error)
            return ParseResult(path, text, None, (first, *later))
        finally:
            if collecting:
                gc.enable()
            comments = tuple(_comment_sink.items)
            _comment_sink.items = None
        problems = list(builder.problems)
    file_ast = ast.FileAst(file_ast.items, comments)
    diagnostics = tuple(_diag(code, message, path, span, hint)
                        for code, message, span, hint in problems)
    return ParseResult(path, text, file_ast, diagnostics)


#: Syntax errors reported for one file after its first (each found by parsing on from the next
#: top-level declaration); more are not looked for.
MAX_LATER_SYNTAX_ERRORS = 20
#: Where parsing can start again after a syntax error: a top-level declaration's keyword at the
#: start of a line (column 1, as every declaration of the shipped libraries is written).
_DECLARATION_START = re.compile(r"(?m)^(?:format|import|world|agent|flag|target|behavior|"
                                r"feature|hfa|controller|layout)\b")


def _error_offset(error: UnexpectedInput, text: str) -> int:
    if isinstance(error, UnexpectedCharacters):
        return error.pos_in_stream
    token = getattr(error, "token", None)
    if isinstance(error, UnexpectedEOF) or token is None or token.type == "$END":
        return len(text)
    return token.start_pos


def _later_syntax_errors(parser: Lark, lexer: "_Lexer | None", text: str, path: str,
                         error: UnexpectedInput) -> list[Diagnostic]:
    """The file's other syntax errors, after the first: parsing starts again at the next
    top-level declaration after each error (the text before it blanked, so places stay put),
    until the rest parses or MAX_LATER_SYNTAX_ERRORS are found. Only syntax errors: the file
    did not parse, so its names stay unknown to the checks after parsing."""
    blanked = _STRING_OR_COMMENT.sub(lambda m: re.sub(r"[^\n]", " ", m.group()), text)
    starts = [m.start() for m in _DECLARATION_START.finditer(blanked)]
    found: list[Diagnostic] = []
    restart = 0
    while len(found) < MAX_LATER_SYNTAX_ERRORS:
        at = _error_offset(error, text)
        line_start = text.rfind("\n", 0, at) + 1
        # The next declaration after the error's line, or the error's own token when it is
        # a declaration's keyword (the one before it was left open).
        following = [s for s in starts if s > restart and (s > line_start or s == at)]
        if not following:
            break
        restart = following[0]
        rest = re.sub(r"[^\n]", " ", text[:restart]) + text[restart:]
        try:
            if lexer is not None:
                lexer.parse(parser, rest)
            else:
                parser.parse(rest)
            break
        except UnexpectedInput as again:
            error = again
            found.append(_syntax_diagnostic(again, rest, path))
    return found


# ---- the lexer -------------------------------------------------------------------------------


class _Lexer:
    """The grammar's terminals matched by one regular expression per token, then typed by the
    parser's state: lark's contextual lexer, for this grammar, in about half the time.

    Contextual lexing decides what lark's per-state scanners decide: a word is a keyword when
    the state accepts that keyword, else a NAME when it accepts a name (``state`` is a name
    after ``hfa``); digits are an INT where one is accepted, else a SIGNED_NUMBER; otherwise
    the word or number keeps the type lark's global lexer would give it, and the parser reports
    the unexpected token as lark would. Built from the parser's terminals, and only when every
    terminal is one of the kinds below (:meth:`build` returns None otherwise: lark's own lexer
    is used then, so a grammar change can cost speed, never correctness).
    """

    _TOKEN = re.compile(
        r"(?P<ws>[ \t\n]+)|(?P<line_comment>//[^\n]*)|(?P<block_comment>/\*(?:.|\n)*?\*/)"
        r"|(?P<word>[A-Za-z_][A-Za-z0-9_]*)|(?P<op><=|>=|==|!=|->|[<>(),:;=\[\]{}|])"
        r"|(?P<number>-?[0-9]+(?:\.[0-9]+)?(?:[eE][+-]?[0-9]+)?)"
        r'|(?P<string>"(?:[^"\\\n]|\\[nt"\\])*")')
    #: The grammar's terminals the expression above stands for, by their patterns.
    _REGEX_TERMINALS = {  # as lark holds them (escapes resolved: "\n" is a newline)
        "NAME": "[A-Za-z_][A-Za-z0-9_]*", "INT": "[0-9]+",
        "SIGNED_NUMBER": "-?[0-9]+(\\.[0-9]+)?([eE][+-]?[0-9]+)?",
        "STRING": '"([^"\\\\\n]|\\\\[nt"\\\\])*"', "COMPARE": "(?:<=|>=|==|!=|<|>)",
        "COUNT_KIND": "(?:controllers|agents)", "WS": "[ \t\n]+",
        "LINE_COMMENT": "\\/\\/[^\n]*", "BLOCK_COMMENT": "\\/\\*(.|\n)*?\\*\\/"}
    _OPERATORS = frozenset("( ) , -> : ; = [ ] { } |".split())

    def __init__(self, keywords: dict[str, str], operators: dict[str, str]):
        self.keywords, self.operators = keywords, operators

    @classmethod
    def build(cls, parser: Lark) -> "_Lexer | None":
        keywords: dict[str, str] = {"agents": "COUNT_KIND", "controllers": "COUNT_KIND"}
        operators = {op: "COMPARE" for op in ("<=", ">=", "==", "!=", "<", ">")}
        for terminal in parser.terminals:
            pattern = terminal.pattern
            if pattern.type == "re":
                if cls._REGEX_TERMINALS.get(terminal.name) != pattern.value:
                    return None
            elif re.fullmatch(r"[a-z]+", pattern.value):
                keywords[pattern.value] = terminal.name
            elif pattern.value in cls._OPERATORS:
                operators[pattern.value] = terminal.name
            else:
                return None
        return cls(keywords, operators)

    def parse(self, parser: Lark, text: str) -> Any:
        """What ``parser.parse(text)`` returns, and the same exceptions."""
        return parser.parser.parser.parse(_LexerRun(self, text), "start")


class _LexerRun:
    """One text being lexed; lark's LALR driver calls :meth:`lex` with its parser state."""

    def __init__(self, lexer: _Lexer, text: str):
        self.lexer, self.text = lexer, text

    def lex(self, parser_state: Any) -> Iterator[Token]:
        text, keywords, operators = self.text, self.lexer.keywords, self.lexer.operators
        states, stack = parser_state.parse_conf.states, parser_state.state_stack
        match = _Lexer._TOKEN.match
        pos, end_of_text, line, line_start = 0, len(text), 1, 0
        while pos < end_of_text:
            found = match(text, pos)
            if found is None:
                raise UnexpectedCharacters(text, pos, line, pos - line_start + 1,
                                           allowed={t for t in states[stack[-1]] if t.isupper()})
            kind, value, end = found.lastgroup, found.group(), found.end()
            column = pos - line_start + 1
            if kind == "ws" or kind == "line_comment" or kind == "block_comment":
                newlines = value.count("\n")
                if kind != "ws":
                    last = pos + value.rfind("\n") + 1 if newlines else line_start
                    _keep_comment(Token(kind.upper(), value, pos, line, column, line + newlines,
                                        end - last + 1, end))
                if newlines:
                    line, line_start = line + newlines, pos + value.rfind("\n") + 1
                pos = end
                continue
            accepted = states[stack[-1]]
            if kind == "word":
                keyword = keywords.get(value)
                if keyword is not None and keyword in accepted:
                    kind = keyword
                elif "NAME" in accepted:
                    kind = "NAME"
                else:  # unexpected either way: typed as lark's global lexer types it
                    kind = keyword or "NAME"
            elif kind == "op":
                kind = operators[value]
            elif kind == "number":
                kind = "INT" if "INT" in accepted and value.isdigit() else "SIGNED_NUMBER"
            else:
                kind = "STRING"
            yield Token(kind, value, pos, line, column, line, column + len(value), end)
            pos = end


# ---- before parsing --------------------------------------------------------------------------


def _normalize(text: str) -> str:
    if text.startswith("\ufeff"):
        text = text[1:]
    # CRLF line ends become LF; a lone CR is not a line end (docs/language.md) and stays, for
    # _scan_characters to report (E102).
    return text.replace("\r\n", "\n")


_STRING_OR_COMMENT = re.compile(r'"([^"\\\n]|\\.)*"|//[^\n]*|/\*(.|\n)*?\*/')
_SUSPECT = re.compile(r"[^\x20-\x7e\t\n]")


def _scan_characters(text: str, path: str) -> Diagnostic | None:
    """Control characters anywhere; non-ASCII outside strings and comments."""
    for match in _SUSPECT.finditer(text):
        ch = match.group()
        code = ord(ch)
        if code < 0x20 or code == 0x7F or 0x80 <= code < 0xA0:
            span = _span_at(text, match.start())
            if ch == "\r":
                return _diag("E102", "carriage return (U+000D) not followed by a newline: a "
                             "lone CR is not a line end", path, span,
                             "save the file with LF or CRLF line ends")
            label = "NUL byte" if code == 0 else f"control character U+{code:04X}"
            return _diag("E102", f"{label} in source", path, span,
                         "remove it; only tabs and newlines are allowed as control characters")
    # Non-ASCII is fine inside strings and comments: blank those out, then look again.
    blanked = _STRING_OR_COMMENT.sub(lambda m: re.sub(r"[^\n]", " ", m.group()), text)
    match = _SUSPECT.search(blanked)
    if match is None:
        return None
    ch = match.group()
    span = _span_at(text, match.start())
    name = unicodedata.name(ch, "unnamed character")
    looks = _CONFUSABLES.get(ch)
    if looks is not None:
        return _diag("E103", f"character U+{ord(ch):04X} {name} looks like `{looks}` but is not ASCII",
                     path, span, f"retype it as `{looks}`; names are ASCII letters, digits and _")
    return _diag("E103", f"non-ASCII character U+{ord(ch):04X} {name} outside a string or comment",
                 path, span, "names are ASCII letters, digits and _; put other text in comments")


def _scan_nesting(text: str, path: str) -> Diagnostic | None:
    blanked = _STRING_OR_COMMENT.sub(lambda m: re.sub(r"[^\n]", " ", m.group()), text)
    # Each `not` nests the AST one level too (`not not not x`), without any bracket: a run of
    # them counts toward the limit, and stays open inside the `(...)` that follows it.
    frames: list[int] = []  # per open bracket: 1 + the `not`s written just before it
    depth = run = 0
    for match in re.finditer(r"[{}()]|[A-Za-z_][A-Za-z0-9_]*", blanked):
        token = match.group()
        if token in ("{", "("):
            frames.append(run + 1)
            depth += run + 1
            run = 0
        elif token in ("}", ")"):
            depth -= frames.pop() if frames else 0
            run = 0
        elif token == "not":
            run += 1
        else:
            run = 0
        if depth + run > MAX_NESTING:
            what = "braces and parentheses" if run == 0 else "braces, parentheses and `not`"
            return _diag("E107", f"nesting deeper than {MAX_NESTING} levels of {what}", path,
                         _span_at(text, match.start()),
                         "flatten the condition or tree; the limit is documented in "
                         "docs/language.md")
    return None


def _has_code(text: str) -> bool:
    return bool(_STRING_OR_COMMENT.sub("", text).strip()) or '"' in text


# ---- syntax errors ---------------------------------------------------------------------------


def _syntax_diagnostic(error: UnexpectedInput, text: str, path: str) -> Diagnostic:
    line, column = error.line, error.column
    if line is None or line < 0:  # end of input
        line, column = _end_position(text)
    span = Span(line, column, line, column + 1)
    if isinstance(error, UnexpectedCharacters):
        return _unexpected_character(error, text, path, span)
    token = getattr(error, "token", None)
    expected = sorted(_literal_names(getattr(error, "expected", set()) or set()))
    if isinstance(error, UnexpectedEOF) or (token is not None and token.type == "$END"):
        opened = _open_blocks(text, len(text))
        if opened:
            keyword, name, open_line = opened[-1]
            what = f"{keyword} `{name}`" if name else f"`{keyword}` block"
            return _diag("E104", f"file ended inside {what} opened at line {open_line}", path,
                         span, "add the missing `}`" + _expected_hint(expected))
        return _diag("E104", "file ended unexpectedly", path, span,
                     _expected_hint(expected, first=True) or None)
    assert isinstance(error, UnexpectedToken)
    found = str(token)
    span = Span(token.line, token.column, token.end_line or token.line,
                token.end_column or token.column + 1)
    if token.type == "NAME" and found in RESERVED_WORDS:
        pass
    elif token.type == "SIGNED_NUMBER" and re.match(r"[0-9]+[A-Za-z_]", text[_offset(text, span):]):
        return _diag("E106", "names cannot start with a digit", path, span,
                     "start the name with a letter or _")
    if (token.type == "NAME" and _NON_FINITE.fullmatch(found)
            and "SIGNED_NUMBER" in (error.expected or set())):
        return _diag("E110", f"`{found}` is not a number in .hfa files", path, span,
                     "write a finite number")
    # A keyword where an identifier belongs: misspelled keywords and reserved words as names.
    keywords = {e for e in expected if e.strip("'").isalpha()}
    hint = None
    if token.type == "NAME":
        from hitab_dsl.diagnostics import did_you_mean
        hint = did_you_mean(found, [k.strip("'") for k in keywords])
        if hint:
            return _diag("E111", f"unknown keyword `{found}`", path, span, hint)
    if token.type != "NAME" and found in RESERVED_WORDS and "NAME" in (error.expected or set()):
        return _diag("E105", f"`{found}` is a reserved word and cannot be used as a name", path,
                     span, "choose another name")
    message = f"unexpected {_describe(token)}"
    if expected:
        message += "; expected " + _join_expected(expected)
    related: list[Related] = []
    opened = _open_blocks(text, _offset(text, span))
    if opened and "'}'" in expected and token.type in _BLOCK_START_TOKENS:
        keyword, name, open_line = opened[-1]
        what = f"{keyword} `{name}`" if name else f"`{keyword}` block"
        hint = f"you probably made a nesting mistake: {what} opened at line {open_line} is not closed"
        related.append(Related(path, Span(open_line, 1, open_line, 1), f"{what} opened here"))
    return _diag("E100", message, path, span, hint, related)


_NON_FINITE = re.compile(r"-?(nan|inf|infinity)\b", re.IGNORECASE)
"""``nan``/``inf`` written where a number belongs (E110); they lex as names, or ``-`` + a name."""

_BLOCK_START_TOKENS = {"HFA", "CONTROLLER", "LAYOUT", "BEHAVIOR", "FEATURE", "TARGET", "IMPORT",
                       "WORLD", "AGENT", "FLAG"}


def _unexpected_character(error: UnexpectedCharacters, text: str, path: str,
                          span: Span) -> Diagnostic:
    offset = error.pos_in_stream
    ch = text[offset] if offset < len(text) else ""
    rest = text[offset:]
    if ch == '"':
        return _diag("E112", "unterminated string", path, span,
                     "close the string with `\"` on the same line")
    if rest.startswith("/*"):
        return _diag("E113", "unterminated comment", path, span, "close the comment with `*/`")
    if re.match(r"[0-9]+[A-Za-z_]", rest):
        return _diag("E106", "names cannot start with a digit", path, span,
                     "start the name with a letter or _")
    word = re.match(r"[A-Za-z0-9_]*", text[max(0, offset - 40): offset][::-1])
    if ch in "-.$@!?'`" and word and word.group():
        return _diag("E106", f"`{ch}` cannot appear in a name", path, span,
                     "names are letters, digits and _ (write `closest_attached` or "
                     "`ClosestAttached`)")
    if _NON_FINITE.match(rest):
        return _diag("E110", "`nan` and `inf` are not numbers in .hfa files", path, span,
                     "write a finite number")
    expected = sorted(_literal_names(error.allowed or set()))
    message = f"unexpected character `{ch}`"
    if expected:
        message += "; expected " + _join_expected(expected)
    return _diag("E100", message, path, span)


def _describe(token: Token) -> str:
    if token.type == "NAME":
        return f"name `{token}`"
    if token.type in ("SIGNED_NUMBER", "INT"):
        return f"number `{token}`"
    if token.type == "STRING":
        return f"string {token}"
    return f"`{token}`"


@functools.lru_cache(maxsize=None)
def _terminal_literals() -> dict[str, str]:
    out = {}
    for terminal in _building_parser()[0].terminals:
        pattern = terminal.pattern
        if pattern.type == "str":
            out[terminal.name] = f"'{pattern.value}'"
    out.update({"NAME": "a name", "SIGNED_NUMBER": "a number", "INT": "a whole number",
                "STRING": "a string", "COMPARE": "a comparison (<, <=, ==, !=, >=, >)",
                "COUNT_KIND": "'agents' or 'controllers'", "$END": "end of file"})
    return out


def _literal_names(names: set[str]) -> set[str]:
    table = _terminal_literals()
    return {table.get(n, n) for n in names}


def _join_expected(expected: list[str]) -> str:
    if len(expected) > 8:
        expected = expected[:8] + ["..."]
    if len(expected) == 1:
        return expected[0]
    return "one of " + ", ".join(expected)


def _expected_hint(expected: list[str], first: bool = False) -> str:
    if not expected:
        return ""
    text = "expected " + _join_expected(expected)
    return text if first else f" ({text})"


def _open_blocks(text: str, upto: int) -> list[tuple[str, str, int]]:
    """Blocks still open at ``upto``: (keyword, name, line), outermost first."""
    blanked = _STRING_OR_COMMENT.sub(lambda m: re.sub(r"[^\n]", " ", m.group()), text[:upto])
    stack: list[tuple[str, str, int]] = []
    words = re.compile(r"[A-Za-z_][A-Za-z0-9_]*|[{}]")
    recent: list[str] = []
    for match in words.finditer(blanked):
        token = match.group()
        if token == "{":
            keyword, name = "block", ""
            for i in range(len(recent) - 1, max(-1, len(recent) - 12), -1):
                if recent[i] in _BLOCK_KEYWORDS:
                    keyword = recent[i]
                    if keyword in ("hfa", "controller", "layout", "from") and i + 1 < len(recent):
                        name = recent[i + 1]
                    break
            stack.append((keyword, name, blanked.count("\n", 0, match.start()) + 1))
            recent = []
        elif token == "}":
            if stack:
                stack.pop()
            recent = []
        else:
            recent.append(token)
    return stack


# ---- helpers ---------------------------------------------------------------------------------


def _unsafe_format(data: bytes) -> str | None:
    if data[:1] == b"\x80" and len(data) > 1 and data[1] <= 5:
        return "this is a Python pickle"
    if data[:4] == b"PK\x03\x04":
        return "this is a zip archive (joblib/skops files are zip or pickle)"
    if b"\x00" in data[:64] and b"NUMPY" in data[:16]:
        return "this is a NumPy binary file"
    return None


def _diag(code: str, message: str, path: str, span: Span = ast.NOWHERE, hint: str | None = None,
          related: list[Related] | tuple[Related, ...] = ()) -> Diagnostic:
    return Diagnostic(code, message, path, span, hint, tuple(related))


def _failed(path: str, text: str, diagnostic: Diagnostic) -> ParseResult:
    return ParseResult(path, text, None, (diagnostic,))


def _span_at(text: str, offset: int) -> Span:
    line = text.count("\n", 0, offset) + 1
    column = offset - (text.rfind("\n", 0, offset) + 1) + 1
    return Span(line, column, line, column + 1)


def _offset(text: str, span: Span) -> int:
    lines = text.split("\n")
    return sum(len(x) + 1 for x in lines[: span.line - 1]) + span.column - 1


def _end_position(text: str) -> tuple[int, int]:
    lines = text.split("\n")
    if len(lines) > 1 and lines[-1] == "":
        return len(lines) - 1, len(lines[-2]) + 1
    return len(lines), len(lines[-1]) + 1
