"""What the editor asks, answered from a checked library: diagnostics as LSP sees them, hover,
definition, references, completion, the outline, formatting and quick fixes.

Positions: LSP counts lines from 0 and characters in the code units the client and server
agreed on (UTF-16 unless the client offered another); spans count both from 1, characters in
code points. :func:`to_column` and :func:`to_character` convert with the line's text and a
``units`` function (how many code units a string takes), so a comment with an emoji before a
name does not shift what is found.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Callable, Iterable, Sequence

from lsprotocol import types as lsp

from hitab_dsl.diagnostics import Diagnostic, Span
from hitab_dsl.language import ast
from hitab_dsl.language.fmt import format_ast
# The parser's own reckoning of the blocks open at a place (what "file ended inside hfa `X`"
# uses): the completion context of half-typed text, without a second parser.
from hitab_dsl.language.parser import _open_blocks, parse_text
from hitab_dsl.lsp.index import FileIndex, LibraryIndex, Symbol
from hitab_dsl.model import model as m
from hitab_dsl.worlds.registry import WORLDS

SOURCE = "hitab"

Units = Callable[[str], int]
"""How many of the position encoding's code units a string takes."""


def utf16_units(text: str) -> int:
    """LSP's default encoding: characters beyond the Basic Multilingual Plane take two."""
    return len(text) + sum(1 for c in text if ord(c) > 0xFFFF)


# ---- positions -----------------------------------------------------------------------------


def to_column(line_text: str, character: int, units: Units = utf16_units) -> int:
    """The 1-based code-point column of the ``character``-th code unit of ``line_text``."""
    count = 0
    for index, char in enumerate(line_text):
        if count >= character:
            return index + 1
        count += units(char)
    return len(line_text) + 1


def to_character(line_text: str, column: int, units: Units = utf16_units) -> int:
    """The code-unit offset of the 1-based code-point ``column`` of ``line_text`` (a column
    past the end counts one unit a column, as for the end of a span at the line's end)."""
    before = line_text[: max(0, column - 1)]
    return units(before) + max(0, column - 1 - len(line_text))


def span_range(span: Span, lines: Sequence[str], units: Units = utf16_units) -> lsp.Range:
    """The LSP range of ``span`` (a span of line 0, a whole-file diagnostic: the first line)."""
    if span.line <= 0:
        return lsp.Range(lsp.Position(0, 0), lsp.Position(0, 0))

    def position(line: int, column: int) -> lsp.Position:
        text = lines[line - 1] if 0 < line <= len(lines) else ""
        return lsp.Position(line - 1, to_character(text, column, units))

    start = position(span.line, span.column)
    end_line, end_column = (span.end_line, span.end_column) if span.end_line else (
        span.line, span.column + 1)
    end = position(end_line, end_column)
    if (end.line, end.character) < (start.line, start.character):
        end = start
    return lsp.Range(start, end)


# ---- diagnostics ---------------------------------------------------------------------------


def to_lsp_diagnostic(diagnostic: Diagnostic, lines: Sequence[str],
                      uri_of: Callable[[str], str], lines_of: Callable[[str], Sequence[str]],
                      units: Units = utf16_units) -> lsp.Diagnostic:
    """The validator's diagnostic as the editor shows it: same code, range and message, the
    hint on a line of its own (and in ``data``, for the quick fix), related notes linked."""
    message = diagnostic.message + (f"\nhint: {diagnostic.hint}" if diagnostic.hint else "")
    related = [lsp.DiagnosticRelatedInformation(
        lsp.Location(uri_of(r.path), span_range(r.span, lines_of(r.path), units)), r.message)
        for r in diagnostic.related]
    return lsp.Diagnostic(
        range=span_range(diagnostic.span, lines, units), message=message,
        severity=lsp.DiagnosticSeverity.Error if diagnostic.is_error
        else lsp.DiagnosticSeverity.Warning,
        code=diagnostic.code, source=SOURCE, related_information=related or None,
        data={"hint": diagnostic.hint} if diagnostic.hint else None)


# ---- hover, definition, references ---------------------------------------------------------

_KIND_LABEL = {"behavior": "basic behavior", "hfa": "HFA", "feature": "feature",
               "target": "target", "flag": "flag", "agent": "agent kind",
               "controller": "controller", "layout": "hierarchy layout", "param": "parameter",
               "state": "state", "alias": "feature alias"}


def hover_text(symbol: Symbol, library: m.Library | None, root: Path | None) -> str:
    """Markdown: the declaration, what it is (a feature's type and range, an HFA's parameters,
    states and flags), where it is, and its doc comment."""
    parts = [f"```hfa\n{symbol.detail}\n```"]
    facts = [_KIND_LABEL.get(symbol.kind, symbol.kind)
             + (f" of `{symbol.container}`" if symbol.container else "")]
    node = symbol.node
    if symbol.kind == "feature":
        feature = _feature_def(symbol, library)
        if feature is not None:
            facts.append(_feature_type(feature))
    elif symbol.kind == "hfa" and isinstance(node, ast.HfaDecl):
        states = [i for i in node.items if isinstance(i, ast.StateDecl)]
        if states:
            facts.append("states: " + ", ".join(
                ("start " if s.start else "") + f"`{s.name}` ({s.binding.call.name})"
                for s in states))
        hfa = _hfa_def(symbol, library)
        if hfa is not None and hfa.flags:
            facts.append("raises: " + ", ".join(f"`{f}`" for f in hfa.flags))
        if hfa is not None and hfa.columns:
            facts.append("features: " + ", ".join(f"`{c.key}`" for c in hfa.columns))
    elif symbol.kind == "behavior" and library is not None:
        behavior = library.behaviors.get(symbol.name)
        if behavior is not None and behavior.raises:
            facts.append("raises: " + ", ".join(f"`{f}`" for f in behavior.raises))
    where = symbol.path.name
    if root is not None:
        try:
            where = symbol.path.relative_to(root).as_posix()
        except ValueError:
            pass
    facts.append(f"{where}:{symbol.span.line}")
    parts.append(" · ".join(facts))
    if symbol.doc:
        parts.append(symbol.doc)
    return "\n\n".join(parts)


def hover_builtin(name: str, role: str) -> str | None:
    """Markdown for a name no file declares: a built-in flag, or the world a library names."""
    if role == "flag" and name in m.BUILTIN_FLAGS:
        return (f"```hfa\nflag {name};\n```\n\nbuilt-in flag: every HFA may raise "
                f"`{name}`, and its parent reads it with `raised({name})`")
    if role == "world":
        spec = WORLDS.get(name)
        if spec is None:
            return f"world `{name}`: not a world this hitab_dsl implements (known: " + \
                ", ".join(f"`{w}`" for w in sorted(WORLDS)) + ")"
        return "\n\n".join([
            f"```hfa\nworld {name};\n```",
            f"world `{name}`: the library is checked against what it implements",
            "behaviors: " + ", ".join(f"`{b}`" for b in sorted(spec.behaviors)),
            "features: " + ", ".join(f"`{f}`" for f in sorted(spec.features)),
            "targets: " + ", ".join(f"`{t}`" for t in sorted(spec.targets))])
    return None


def _feature_def(symbol: Symbol, library: m.Library | None) -> m.FeatureDef | None:
    if library is None:
        return None
    if symbol.container is None:
        return library.features.get(symbol.name)
    controller = library.controllers.get(symbol.container)
    return controller.features.get(symbol.name) if controller else None


def _hfa_def(symbol: Symbol, library: m.Library | None) -> m.HfaDef | None:
    if library is None:
        return None
    return library.all_hfas().get(symbol.qualified)


def _feature_type(feature: m.FeatureDef) -> str:
    text = feature.kind
    if feature.values:
        text += " {" + ", ".join(feature.values) + "}"
    if feature.low is not None or feature.high is not None:
        low = "-inf" if feature.low is None else f"{feature.low:g}"
        high = "inf" if feature.high is None else f"{feature.high:g}"
        text += f", range [{low}, {high}]"
    if feature.source == "aggregate" and feature.aggregate:
        text += f", `{feature.aggregate}` over subordinates"
    elif feature.source == "flag" and feature.flag:
        text += f", reads flag `{feature.flag}`"
    return text


# ---- completion ----------------------------------------------------------------------------

_TOP_KEYWORDS = ("format", "import", "world", "agent", "flag", "target", "behavior", "feature",
                 "hfa", "controller", "layout")
_HFA_KEYWORDS = ("features", "start state", "state", "from", "any")
_CONTROLLER_KEYWORDS = ("feature", "target", "hfa")
_LAYOUT_KEYWORDS = ("roots", "agents", "controllers", "level")
_CONDITION_KEYWORDS = ("not", "raised", "true", "false")

_COMPLETION_KIND = {"behavior": lsp.CompletionItemKind.Function,
                    "hfa": lsp.CompletionItemKind.Class,
                    "feature": lsp.CompletionItemKind.Field,
                    "alias": lsp.CompletionItemKind.Variable,
                    "param": lsp.CompletionItemKind.TypeParameter,
                    "target": lsp.CompletionItemKind.Constant,
                    "flag": lsp.CompletionItemKind.EnumMember,
                    "state": lsp.CompletionItemKind.EnumMember,
                    "agent": lsp.CompletionItemKind.Struct,
                    "controller": lsp.CompletionItemKind.Module,
                    "layout": lsp.CompletionItemKind.Module}


Blocks = list[tuple[str, str, int]]
"""Blocks open at a place, outermost first: (keyword, name, line)."""


def completion_context(text: str, line: int, column: int) -> tuple[str, Blocks]:
    """What kind of name belongs at 1-based (line, column): a key of :data:`CONTEXT_KINDS`, and
    the blocks open there (the parser's own reckoning for "file ended inside ...")."""
    lines = text.split("\n")
    current = lines[line - 1][: column - 1] if 0 < line <= len(lines) else ""
    offset = sum(len(x) + 1 for x in lines[: line - 1]) + len(current)
    blocks = _open_blocks(text, offset)
    statement = _statement(text, line, column)
    opened = blocks[-1][0] if blocks else None
    if re.search(r'\bimport\s+"[^"]*$', current):
        return "import", blocks
    if re.search(r"\bstate\s+\w+\s*:\s*(direct\s+)?\w*$", statement):
        return "behavior", blocks
    if re.search(r"\braised\s*\(\s*\w*$", statement) or re.search(
            r"\braises\s+(\w+\s*,\s*)*\w*$", statement):
        return "flag", blocks
    if re.search(r"\blevel\s+\d+\s*:\s*\w*$", statement) or re.search(
            r"^controller\s+\w+\s+over\s+(\w+\s*\|\s*)*\w*$", statement):
        return "kind", blocks
    if re.search(r"\bruns\s+\w*$", statement):
        return "behavior", blocks
    if re.search(r"->\s*\w*$", statement) or re.search(r"^from\s+\w*$", statement):
        return "state", blocks
    if statement.count("(") > statement.count(")") and re.search(
            r"[(,]\s*(\w+\s*=\s*)?\w*$", statement):
        return "value", blocks  # an argument: a target or a parameter
    if re.search(r"^features\s+", statement):
        return "world_feature", blocks
    if re.search(r"(<=|>=|==|!=|<|>)\s*\w*$", statement):
        return "value", blocks
    if opened in ("from", "any", "block", "if", "else") and any(b[0] == "hfa" for b in blocks):
        return "condition", blocks  # a rule's condition, or a learned tree's test
    if opened == "hfa":
        return "hfa_item", blocks
    if opened == "controller":
        return "controller_item", blocks
    if opened == "layout":
        return "layout_item", blocks
    if opened is None:
        return "top", blocks
    return "any", blocks


def _statement(text: str, line: int, column: int) -> str:
    """The statement so far: from the last `;`, `{` or `}` before the cursor, spaces folded."""
    lines = text.split("\n")
    current = lines[line - 1][: column - 1] if 0 < line <= len(lines) else ""
    before = "\n".join(lines[: line - 1] + [current])
    cut = max(before.rfind(";"), before.rfind("{"), before.rfind("}"))
    return re.sub(r"\s+", " ", before[cut + 1:]).lstrip()


CONTEXT_KINDS: dict[str, tuple[str, ...]] = {
    "behavior": ("hfa", "behavior"),
    "flag": ("flag",),
    "kind": ("agent", "controller"),
    "state": ("state",),
    "value": ("param", "target"),
    "world_feature": ("feature",),
    "condition": ("alias", "feature"),
    "any": ("behavior", "hfa", "feature", "target", "flag", "agent", "controller", "layout"),
}


def completions(text: str, line: int, column: int, index: LibraryIndex | None,
                folder: Path | None) -> list[lsp.CompletionItem]:
    """Names (and keywords) that fit at 1-based (line, column)."""
    context, blocks = completion_context(text, line, column)
    items: dict[str, lsp.CompletionItem] = {}

    def keyword(word: str) -> None:
        items.setdefault(word, lsp.CompletionItem(word, kind=lsp.CompletionItemKind.Keyword))

    if context == "import":
        for path in sorted(folder.glob("*.hfa")) if folder is not None else []:
            if not path.name.startswith("."):
                items[path.name] = lsp.CompletionItem(path.name, kind=lsp.CompletionItemKind.File)
        return list(items.values())
    if context == "top":
        for word in _TOP_KEYWORDS:
            keyword(word)
        return list(items.values())
    if context in ("hfa_item", "controller_item", "layout_item"):
        for word in {"hfa_item": _HFA_KEYWORDS, "controller_item": _CONTROLLER_KEYWORDS,
                     "layout_item": _LAYOUT_KEYWORDS}[context]:
            keyword(word)
        if context != "layout_item":
            return list(items.values())
    if context == "flag":
        for flag in m.BUILTIN_FLAGS:
            items[flag] = lsp.CompletionItem(flag, kind=lsp.CompletionItemKind.EnumMember,
                                             detail="built-in flag")
    if context == "condition":
        for word in _CONDITION_KEYWORDS:
            keyword(word)
    kinds = CONTEXT_KINDS.get(context, CONTEXT_KINDS["any"])
    for name, kind in _typed_names(text, blocks, line, column):
        if kind in kinds:
            items.setdefault(name, lsp.CompletionItem(name, kind=_COMPLETION_KIND.get(kind)))
    if index is None:
        return list(items.values())
    hfa, controller = _enclosing(blocks)
    runs = re.search(r"\blevel\s+\d+\s*:\s*(\w+)\s+runs\s+\w*$", _statement(text, line, column))
    if context == "behavior" and runs is not None and runs.group(1) in index.subordinates:
        controller = runs.group(1)  # a controller's level runs one of its own HFAs
    for symbol in _visible(index, hfa, controller):
        if symbol.kind in kinds and symbol.name not in items:
            items[symbol.name] = lsp.CompletionItem(
                symbol.name, kind=_COMPLETION_KIND.get(symbol.kind),
                detail=symbol.detail, documentation=symbol.doc or None)
    return list(items.values())


def _typed_names(text: str, blocks: Blocks, line: int, column: int) -> list[tuple[str, str]]:
    """(name, kind) of the states, aliases and parameters of the HFA open at the cursor, read
    off the text as typed so far: while a file is half typed it does not parse, and these are
    the names it is declaring."""
    opened = [number for kind, _, number in blocks if kind == "hfa"]
    if not opened:
        return []
    lines = text.split("\n")
    body = "\n".join(lines[opened[-1] - 1: line - 1] + [lines[line - 1][: column - 1]
                                                      if 0 < line <= len(lines) else ""])
    found = [(n, "state") for n in re.findall(r"\bstate\s+(\w+)\s*:", body)]
    for features in re.findall(r"\bfeatures\s+([^;]*)", body):
        found += [(n, "alias") for n in re.findall(r"(?:^|,)\s*(\w+)\s*=", features)]
    header = re.match(r"\s*hfa\s+\w+\s*\(([^)]*)\)", body)
    if header is not None:
        found += [(n, "param") for n in re.findall(r"(\w+)\s*:", header.group(1))]
    return found


def _enclosing(blocks: Blocks) -> tuple[str | None, str | None]:
    """The container keys of the HFA and controller open at the cursor."""
    controller = next((name for kind, name, _ in blocks if kind == "controller" and name), None)
    hfa = next((name for kind, name, _ in blocks if kind == "hfa" and name), None)
    if hfa is not None and controller is not None:
        hfa = f"{controller}.{hfa}"
    return hfa, controller


def _visible(index: LibraryIndex, hfa: str | None, controller: str | None) -> Iterable[Symbol]:
    if hfa is not None:
        for symbols in index.scoped.get(hfa, {}).values():
            yield from symbols
    if controller is not None:
        for symbols in index.scoped.get(controller, {}).values():
            yield from symbols
    for symbols in index.library.values():
        yield from symbols


# ---- outline -------------------------------------------------------------------------------

_SYMBOL_KIND = {"behavior": lsp.SymbolKind.Function, "hfa": lsp.SymbolKind.Class,
                "feature": lsp.SymbolKind.Field, "target": lsp.SymbolKind.Constant,
                "flag": lsp.SymbolKind.EnumMember, "agent": lsp.SymbolKind.Struct,
                "controller": lsp.SymbolKind.Module, "layout": lsp.SymbolKind.Namespace,
                "param": lsp.SymbolKind.TypeParameter, "state": lsp.SymbolKind.EnumMember,
                "alias": lsp.SymbolKind.Variable}


def document_symbols(file_index: FileIndex, lines: Sequence[str],
                     units: Units = utf16_units) -> list[lsp.DocumentSymbol]:
    """The outline: top-level declarations, an HFA's parameters, aliases and states under it,
    a controller's features, targets and HFAs under it."""
    out: list[lsp.DocumentSymbol] = []
    by_container: dict[str, list[lsp.DocumentSymbol]] = {}
    made: list[tuple[Symbol, lsp.DocumentSymbol]] = []
    for symbol in file_index.symbols:
        node_span = getattr(symbol.node, "span", symbol.span)
        whole = span_range(node_span if node_span.line else symbol.span, lines, units)
        name = span_range(symbol.span, lines, units)
        if not _contains(whole, name):
            whole = name
        kind = _SYMBOL_KIND.get(symbol.kind, lsp.SymbolKind.Object)
        entry = lsp.DocumentSymbol(symbol.name, kind, whole, name, detail=symbol.detail,
                                   children=[])
        made.append((symbol, entry))
        key = symbol.qualified if symbol.kind in ("hfa", "controller") else None
        if key is not None:
            by_container[key] = entry.children  # type: ignore[assignment]
    for symbol, entry in made:
        parent = by_container.get(symbol.container) if symbol.container else None
        (parent if parent is not None else out).append(entry)
    return out


def _contains(outer: lsp.Range, inner: lsp.Range) -> bool:
    start = (outer.start.line, outer.start.character)
    end = (outer.end.line, outer.end.character)
    return start <= (inner.start.line, inner.start.character) and (
        inner.end.line, inner.end.character) <= end


# ---- formatting and quick fixes ------------------------------------------------------------


def formatting(text: str, units: Units = utf16_units) -> list[lsp.TextEdit]:
    """One edit that replaces the text by its canonical form (``hitab fmt``); none when the text
    does not parse (a formatter never guesses at broken code) or is already canonical."""
    result = parse_text(text)
    if not result.ok or result.ast is None:
        return []
    formatted = format_ast(result.ast)
    if formatted == text:
        return []
    lines = text.split("\n")
    end = lsp.Position(len(lines) - 1, units(lines[-1]))
    return [lsp.TextEdit(lsp.Range(lsp.Position(0, 0), end), formatted)]


_ONE_NAME = re.compile(r"^(?:names are case-sensitive: )?did you mean `([^`]+)`\?$")
_ADD_IMPORT = re.compile(r"add `(import \"[^\"]+\";)`$")


def code_actions(uri: str, text: str, diagnostics: Iterable[lsp.Diagnostic]
                 ) -> list[lsp.CodeAction]:
    """Quick fixes for the hints that name one fix: a single "did you mean `X`?" replaces the
    name; "add `import "f.hfa";`" adds the import."""
    actions: list[lsp.CodeAction] = []
    for diagnostic in diagnostics:
        hint = diagnostic.data.get("hint") if isinstance(diagnostic.data, dict) else None
        if not isinstance(hint, str) and "\nhint: " in diagnostic.message:
            hint = diagnostic.message.split("\nhint: ", 1)[1]
        if not isinstance(hint, str):
            continue
        one = _ONE_NAME.match(hint)
        if one is not None:
            actions.append(lsp.CodeAction(
                f"Replace with `{one.group(1)}`", kind=lsp.CodeActionKind.QuickFix,
                diagnostics=[diagnostic], is_preferred=True,
                edit=lsp.WorkspaceEdit(changes={uri: [lsp.TextEdit(diagnostic.range,
                                                                   one.group(1))]})))
            continue
        add = _ADD_IMPORT.search(hint)
        if add is not None:
            line = _import_line(text)
            actions.append(lsp.CodeAction(
                f"Add `{add.group(1)}`", kind=lsp.CodeActionKind.QuickFix,
                diagnostics=[diagnostic], is_preferred=True,
                edit=lsp.WorkspaceEdit(changes={uri: [lsp.TextEdit(
                    lsp.Range(lsp.Position(line, 0), lsp.Position(line, 0)),
                    add.group(1) + "\n")]})))
    return actions


def _import_line(text: str) -> int:
    """Where a new import goes: after the last import (or ``format``) line, else at the top."""
    after = 0
    for number, line in enumerate(text.split("\n")):
        if re.match(r"\s*(import|format)\b", line):
            after = number + 1
    return after


__all__ = ["code_actions", "completions", "document_symbols", "formatting",
           "hover_builtin", "hover_text", "span_range", "to_column", "to_character", "to_lsp_diagnostic",
           "utf16_units"]
