"""The names a library's files declare and use, read off their syntax trees.

Every declared name is a :class:`Symbol` (what it is, where, the declaration as one line, its
doc comment); every written name is an :class:`Occurrence` with the role its place gives it (a
state's binding names a behavior or HFA, a rule's condition a feature...). An occurrence is
linked to its symbol the way the resolver scopes names: an HFA's own parameters, states and
feature aliases first, then its controller's features, targets and HFAs, then the library's.
Files are indexed once per parse (the index of an unchanged file is kept).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator

from hitab_dsl.diagnostics import Span
from hitab_dsl.language import ast
from hitab_dsl.language.fmt import call_text, declaration_text

#: Roles of a written name, and the symbol kinds each may refer to, in the order tried.
ROLE_KINDS: dict[str, tuple[str, ...]] = {
    "behavior": ("hfa", "behavior"),
    "direct": ("hfa", "behavior"),  # a subordinate's: resolved through the controller's kinds
    "feature": ("alias", "feature"),
    "world_feature": ("feature",),  # a `features` line names features, never aliases
    "value": ("param", "target", "alias"),  # call arguments and compared values
    "state": ("state",),
    "flag": ("flag",),
    "kind": ("agent", "controller"),
    "world": ("world",),
}


@dataclass(frozen=True)
class Symbol:
    name: str
    kind: str  # behavior hfa feature target flag agent controller layout world param state alias
    path: Path
    span: Span  # the name
    container: str | None  # None: the library; "C": controller C; "H"/"C.H": an HFA's own
    detail: str  # the declaration, one line
    doc: str  # the comment written just above it (or after it on its line)
    node: object = field(compare=False, repr=False)

    @property
    def qualified(self) -> str:
        if self.container is None or self.kind in ("param", "state", "alias"):
            return self.name
        return f"{self.container}.{self.name}"


@dataclass(frozen=True)
class Occurrence:
    name: str
    role: str  # a key of ROLE_KINDS, or "declaration"
    span: Span
    hfa: str | None  # the enclosing HFA's container key ("H" or "C.H")
    controller: str | None
    symbol: Symbol | None = None  # set for declarations


@dataclass
class FileIndex:
    path: Path
    symbols: list[Symbol]
    occurrences: list[Occurrence]
    imports: list[tuple[str, Span]]  # (path as written, span of the string)
    subordinates: dict[str, tuple[str, ...]] = field(default_factory=dict)  # controller -> kinds

    def at(self, line: int, column: int) -> Occurrence | None:
        """The name under the 1-based (line, column); a cursor just after a name is on it."""
        best = None
        for occurrence in self.occurrences:
            span = occurrence.span
            if span.line == line and span.column <= column <= span.end_column:
                if best is None or span.column > best.span.column:
                    best = occurrence
        return best

    def import_at(self, line: int, column: int) -> str | None:
        for written, span in self.imports:
            if span.line == line and span.column <= column <= span.end_column:
                return written
        return None


def index_file(path: Path, file_ast: ast.FileAst, text: str) -> FileIndex:
    return _Indexer(path, file_ast, text).run()


class _Indexer:
    def __init__(self, path: Path, file_ast: ast.FileAst, text: str):
        self.path = path
        self.file_ast = file_ast
        self.lines = text.split("\n")
        self.comments = sorted(file_ast.comments, key=lambda c: (c.span.line, c.span.column))
        self.symbols: list[Symbol] = []
        self.occurrences: list[Occurrence] = []
        self.imports: list[tuple[str, Span]] = []
        self.subordinates: dict[str, tuple[str, ...]] = {}

    def run(self) -> FileIndex:
        for item in self.file_ast.items:
            self.item(item, None)
        return FileIndex(self.path, self.symbols, self.occurrences, self.imports,
                         self.subordinates)

    # ---- recording ---------------------------------------------------------------------------

    def declare(self, name: ast.Name, kind: str, container: str | None, node: object,
                detail: str, hfa: str | None = None, controller: str | None = None,
                doc_line: int | None = None) -> None:
        symbol = Symbol(name.text, kind, self.path, name.span, container, detail,
                        self.doc(doc_line or name.span.line, name.span), node)
        self.symbols.append(symbol)
        self.occurrences.append(Occurrence(name.text, "declaration", name.span, hfa, controller,
                                           symbol))

    def use(self, name: ast.Name, role: str, hfa: str | None, controller: str | None) -> None:
        self.occurrences.append(Occurrence(name.text, role, name.span, hfa, controller))

    def doc(self, line: int, name_span: Span) -> str:
        """The comment block that ends on the line above ``line`` (each on a line of its own),
        or a comment after the declaration on its name's line."""
        above: list[str] = []
        want = line - 1
        for comment in reversed(self.comments):
            if comment.span.end_line > want:
                continue
            if comment.span.end_line < want:
                break
            if not self._alone(comment):
                break
            above.insert(0, _comment_text(comment.text))
            want = comment.span.line - 1
        if above:
            return "\n".join(above).strip()
        for comment in self.comments:
            if comment.span.line == name_span.line and comment.span.column > name_span.column:
                return _comment_text(comment.text).strip()
        return ""

    def _alone(self, comment: ast.Comment) -> bool:
        index = comment.span.line - 1
        if not 0 <= index < len(self.lines):
            return False
        return self.lines[index][: comment.span.column - 1].strip() == ""

    # ---- walking -----------------------------------------------------------------------------

    def item(self, item: object, controller: str | None) -> None:
        if isinstance(item, ast.Import):
            self.imports.append((item.path, item.path_span))
        elif isinstance(item, ast.WorldDecl):
            self.use(item.name, "world", None, None)
        elif isinstance(item, ast.AgentDecl):
            self.declare(item.name, "agent", None, item, declaration_text(item))
        elif isinstance(item, ast.FlagDecl):
            for name in item.names:
                self.declare(name, "flag", None, item, declaration_text(item),
                             doc_line=item.span.line)
        elif isinstance(item, ast.TargetDecl):
            self.declare(item.name, "target", controller, item, declaration_text(item),
                         controller=controller)
            if item.derivation is not None:
                self.expr(item.derivation.argument, None, controller)
        elif isinstance(item, ast.BehaviorDecl):
            self.declare(item.name, "behavior", None, item, declaration_text(item))
            self.params(item.params, item.name.text, None)
            for flag in item.raises:
                self.use(flag, "flag", None, None)
        elif isinstance(item, ast.FeatureDecl):
            self.declare(item.name, "feature", controller, item, declaration_text(item),
                         controller=controller)
            self.params(item.params, None, controller)
            if isinstance(item.source, ast.FlagSource):
                self.use(item.source.flag, "flag", None, controller)
            elif isinstance(item.source, ast.AggregateSource):
                self.expr(item.source.argument, None, controller)
        elif isinstance(item, ast.HfaDecl):
            self.hfa(item, controller)
        elif isinstance(item, ast.ControllerDecl):
            header = f"controller {item.name} over " + " | ".join(str(n) for n in item.subordinates)
            self.declare(item.name, "controller", None, item, header)
            self.subordinates[item.name.text] = tuple(n.text for n in item.subordinates)
            for kind in item.subordinates:
                self.use(kind, "kind", None, None)
            for inner in item.items:
                self.item(inner, item.name.text)
        elif isinstance(item, ast.LayoutDecl):
            self.declare(item.name, "layout", None, item, f"layout {item.name}")
            for inner in item.items:
                if isinstance(inner, ast.LevelDecl):
                    self.use(inner.kind, "kind", None, None)
                    self.call(inner.runs, "behavior", None, inner.kind.text)

    def params(self, params: Iterable[ast.Param], hfa: str | None, controller: str | None) -> None:
        for param in params:
            if hfa is not None:
                self.declare(param.name, "param", hfa, param,
                             declaration_text_of_param(param), hfa, controller)

    def hfa(self, decl: ast.HfaDecl, controller: str | None) -> None:
        key = f"{controller}.{decl.name.text}" if controller else decl.name.text
        params = ", ".join(declaration_text_of_param(p) for p in decl.params)
        self.declare(decl.name, "hfa", controller, decl,
                     f"hfa {decl.name}" + (f"({params})" if params else ""), None, controller)
        self.params(decl.params, key, controller)
        for item in decl.items:
            if isinstance(item, ast.FeaturesDecl):
                for use in item.uses:
                    if use.alias is not None:
                        self.declare(use.alias, "alias", key, use,
                                     f"{use.alias} = {call_text(use.call)}", key, controller)
                    self.call(use.call, "feature", key, controller, own=False)
            elif isinstance(item, ast.StateDecl):
                self.declare(item.name, "state", key, item, declaration_text(item), key, controller)
                self.call(item.binding.call, "direct" if item.binding.direct else "behavior",
                          key, controller)
                for flag in item.raises:
                    self.use(flag, "flag", key, controller)
            elif isinstance(item, (ast.AnyBlock, ast.RulesBlock)):
                if isinstance(item, ast.RulesBlock):
                    self.use(item.state, "state", key, controller)
                for rule in item.rules:
                    self.expr(rule.condition, key, controller)
                    self.use(rule.target, "state", key, controller)
            elif isinstance(item, ast.LearnedBlock):
                self.use(item.state, "state", key, controller)
                for node in ast.tree_nodes(item.tree):
                    if isinstance(node, ast.Split):
                        self.call(node.feature, "feature", key, controller)
                    else:
                        for probability in node.distribution:
                            self.use(probability.state, "state", key, controller)
            elif isinstance(item, ast.AwaitsTraining):
                self.use(item.state, "state", key, controller)

    def call(self, call: ast.Call, role: str, hfa: str | None, controller: str | None,
             own: bool = True) -> None:
        self.use(call.name, role if own or role != "feature" else "world_feature", hfa,
                 controller)
        for argument in call.arguments:
            if isinstance(argument.value, ast.NameValue):
                self.use(argument.value.name, "value", hfa, controller)

    def expr(self, expr: ast.Expr, hfa: str | None, controller: str | None) -> None:
        for node in ast.walk_expr(expr):
            if isinstance(node, (ast.FeatureTest, ast.Comparison, ast.Membership)):
                self.call(node.feature, "feature", hfa, controller)
                if isinstance(node, ast.Comparison) and isinstance(node.value, ast.NameValue):
                    self.use(node.value.name, "value", hfa, controller)
            elif isinstance(node, ast.Raised):
                self.use(node.flag, "flag", hfa, controller)


def declaration_text_of_param(param: ast.Param) -> str:
    text = f"{param.name}: {param.type.kind}"
    if param.type.range is not None:
        text += f" [{param.type.range.low.text}, {param.type.range.high.text}]"
    return text


def _comment_text(text: str) -> str:
    if text.startswith("//"):
        return text[2:].strip()
    body = text[2:-2] if text.endswith("*/") else text[2:]
    return "\n".join(line.strip().lstrip("*").strip() for line in body.split("\n")).strip()


@dataclass
class LibraryIndex:
    """The indexes of one library's files, and its symbols by scope."""

    files: dict[Path, FileIndex]
    library: dict[str, list[Symbol]] = field(default_factory=dict)  # top level, by name
    scoped: dict[str, dict[str, list[Symbol]]] = field(default_factory=dict)  # container -> name
    subordinates: dict[str, tuple[str, ...]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for file_index in self.files.values():
            self.subordinates.update(file_index.subordinates)
            for symbol in file_index.symbols:
                if symbol.container is None:
                    self.library.setdefault(symbol.name, []).append(symbol)
                else:
                    self.scoped.setdefault(symbol.container, {}).setdefault(
                        symbol.name, []).append(symbol)

    def symbols(self) -> Iterator[Symbol]:
        for file_index in self.files.values():
            yield from file_index.symbols

    def resolve(self, occurrence: Occurrence) -> Symbol | None:
        """The declaration a written name refers to, scoped as the resolver scopes it."""
        if occurrence.symbol is not None:
            return occurrence.symbol
        kinds = ROLE_KINDS.get(occurrence.role, ())
        if occurrence.role == "direct":
            # What a controller directs is a behavior of its subordinates: an agent kind's are
            # the library's, a controller's are its own HFAs.
            for kind in self.subordinates.get(occurrence.controller or "", ()):
                names = self.scoped.get(kind, {}) if kind in self.subordinates else self.library
                for symbol in names.get(occurrence.name, ()):
                    if symbol.kind in kinds:
                        return symbol
            return None
        scopes: list[dict[str, list[Symbol]]] = []
        if occurrence.hfa is not None:
            scopes.append(self.scoped.get(occurrence.hfa, {}))
        if occurrence.controller is not None:
            scopes.append(self.scoped.get(occurrence.controller, {}))
        scopes.append(self.library)
        for scope in scopes:
            for symbol in scope.get(occurrence.name, ()):
                if symbol.kind in kinds:
                    return symbol
        if occurrence.role in ("feature", "value", "behavior", "world_feature"):
            # A subordinate's feature or behavior, named from its controller: any controller's.
            for container, names in sorted(self.scoped.items()):
                if "." in container:
                    continue
                for symbol in names.get(occurrence.name, ()):
                    if symbol.kind in kinds:
                        return symbol
        return None

    def references(self, symbol: Symbol) -> list[tuple[Path, Occurrence]]:
        """Every place that names ``symbol``, its declaration included, in file order."""
        found = []
        for path in sorted(self.files):
            for occurrence in self.files[path].occurrences:
                if occurrence.name == symbol.name and self.resolve(occurrence) == symbol:
                    found.append((path, occurrence))
        return found
