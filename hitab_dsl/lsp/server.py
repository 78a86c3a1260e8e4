"""``hitab lsp``: the language server, over stdio (pygls).

Diagnostics are published on open, on save, on close and, debounced, after each change: for
every file of the library folder the file is in, so a change in one file re-checks the files
that import it. Requests (hover, definition...) are answered from the latest check, made
first when the document changed since. Every handler is guarded: an exception is logged and
answered with an empty result, so no text and no request can take the server down.
"""

from __future__ import annotations

import asyncio
import functools
import gc
import logging
import os
import signal
import sys
import threading
import traceback
from pathlib import Path
from typing import Any, Callable, TypeVar
from urllib.parse import quote

from lsprotocol import types as lsp
from pygls.lsp.server import LanguageServer
from pygls.uris import from_fs_path, to_fs_path

from hitab_dsl.diagnostics import Diagnostic
from hitab_dsl.language.parser import ParseResult
from hitab_dsl.lsp import features
from hitab_dsl.lsp.index import FileIndex, LibraryIndex, index_file
from hitab_dsl.lsp.workspace import Checker, Snapshot, absolute, library_of, release

DEBOUNCE = 0.05
"""Seconds to wait after a change before checking: a burst of keystrokes is checked once."""

IDLE_COLLECT = 2.0
"""Seconds without a check after which the cyclic garbage collector runs (``collect_when_idle``)."""

COLLECT_EVERY = 500
"""Checks after which it runs anyway, should someone type for minutes without a pause."""

log = logging.getLogger("hitab_dsl.lsp")

F = TypeVar("F", bound=Callable[..., Any])


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("hitab_dsl")
    except PackageNotFoundError:
        return "0"


class HitabServer(LanguageServer):
    def __init__(self) -> None:
        super().__init__("hitab", _version(),
                         text_document_sync_kind=lsp.TextDocumentSyncKind.Incremental)
        self.checker = Checker()
        self.snapshots: dict[Path, Snapshot] = {}
        self.checked_versions: dict[Path, dict[str, int | None]] = {}
        self.published: dict[Path, set[str]] = {}
        # What was last sent for each URI: a file whose diagnostics did not change is not sent
        # again (in a large library most files do not change with one edit).
        self.sent: dict[str, tuple[int | None, list[Diagnostic]]] = {}
        self.pending: dict[Path, asyncio.Task[None]] = {}
        self.file_indexes: dict[Path, tuple[ParseResult, FileIndex]] = {}
        self.library_indexes: dict[Path, tuple[Snapshot, LibraryIndex]] = {}
        self.check_count = 0
        self.collector: asyncio.Task[None] | None = None
        self.uncollected = 0  # checks since the last full collection
        self.leaving = False  # a signal is ending the process: shut down without waiting

    def shutdown(self) -> None:
        if not self.leaving:
            super().shutdown()
            return
        if self._stop_event is not None:
            self._stop_event.set()
        if self._thread_pool is not None:  # its stdin reader may be blocked: do not wait
            self._thread_pool.shutdown(wait=False, cancel_futures=True)

    # ---- documents and paths -----------------------------------------------------------------

    def path_of(self, uri: str) -> Path:
        """The file behind ``uri``; a document that is not a file (an editor's untitled buffer)
        gets a name of its own that no library folder holds, so it is checked alone."""
        if uri.startswith("file:"):
            path = to_fs_path(uri)
            if path:
                # The folder as the loader names it (symlinks resolved: /tmp -> /private/tmp),
                # the file's own name kept.
                named = absolute(path)
                return Path(os.path.realpath(named.parent)) / named.name
        return absolute(Path.cwd() / "<unsaved>" / (quote(uri, safe="") + ".untitled"))

    def documents(self) -> dict[str, Any]:
        return dict(self.workspace.text_documents)

    def uri_of(self, path: Path) -> str:
        for uri in self.documents():
            if self.path_of(uri) == path:
                return uri
        resolved = _resolved(path)
        for uri in self.documents():
            if _resolved(self.path_of(uri)) == resolved:
                return uri
        return from_fs_path(str(path)) or path.as_uri()

    def units(self, text: str) -> int:
        """Code units of ``text`` in the position encoding agreed with the client."""
        return int(self.workspace.position_codec.client_num_units(text))

    def key_of(self, uri: str) -> Path:
        return library_of(self.path_of(uri))[1]

    # ---- checking ----------------------------------------------------------------------------

    def schedule(self, uri: str, delay: float) -> None:
        key = self.key_of(uri)
        previous = self.pending.pop(key, None)
        if previous is not None:
            previous.cancel()
        self.pending[key] = asyncio.get_running_loop().create_task(self._later(key, uri, delay))

    async def _later(self, key: Path, uri: str, delay: float) -> None:
        try:
            await asyncio.sleep(delay)
        except asyncio.CancelledError:
            return
        if self.pending.get(key) is asyncio.current_task():
            del self.pending[key]
        self.check(uri)

    def check(self, uri: str) -> Snapshot | None:
        """Check the library of ``uri`` now and publish its diagnostics."""
        docs = self.documents()
        try:
            path = self.path_of(uri)
            buffers = {self.path_of(u): d.source for u, d in docs.items()}
            snapshot = self.checker.check(path, buffers)
        except Exception:  # a bug of ours: say so on the file, never die
            self.internal_error(f"checking {uri} failed")
            self.unchecked(uri)
            return None
        self.check_count += 1
        # Held until the diagnostics are out: freeing a large old check takes a while.
        replaced = self.snapshots.get(snapshot.key)
        self.snapshots[snapshot.key] = snapshot
        self.checked_versions[snapshot.key] = self.versions(snapshot.key)
        try:
            self.publish(snapshot)
        except Exception:
            self.internal_error(f"publishing diagnostics for {uri} failed")
        if replaced is not None and replaced is not snapshot:
            release(replaced)
        del replaced
        self.collect_when_idle()
        return snapshot

    def collect_when_idle(self) -> None:
        """The server keeps every file's syntax tree: a full collection rescans them all (0.6 s
        for 20,000 lines, measured), and one falling into a check doubled its time. So what a
        check leaves is frozen (never rescanned); an old check leaves no cycles (``release``),
        and whatever cyclic garbage is left anyway is collected once no check has run for
        ``IDLE_COLLECT`` seconds, while nobody types, or after ``COLLECT_EVERY`` checks."""
        self.uncollected += 1
        if self.uncollected >= COLLECT_EVERY:
            self.collect()
        gc.freeze()
        if self.collector is not None:
            self.collector.cancel()
        try:
            self.collector = asyncio.get_running_loop().create_task(self._collect_later())
        except RuntimeError:  # no event loop (checked outside the server): collect as usual
            gc.unfreeze()

    async def _collect_later(self) -> None:
        try:
            await asyncio.sleep(IDLE_COLLECT)
        except asyncio.CancelledError:
            return
        self.collect()

    def collect(self) -> None:
        gc.unfreeze()
        gc.collect()
        gc.freeze()
        self.uncollected = 0

    def internal_error(self, what: str) -> None:
        """Log the exception being handled, on stderr and in the editor's log (an Error
        message: the tests look for them)."""
        text = f"{what}:\n{traceback.format_exc()}"
        log.error("%s", text)
        try:
            self.window_log_message(lsp.LogMessageParams(lsp.MessageType.Error, text))
        except Exception:  # the connection itself is gone: stderr has it
            pass

    def publish(self, snapshot: Snapshot) -> None:
        docs = self.documents()
        uris: dict[str, tuple[Path, list[Diagnostic]]] = {}
        for path in snapshot.files():
            uris[self.uri_of(path)] = (path, snapshot.diagnostics.get(path, []))
        for stale in self.published.get(snapshot.key, set()) - set(uris):
            self.sent.pop(stale, None)
            self.text_document_publish_diagnostics(lsp.PublishDiagnosticsParams(stale, []))
        for uri, (path, found) in uris.items():
            version = docs[uri].version if uri in docs else None
            if self.sent.get(uri) == (version, found):
                continue
            self.sent[uri] = (version, found)
            lines = self.lines_of(path, snapshot)
            converted = [features.to_lsp_diagnostic(
                d, lines, lambda p: self.uri_of(absolute(p)),
                lambda p: self.lines_of(absolute(p), snapshot), self.units) for d in found]
            self.text_document_publish_diagnostics(
                lsp.PublishDiagnosticsParams(uri, converted, version=version))
        self.published[snapshot.key] = set(uris)

    def unchecked(self, uri: str) -> None:
        self.text_document_publish_diagnostics(lsp.PublishDiagnosticsParams(uri, [lsp.Diagnostic(
            lsp.Range(lsp.Position(0, 0), lsp.Position(0, 0)),
            "hitab could not check this file (an internal error, logged by the server); "
            "`hitab validate` on the folder shows the same check", source=features.SOURCE,
            severity=lsp.DiagnosticSeverity.Error)]))

    def lines_of(self, path: Path, snapshot: Snapshot | None) -> list[str]:
        if snapshot is not None and path in snapshot.texts:
            return snapshot.texts[path].split("\n")
        for uri, doc in self.documents().items():
            if self.path_of(uri) == path:
                return list(doc.source.split("\n"))
        return []

    def versions(self, key: Path) -> dict[str, int | None]:
        """The versions of the open documents of the library ``key``."""
        return {u: d.version for u, d in self.documents().items() if self.key_of(u) == key}

    def fresh(self, uri: str) -> Snapshot | None:
        """The check of ``uri``'s library, redone first if a document changed since."""
        key = self.key_of(uri)
        snapshot = self.snapshots.get(key)
        if snapshot is None or self.versions(key) != self.checked_versions.get(key):
            pending = self.pending.pop(key, None)
            if pending is not None:
                pending.cancel()
            snapshot = self.check(uri)
        return snapshot

    def index(self, snapshot: Snapshot) -> LibraryIndex:
        cached = self.library_indexes.get(snapshot.key)
        if cached is not None and cached[0] is snapshot:
            return cached[1]
        files: dict[Path, FileIndex] = {}
        for path in snapshot.parsed:
            result = self.checker.syntax_tree(path, snapshot)
            if result is None or result.ast is None:
                continue
            known = self.file_indexes.get(path)
            if known is None or known[0] is not result:
                known = (result, index_file(path, result.ast, result.text))
                self.file_indexes[path] = known
            files[path] = known[1]
        built = LibraryIndex(files)
        self.library_indexes[snapshot.key] = (snapshot, built)
        return built

    def at(self, uri: str, position: lsp.Position) -> tuple[
            Snapshot | None, LibraryIndex | None, FileIndex | None, int, int]:
        """The check, the index, the file's index and the 1-based (line, column) of ``position``."""
        snapshot = self.fresh(uri)
        doc = self.workspace.get_text_document(uri)
        lines = doc.source.split("\n")
        line = position.line + 1
        text = lines[position.line] if 0 <= position.line < len(lines) else ""
        column = features.to_column(text, position.character, self.units)
        if snapshot is None:
            return None, None, None, line, column
        index = self.index(snapshot)
        return snapshot, index, index.files.get(self.path_of(uri)), line, column


def _resolved(path: Path) -> Path:
    try:
        return path.resolve()
    except (OSError, RuntimeError):
        return path


def make_server() -> HitabServer:
    server = HitabServer()

    def guarded(default: Callable[[], Any]) -> Callable[[F], F]:
        """Run a handler; on any exception log it (to stderr and to the editor's log) and
        answer ``default()``, an empty result."""

        def wrap(handler: F) -> F:
            @functools.wraps(handler)
            def run(params: Any) -> Any:
                try:
                    return handler(params)
                except Exception:
                    server.internal_error(f"{handler.__name__} failed")
                    return default()

            return run  # type: ignore[return-value]

        return wrap

    @server.feature(lsp.TEXT_DOCUMENT_DID_OPEN)
    @guarded(lambda: None)
    def did_open(params: lsp.DidOpenTextDocumentParams) -> None:
        server.check(params.text_document.uri)

    @server.feature(lsp.TEXT_DOCUMENT_DID_CHANGE)
    @guarded(lambda: None)
    def did_change(params: lsp.DidChangeTextDocumentParams) -> None:
        server.schedule(params.text_document.uri, DEBOUNCE)

    @server.feature(lsp.TEXT_DOCUMENT_DID_SAVE)
    @guarded(lambda: None)
    def did_save(params: lsp.DidSaveTextDocumentParams) -> None:
        server.schedule(params.text_document.uri, 0)

    @server.feature(lsp.WORKSPACE_DID_CHANGE_CONFIGURATION)
    @guarded(lambda: None)
    def did_change_configuration(params: lsp.DidChangeConfigurationParams) -> None:
        """The server has no settings; clients that send theirs anyway (jupyterlab-lsp does,
        at start) get no "unknown method" warning in their log."""

    @server.feature(lsp.TEXT_DOCUMENT_DID_CLOSE)
    @guarded(lambda: None)
    def did_close(params: lsp.DidCloseTextDocumentParams) -> None:
        # Closed, the file is read from disk again (its unsaved edits are gone).
        uri = params.text_document.uri
        path = server.path_of(uri)
        if path.is_file():
            server.schedule(uri, 0)
            return
        # Never saved: it is gone, and the files of its library are checked without it.
        server.sent.pop(uri, None)
        server.text_document_publish_diagnostics(lsp.PublishDiagnosticsParams(uri, []))
        snapshot = server.snapshots.get(server.key_of(uri))
        others = [p for p in snapshot.parsed if p != path and p.is_file()] if snapshot else []
        if others:
            server.schedule(server.uri_of(min(others)), 0)

    @server.feature(lsp.TEXT_DOCUMENT_HOVER)
    @guarded(lambda: None)
    def hover(params: lsp.HoverParams) -> lsp.Hover | None:
        snapshot, index, file_index, line, column = server.at(
            params.text_document.uri, params.position)
        if index is None or file_index is None or snapshot is None:
            return None
        occurrence = file_index.at(line, column)
        if occurrence is None:
            return None
        symbol = index.resolve(occurrence)
        text = features.hover_text(symbol, snapshot.library, snapshot.root) if symbol else \
            features.hover_builtin(occurrence.name, occurrence.role)
        if text is None:
            return None
        lines = server.lines_of(server.path_of(params.text_document.uri), snapshot)
        return lsp.Hover(lsp.MarkupContent(lsp.MarkupKind.Markdown, text),
                         features.span_range(occurrence.span, lines, server.units))

    @server.feature(lsp.TEXT_DOCUMENT_DEFINITION)
    @guarded(lambda: None)
    def definition(params: lsp.DefinitionParams) -> list[lsp.Location] | None:
        snapshot, index, file_index, line, column = server.at(
            params.text_document.uri, params.position)
        if index is None or file_index is None:
            return None
        written = file_index.import_at(line, column)
        if written is not None:  # an import's path: the file it names
            target = absolute(server.path_of(params.text_document.uri).parent / written)
            if target.is_file() or target in (snapshot.parsed if snapshot else {}):
                return [lsp.Location(server.uri_of(target), lsp.Range(lsp.Position(0, 0),
                                                                      lsp.Position(0, 0)))]
            return None
        occurrence = file_index.at(line, column)
        symbol = index.resolve(occurrence) if occurrence is not None else None
        if symbol is None:
            return None
        return [lsp.Location(server.uri_of(symbol.path), features.span_range(
            symbol.span, server.lines_of(symbol.path, snapshot), server.units))]

    @server.feature(lsp.TEXT_DOCUMENT_REFERENCES)
    @guarded(lambda: None)
    def references(params: lsp.ReferenceParams) -> list[lsp.Location] | None:
        snapshot, index, file_index, line, column = server.at(
            params.text_document.uri, params.position)
        if index is None or file_index is None:
            return None
        occurrence = file_index.at(line, column)
        symbol = index.resolve(occurrence) if occurrence is not None else None
        if symbol is None:
            return None
        found = []
        for path, use in index.references(symbol):
            if use.role == "declaration" and not params.context.include_declaration:
                continue
            found.append(lsp.Location(server.uri_of(path), features.span_range(
                use.span, server.lines_of(path, snapshot), server.units)))
        return found

    @server.feature(lsp.TEXT_DOCUMENT_COMPLETION,
                    lsp.CompletionOptions(trigger_characters=[":", "(", ",", ">", '"']))
    @guarded(lambda: None)
    def completion(params: lsp.CompletionParams) -> lsp.CompletionList | None:
        uri = params.text_document.uri
        _, index, _, line, column = server.at(uri, params.position)
        doc = server.workspace.get_text_document(uri)
        path = server.path_of(uri)
        folder = path.parent if path.parent.is_dir() else None
        items = features.completions(doc.source, line, column, index, folder)
        return lsp.CompletionList(is_incomplete=False, items=items)

    @server.feature(lsp.TEXT_DOCUMENT_DOCUMENT_SYMBOL)
    @guarded(lambda: [])
    def outline(params: lsp.DocumentSymbolParams) -> list[lsp.DocumentSymbol]:
        snapshot = server.fresh(params.text_document.uri)
        if snapshot is None:
            return []
        path = server.path_of(params.text_document.uri)
        file_index = server.index(snapshot).files.get(path)
        if file_index is None:
            return []
        result = server.checker.syntax_tree(path, snapshot)
        lines = result.text.split("\n") if result is not None else []
        return features.document_symbols(file_index, lines, server.units)

    @server.feature(lsp.TEXT_DOCUMENT_FORMATTING)
    @guarded(lambda: [])
    def formatting(params: lsp.DocumentFormattingParams) -> list[lsp.TextEdit]:
        doc = server.workspace.get_text_document(params.text_document.uri)
        return features.formatting(doc.source, server.units)

    @server.feature(lsp.TEXT_DOCUMENT_CODE_ACTION,
                    lsp.CodeActionOptions(code_action_kinds=[lsp.CodeActionKind.QuickFix]))
    @guarded(lambda: [])
    def code_action(params: lsp.CodeActionParams) -> list[lsp.CodeAction]:
        doc = server.workspace.get_text_document(params.text_document.uri)
        return features.code_actions(params.text_document.uri, doc.source,
                                     params.context.diagnostics)

    return server


def main() -> None:
    """Serve over stdio until the editor says exit (or closes stdin).

    Ctrl-C and SIGTERM end it as they end every command: one line ("interrupted",
    "terminated") and exit 130 or 143, at once. pygls alone would swallow the interrupt and
    exit 0, and then wait for its stdin reader thread, which waits for input that an editor
    that was not asked to stop never sends; the server writes no files, so it leaves at once.
    """
    logging.basicConfig(level=logging.WARNING, format="hitab lsp: %(levelname)s: %(message)s")
    leaving: list[tuple[str, int]] = []
    server = make_server()

    def stop(signum: int, frame: object) -> None:
        leaving.append(("interrupted", 130) if signum == signal.SIGINT else ("terminated", 143))
        server.leaving = True
        raise KeyboardInterrupt  # pygls ends its loop on it

    previous = {}
    if threading.current_thread() is threading.main_thread():
        for number in (signal.SIGINT, signal.SIGTERM):
            previous[number] = signal.signal(number, stop)
    try:
        server.start_io()
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)
    if leaving:
        line, code = leaving[0]
        try:
            sys.stderr.write(line + "\n")
            sys.stderr.flush()
        finally:
            os._exit(code)  # not sys.exit: that would join the reader thread blocked on stdin
