"""`hitab lsp` end to end: a real LSP client (pytest-lsp) talks to the server over stdio, started
as an editor starts it (`python -m hitab_dsl.cli.main lsp`).

One server for the module, on a copy of library/forage. Diagnostics are compared with what
`hitab validate --format json` says for the same texts; every bad input of the grammar's tests,
random edits and a half-typed file must give diagnostics and never an internal error (the
server logs each to the client as an Error message, and the fixture fails on any).
"""

from __future__ import annotations

import asyncio
import itertools
import json
import os
import random
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import pytest_lsp
from lsprotocol import types as t
from pygls.protocol import default_converter
from pytest_lsp import ClientServerConfig, LanguageClient, client_capabilities
from pytest_lsp.client import DEFAULT_CLIENT_FEATURES, register_lsp_features

from hitab_dsl.cli.main import main as hitab
from hitab_dsl.language.fmt import format_text

from test_bad_inputs import GRAMMAR, LAYOUTS, LIBRARY_FILES, SEMANTICS
from test_input_classes import NUMBER_PLACES

ROOT = Path(__file__).resolve().parents[1]
FORAGE = ROOT / "library" / "forage"

pytestmark = pytest.mark.asyncio(loop_scope="module")


VERSIONS = itertools.count(1)
"""Document versions, unique across the module: a publication names the version it checked."""


class Client(LanguageClient):
    """pytest-lsp's client, keeping which version each publication of diagnostics checked."""

    def __init__(self) -> None:
        super().__init__(converter_factory=default_converter)
        self.checked: dict[str, int | None] = {}  # uri -> version of the last publication
        self.sent: dict[str, int] = {}  # uri -> version of the last open or change
        self.arrivals: dict[str, int] = {}  # uri -> publications received


def make_client() -> Client:
    client = Client()

    def publish(client: Client, params: t.PublishDiagnosticsParams) -> None:
        client.diagnostics[params.uri] = params.diagnostics
        client.checked[params.uri] = params.version
        client.arrivals[params.uri] = client.arrivals.get(params.uri, 0) + 1

    register_lsp_features(client, {**DEFAULT_CLIENT_FEATURES,
                                   t.TEXT_DOCUMENT_PUBLISH_DIAGNOSTICS: publish})
    return client


async def _until(test, what: str, timeout: float = 15.0) -> None:
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout
    while not test():
        assert loop.time() < end, f"no {what} within {timeout} s"
        await asyncio.sleep(0.005)


async def current(client: Client, uri: str) -> list[t.Diagnostic]:
    """The diagnostics of the open document ``uri`` as last opened or changed."""
    await _until(lambda: client.checked.get(uri, -1) == client.sent[uri],
                 f"diagnostics for version {client.sent[uri]} of {uri}")
    return list(client.diagnostics[uri])


def arrivals(client: Client, uri: str) -> int:
    return client.arrivals.get(uri, 0)


async def published(client: Client, uri: str, before: int = 0) -> list[t.Diagnostic]:
    """Diagnostics of a file that is not open, after the ``before``-th publication for it."""
    await _until(lambda: arrivals(client, uri) > before, f"diagnostics for {uri}")
    return list(client.diagnostics[uri])


def open_doc(client: Client, path: Path, text: str) -> str:
    uri = path.as_uri()
    client.sent[uri] = version = next(VERSIONS)
    client.text_document_did_open(t.DidOpenTextDocumentParams(
        t.TextDocumentItem(uri=uri, language_id="hfa", version=version, text=text)))
    return uri


def change(client: Client, uri: str, text: str) -> None:
    client.sent[uri] = version = next(VERSIONS)
    client.text_document_did_change(t.DidChangeTextDocumentParams(
        text_document=t.VersionedTextDocumentIdentifier(version=version, uri=uri),
        content_changes=[t.TextDocumentContentChangeWholeDocument(text=text)]))


@pytest.fixture(scope="module")
def library(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("lsp") / "forage"
    shutil.copytree(FORAGE, folder, ignore=shutil.ignore_patterns("experiments", "traces",
                                                                  "worlds"))
    return folder


@pytest_lsp.fixture(scope="module", config=ClientServerConfig(
    server_command=[sys.executable, "-m", "hitab_dsl.cli.main", "lsp"],
    client_factory=make_client))
async def client(lsp_client: Client, library: Path):
    await lsp_client.initialize_session(t.InitializeParams(
        capabilities=client_capabilities("visual-studio-code"), root_uri=library.as_uri()))
    yield
    await lsp_client.shutdown_session()


@pytest.fixture(autouse=True)
def no_internal_errors(client: Client):
    """Fail any test during which the server logged an internal error."""
    seen = len(client.log_messages)
    yield
    errors = [m.message for m in client.log_messages[seen:] if m.type == t.MessageType.Error]
    assert not errors, "the server logged internal errors:\n" + "\n".join(errors)


# ---- helpers ---------------------------------------------------------------------------------


def close(client: Client, uri: str) -> None:
    client.text_document_did_close(t.DidCloseTextDocumentParams(t.TextDocumentIdentifier(uri)))


def position(text: str, needle: str, offset: int = 0, nth: int = 0) -> t.Position:
    """The LSP position of the ``nth`` ``needle`` in ``text``, plus ``offset`` characters."""
    index = -1
    for _ in range(nth + 1):
        index = text.index(needle, index + 1)
    index += offset
    line = text.count("\n", 0, index)
    return t.Position(line, index - (text.rfind("\n", 0, index) + 1))


def validate_json(folder: Path, capsys: pytest.CaptureFixture[str]) -> list[dict]:
    capsys.readouterr()
    hitab(["validate", "--format", "json", str(folder)])
    return json.loads(capsys.readouterr().out)["diagnostics"]


def as_validated(diagnostic: t.Diagnostic) -> tuple:
    """An LSP diagnostic in the terms of `hitab validate --format json`."""
    hint = diagnostic.data.get("hint") if isinstance(diagnostic.data, dict) else None
    message = diagnostic.message.split("\nhint: ")[0]
    return (diagnostic.code, diagnostic.range.start.line + 1, diagnostic.range.start.character + 1,
            diagnostic.range.end.line + 1, diagnostic.range.end.character + 1, message, hint)


def from_json(found: dict) -> tuple:
    return (found["code"], found["line"], found["column"], found["end_line"],
            found["end_column"], found["message"], found["hint"])


# ---- diagnostics -------------------------------------------------------------------------------


async def test_open_and_change_give_the_validators_diagnostics(
        client: Client, library: Path, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    path = library / "forager.hfa"
    text = path.read_text(encoding="utf-8")
    uri = open_doc(client, path, text)
    assert await current(client, uri) == []
    # An unsaved typo: the buffer is checked, not the file on disk.
    typo = text.replace("start state Ahead: Forward;", "start state Ahead: Forwrd;").replace(
        "state GiveUp: Forward raises failed;", "state GiveUp: Forward raises faild;")
    change(client, uri, typo)
    got = await current(client, uri)
    # The same text validated from disk by `hitab validate --format json`.
    copy = tmp_path / "forage"
    shutil.copytree(library, copy)
    (copy / "forager.hfa").write_text(typo, encoding="utf-8")
    expected = [from_json(d) for d in validate_json(copy, capsys)
                if Path(d["path"]).name == "forager.hfa"]
    assert len(expected) == 4  # two errors, and two warnings that follow from the second
    assert sorted(as_validated(d) for d in got) == sorted(expected)
    assert all(d.source == "hitab" for d in got)
    severities = {d.code: d.severity for d in got}
    assert severities["E202"] == t.DiagnosticSeverity.Error
    assert severities["W222"] == t.DiagnosticSeverity.Warning
    assert "hint: did you mean `Forward`?" in got[0].message
    # Fixed again: the diagnostics go away.
    change(client, uri, text)
    assert await current(client, uri) == []
    close(client, uri)


async def test_a_change_rechecks_the_files_that_import_it(client: Client,
                                                          library: Path) -> None:
    world = library / "world.hfa"
    text = world.read_text(encoding="utf-8")
    uri = open_doc(client, world, text)
    await current(client, uri)
    forager = (library / "forager.hfa").as_uri()  # not open: it imports world.hfa
    before = arrivals(client, forager)
    change(client, uri, text.replace("behavior RotateLeft;", "behavior TurnLeft;"))
    got = await published(client, forager, before)
    assert got and {d.code for d in got} == {"E202"}
    assert all("RotateLeft" in d.message for d in got)
    before = arrivals(client, forager)
    change(client, uri, text)
    assert await published(client, forager, before) == []
    close(client, uri)


# ---- navigation ------------------------------------------------------------------------------


async def test_hover_shows_the_declaration_its_type_and_doc_comment(client: Client,
                                                                    library: Path) -> None:
    path = library / "forager.hfa"
    text = path.read_text(encoding="utf-8")
    uri = open_doc(client, path, text)
    doc = t.TextDocumentIdentifier(uri)
    feature = await client.text_document_hover_async(t.HoverParams(
        doc, position(text, "DirectionTo(X)", 3)))
    assert feature is not None
    shown = feature.contents.value
    assert "feature DirectionTo(X: target): angle;" in shown
    assert "range [-3.14159, 3.14159]" in shown and "world.hfa:30" in shown
    assert "Bearing of X relative to the agent's heading" in shown  # its doc comment
    hfa = await client.text_document_hover_async(t.HoverParams(
        doc, position(text, "Approach: Goto(", 11)))
    assert hfa is not None
    shown = hfa.contents.value
    assert "hfa Goto(X: target)" in shown
    assert "start `Ahead` (Forward)" in shown and "`TurnLeft` (RotateLeft)" in shown
    assert "Rotate until X is within 0.3 rad" in shown
    nothing = await client.text_document_hover_async(t.HoverParams(doc, t.Position(0, 0)))
    assert nothing is None  # a comment
    flag = await client.text_document_hover_async(t.HoverParams(
        doc, position(text, "raises failed", 8)))
    assert flag is not None and "built-in flag" in flag.contents.value
    close(client, uri)
    world_path = library / "world.hfa"
    world_text = world_path.read_text(encoding="utf-8")
    uri = open_doc(client, world_path, world_text)
    world = await client.text_document_hover_async(t.HoverParams(
        t.TextDocumentIdentifier(uri), position(world_text, "world forage", 7)))
    assert world is not None
    assert "`ReleaseBoxAndFinish`" in world.contents.value  # what the world implements
    assert "`NearestVisibleBox`" in world.contents.value
    close(client, uri)


async def test_a_library_opened_through_a_symlinked_folder(client: Client, library: Path,
                                                           tmp_path: Path) -> None:
    """Diagnostics and answers go to the URIs the editor used, whatever the loader resolves."""
    link = tmp_path / "linked"
    link.symlink_to(library, target_is_directory=True)
    path = link / "forager.hfa"
    text = path.read_text(encoding="utf-8")
    uri = open_doc(client, path, text.replace("start state Cruise: Forward;",
                                              "start state Cruise: Forwrd;"))
    (diagnostic,) = await current(client, uri)
    assert diagnostic.code == "E202"
    hover = await client.text_document_hover_async(t.HoverParams(
        t.TextDocumentIdentifier(uri), position(text, "DirectionTo(X)", 3)))
    assert hover is not None and "feature DirectionTo" in hover.contents.value
    close(client, uri)


async def test_hover_on_a_target_shows_the_comment_after_it(client: Client,
                                                            library: Path) -> None:
    path = library / "forager.hfa"
    text = path.read_text(encoding="utf-8")
    uri = open_doc(client, path, text)
    hover = await client.text_document_hover_async(t.HoverParams(
        t.TextDocumentIdentifier(uri), position(text, "Goto(Deposit)", 6)))
    assert hover is not None
    assert "target Deposit;" in hover.contents.value
    assert "the known collection point" in hover.contents.value  # `target Deposit;  // ...`
    close(client, uri)


async def test_positions_count_utf16_code_units(client: Client, library: Path) -> None:
    """LSP's default encoding: an emoji before a name is two code units, not one character."""
    path = library / "emoji.hfa"
    prefix = 'import "world.hfa";\nhfa Smile {\n    start state S: /* 😀😀 */ '
    text = prefix + "Forwrd;\n}\n"
    uri = open_doc(client, path, text)
    (diagnostic,) = await current(client, uri)
    before = prefix.split("\n")[-1]
    start = len(before.encode("utf-16-le")) // 2
    assert len(before) == start - 2  # the two emoji count twice
    assert diagnostic.range.start == t.Position(2, start)
    assert diagnostic.range.end == t.Position(2, start + len("Forwrd"))
    change(client, uri, prefix + "Forward;\n}\n")
    assert await current(client, uri) == []
    hover = await client.text_document_hover_async(t.HoverParams(
        t.TextDocumentIdentifier(uri), t.Position(2, start + 3)))
    assert hover is not None and "behavior Forward;" in hover.contents.value
    assert hover.range == t.Range(t.Position(2, start), t.Position(2, start + len("Forward")))
    close(client, uri)


async def test_a_client_that_counts_utf8_gets_utf8_positions(library: Path) -> None:
    """A client may offer UTF-8 positions (Neovim does); the server then counts bytes."""
    other = make_client()
    await other.start_io(sys.executable, "-m", "hitab_dsl.cli.main", "lsp")
    try:
        capabilities = client_capabilities("visual-studio-code")
        capabilities.general = t.GeneralClientCapabilities(
            position_encodings=[t.PositionEncodingKind.Utf8])
        reply = await other.initialize_session(t.InitializeParams(
            capabilities=capabilities, root_uri=library.as_uri()))
        assert reply.capabilities.position_encoding == t.PositionEncodingKind.Utf8
        prefix = 'import "world.hfa";\nhfa Smile {\n    start state S: /* é😀 */ '
        uri = open_doc(other, library / "emoji8.hfa", prefix + "Forwrd;\n}\n")
        (diagnostic,) = await current(other, uri)
        start = len(prefix.split("\n")[-1].encode("utf-8"))
        assert diagnostic.range.start == t.Position(2, start)
        change(other, uri, prefix + "Forward;\n}\n")
        assert await current(other, uri) == []
        hover = await other.text_document_hover_async(t.HoverParams(
            t.TextDocumentIdentifier(uri), t.Position(2, start + 2)))
        assert hover is not None and "behavior Forward;" in hover.contents.value
        assert hover.range == t.Range(t.Position(2, start), t.Position(2, start + 7))
        errors = [m for m in other.log_messages if m.type == t.MessageType.Error]
        assert not errors
        await other.shutdown_session()
    finally:
        await other.stop()


async def test_definition_across_files_and_of_an_import(client: Client,
                                                        library: Path) -> None:
    path = library / "forager.hfa"
    text = path.read_text(encoding="utf-8")
    uri = open_doc(client, path, text)
    doc = t.TextDocumentIdentifier(uri)
    found = await client.text_document_definition_async(t.DefinitionParams(
        doc, position(text, "DirectionTo(X)", 2)))
    assert found is not None and len(found) == 1
    world = (library / "world.hfa").read_text(encoding="utf-8")
    assert found[0].uri == (library / "world.hfa").as_uri()
    assert found[0].range.start == position(world, "feature DirectionTo", 8)
    state = await client.text_document_definition_async(t.DefinitionParams(
        doc, position(text, "-> TurnLeft", 4)))
    assert state is not None and state[0].uri == uri
    assert state[0].range.start == position(text, "TurnLeft: RotateLeft")
    imported = await client.text_document_definition_async(t.DefinitionParams(
        doc, position(text, '"world.hfa"', 3)))
    assert imported is not None and imported[0].uri == (library / "world.hfa").as_uri()
    close(client, uri)


async def references(client: Client, uri: str, at: t.Position) -> list[tuple[str, int]]:
    found = await client.text_document_references_async(t.ReferenceParams(
        text_document=t.TextDocumentIdentifier(uri), position=at,
        context=t.ReferenceContext(include_declaration=True)))
    assert found is not None
    return sorted((Path(loc.uri[len("file://"):]).name, loc.range.start.line) for loc in found)


async def test_references_find_every_use_across_the_library(client: Client,
                                                            library: Path) -> None:
    path = library / "forager.hfa"
    text = path.read_text(encoding="utf-8")
    uri = open_doc(client, path, text)
    # Every `Deposit` written outside comments and strings, in every file of the library.
    expected = []
    for file in sorted(library.glob("*.hfa")):
        for number, line in enumerate(file.read_text(encoding="utf-8").split("\n")):
            code = re.sub(r'"[^"]*"', '""', line.split("//")[0])
            expected += [(file.name, number)] * len(re.findall(r"\bDeposit\b", code))
    assert len({name for name, _ in expected}) >= 3
    assert await references(client, uri, position(text, "Goto(Deposit)", 6)) == expected
    close(client, uri)


async def test_references_follow_the_scopes(client: Client, library: Path) -> None:
    """A controller's own `Goto` is not the agents' `Goto`; what a controller directs is its
    subordinates' behavior."""
    path = library / "controllers.hfa"
    text = path.read_text(encoding="utf-8")
    uri = open_doc(client, path, text)
    lines = text.split("\n")
    level1_goto = await references(client, uri, position(text, "hfa Goto(X", 5))
    # ForageL1's Goto: declared in ForageL1, directed by ForageLN (over ForageL1 | ForageLN).
    assert [lines[n].strip()[:30] for _, n in level1_goto] == [
        "hfa Goto(X: target) {", "state Converge: direct Goto(Bi", "state Converge: direct Goto(Bi",
        "start state Go: direct Goto(X)"]
    # The agents' Goto: used in forager.hfa only, never by the controllers.
    forager = library / "forager.hfa"
    other = open_doc(client, forager, forager.read_text(encoding="utf-8"))
    agents = await references(client, other, position(forager.read_text(encoding="utf-8"),
                                                      "hfa Goto", 5))
    assert agents and {name for name, _ in agents} == {"forager.hfa"}
    close(client, other)
    close(client, uri)


async def test_document_symbols_outline_the_file(client: Client, library: Path) -> None:
    path = library / "forager.hfa"
    text = path.read_text(encoding="utf-8")
    uri = open_doc(client, path, text)
    symbols = await client.text_document_document_symbol_async(t.DocumentSymbolParams(
        t.TextDocumentIdentifier(uri)))
    assert symbols is not None
    top = [s.name for s in symbols]
    assert top == re.findall(r"^(?:agent|hfa) (\w+)", text, re.M)
    goto = next(s for s in symbols if s.name == "Goto")
    assert goto.kind == t.SymbolKind.Class
    assert [c.name for c in goto.children] == ["X", "bearing", "Ahead", "TurnLeft", "TurnRight"]
    close(client, uri)


# ---- completion --------------------------------------------------------------------------------


async def completion_labels(client: Client, uri: str, at: t.Position) -> set[str]:
    result = await client.text_document_completion_async(t.CompletionParams(
        t.TextDocumentIdentifier(uri), at))
    assert result is not None
    items = result.items if isinstance(result, t.CompletionList) else result
    return {item.label for item in items}


async def test_completion_offers_the_names_valid_at_the_cursor(client: Client,
                                                               library: Path) -> None:
    path = library / "forager.hfa"
    text = path.read_text(encoding="utf-8")
    uri = open_doc(client, path, text)
    # After `state X:` behaviors and HFAs, not features.
    labels = await completion_labels(client, uri, position(text, "Ahead: Forward", 7))
    assert {"Forward", "RotateLeft", "Goto", "Wander", "ReturnWithBox"} <= labels
    assert not labels & {"DistanceTo", "Deposit", "bearing"}
    # In a condition: the HFA's aliases and features, not behaviors.
    labels = await completion_labels(client, uri, position(text, "bearing > 0.3", 0))
    assert {"bearing", "DirectionTo", "not", "raised"} <= labels
    assert "Forward" not in labels
    # An argument: targets and the HFA's parameters.
    labels = await completion_labels(client, uri, position(text, "DirectionTo(X)", 12))
    assert {"X", "Deposit", "NearestVisibleBox"} <= labels
    assert "Forward" not in labels
    # After `->`: the HFA's states only.
    labels = await completion_labels(client, uri, position(text, "-> TurnLeft", 3))
    assert labels == {"Ahead", "TurnLeft", "TurnRight"}
    close(client, uri)
    # A learned tree's test, nested in an `else`: the HFA's features again.
    trained = library / "goto_trained.hfa"
    text = trained.read_text(encoding="utf-8")
    uri = open_doc(client, trained, text)
    labels = await completion_labels(client, uri, position(text, "if bearing <= 0.2", 3))
    assert {"bearing", "DirectionTo"} <= labels and "Forward" not in labels
    close(client, uri)


async def test_completion_in_a_layout(client: Client, library: Path) -> None:
    path = library / "layouts.hfa"
    text = path.read_text(encoding="utf-8")
    uri = open_doc(client, path, text)
    # `level N: ` names an agent kind or a controller.
    labels = await completion_labels(client, uri, position(text, "level 1: ForageL1", 9))
    assert {"Forager", "ForageL1", "ForageLN"} <= labels and "Forage" not in labels
    # A controller's level runs one of the controller's own HFAs.
    labels = await completion_labels(client, uri, position(text, "runs ControlForage", 5))
    assert {"ControlForage", "ControlForageTrained"} <= labels
    close(client, uri)


async def test_completion_in_a_half_typed_file(client: Client, library: Path) -> None:
    path = library / "scratch.hfa"
    text = 'import "world.hfa";\n\nhfa Fetch(T: target) {\n    features d = DistanceTo(T);\n'
    uri = open_doc(client, path, text)
    diagnostics = await current(client, uri)
    assert diagnostics and diagnostics[0].code == "E104"  # the file ended inside `hfa Fetch`
    typed = text + "    start state Go: "
    change(client, uri, typed)
    labels = await completion_labels(client, uri, position(typed, "Go: ", 4))
    assert {"Forward", "Goto", "Wander"} <= labels
    typed += "Goto(T);\n    from Go { d < 5 -> "
    change(client, uri, typed)
    labels = await completion_labels(client, uri, position(typed, "-> ", 3))
    assert "Go" in labels
    typed += "Go; }\n    from Go { "
    change(client, uri, typed)
    labels = await completion_labels(client, uri, position(typed, "from Go { ", 10, nth=1))
    assert {"d", "DistanceTo", "ICanSeeABox"} <= labels
    close(client, uri)


# ---- formatting and quick fixes ----------------------------------------------------------------


async def test_formatting_is_hitab_fmt(client: Client, library: Path) -> None:
    path = library / "messy.hfa"
    messy = 'import "world.hfa";\nhfa   Spin{start state S:RotateLeft;   // turn\n}\n'
    uri = open_doc(client, path, messy)
    edits = await client.text_document_formatting_async(t.DocumentFormattingParams(
        t.TextDocumentIdentifier(uri), t.FormattingOptions(tab_size=4, insert_spaces=True)))
    assert edits is not None and len(edits) == 1
    assert edits[0].range.start == t.Position(0, 0)
    assert edits[0].new_text == format_text(messy)
    broken = messy.replace("}", "")
    change(client, uri, broken)
    edits = await client.text_document_formatting_async(t.DocumentFormattingParams(
        t.TextDocumentIdentifier(uri), t.FormattingOptions(tab_size=4, insert_spaces=True)))
    assert not edits  # never a guess at broken code
    close(client, uri)


async def test_code_action_applies_the_one_fix_a_hint_names(client: Client,
                                                             library: Path) -> None:
    path = library / "forager.hfa"
    text = path.read_text(encoding="utf-8")
    typo = text.replace("start state Cruise: Forward;", "start state Cruise: Forwrd;")
    assert typo != text
    uri = open_doc(client, path, typo)
    diagnostics = await current(client, uri)
    assert [d.code for d in diagnostics] == ["E202"]
    actions = await client.text_document_code_action_async(t.CodeActionParams(
        t.TextDocumentIdentifier(uri), diagnostics[0].range,
        t.CodeActionContext(diagnostics=diagnostics)))
    assert actions is not None and len(actions) == 1
    action = actions[0]
    assert isinstance(action, t.CodeAction) and action.kind == t.CodeActionKind.QuickFix
    assert action.edit is not None and action.edit.changes is not None
    (edit,) = action.edit.changes[uri]
    assert edit.new_text == "Forward" and edit.range == diagnostics[0].range
    lines = typo.split("\n")
    row = lines[edit.range.start.line]
    lines[edit.range.start.line] = (row[: edit.range.start.character] + edit.new_text
                                    + row[edit.range.end.character:])
    assert "\n".join(lines) == text
    # A hint that names two names is no single fix: no action.
    two = text.replace("state SpinLeft: RotateLeft;", "state SpinLeft: RotateLefft;")
    change(client, uri, two)
    diagnostics = await current(client, uri)
    assert "`RotateLeft` or `RotateRight`" in diagnostics[0].message
    actions = await client.text_document_code_action_async(t.CodeActionParams(
        t.TextDocumentIdentifier(uri), diagnostics[0].range,
        t.CodeActionContext(diagnostics=diagnostics)))
    assert not actions
    close(client, uri)


async def test_code_action_adds_a_missing_import(client: Client, library: Path) -> None:
    path = library / "noimport.hfa"
    text = "hfa Spin {\n    start state S: RotateLeft;\n}\n"
    uri = open_doc(client, path, text)
    diagnostics = await current(client, uri)
    assert [d.code for d in diagnostics] == ["E202"] and "not visible" in diagnostics[0].message
    actions = await client.text_document_code_action_async(t.CodeActionParams(
        t.TextDocumentIdentifier(uri), diagnostics[0].range,
        t.CodeActionContext(diagnostics=diagnostics)))
    assert actions is not None and len(actions) == 1
    (edit,) = actions[0].edit.changes[uri]  # type: ignore[union-attr]
    assert edit.new_text == 'import "world.hfa";\n' and edit.range.start == t.Position(0, 0)
    change(client, uri, edit.new_text + text)
    assert await current(client, uri) == []
    close(client, uri)


# ---- never a dead server -----------------------------------------------------------------------


def _bad_inputs() -> list[tuple[str, object, str, str, str | None]]:
    """(id, source, code, file, what to load) of every case of the grammar's bad-input tests."""
    out = []
    for param in GRAMMAR + SEMANTICS + LAYOUTS + LIBRARY_FILES:
        source, code, _line, _column, _message, _hint, _related, file, load = param.values
        if code == "E408" or load is not None and load.endswith("missing.hfa"):
            continue  # an empty folder, a file that is not there: nothing an editor opens
        out.append((param.id, source, code, file, load))
    for place, text in sorted(NUMBER_PLACES.items()):  # 0.999...: a fine number, a bad sum
        out.append((f"number-{place}", text, "E215" if place == "probability" else "E110",
                    "t.hfa", None))
    depth = 20_000
    for kind, text in (("parentheses", "behavior F;\nfeature B: boolean;\nhfa H { features B; "
                        "start state S: F; from S { " + "(" * depth + "B" + ")" * depth
                        + " -> S; } }\n"),
                       ("not", "behavior F;\nfeature B: boolean;\nhfa H { features B; start "
                        "state S: F; from S { " + "not " * depth + "B -> S; } }\n"),
                       ("braces", "{" * depth + "}" * depth)):
        out.append((f"nesting-{kind}", text, "E107", "t.hfa", None))
    return out


async def test_every_bad_input_gives_its_diagnostic(client: Client,
                                                    tmp_path: Path) -> None:
    cases = _bad_inputs()
    assert len(cases) > 100
    failures = []
    for number, (name, source, code, file, load) in enumerate(cases):
        folder = tmp_path / f"case{number:03d}"
        folder.mkdir()
        if isinstance(source, str):  # an unsaved buffer that never touches the disk
            target = folder / file
            uri = open_doc(client, target, source)
            shown = None
        else:  # files on disk (bytes, several files, directories): open one, check them all
            files = source if isinstance(source, dict) else {"t.hfa": source}
            for relative, content in files.items():
                where = folder / relative
                if content is None:
                    where.mkdir(parents=True, exist_ok=True)
                else:
                    where.parent.mkdir(parents=True, exist_ok=True)
                    where.write_bytes(content if isinstance(content, bytes)
                                      else content.encode("utf-8"))
            opened = folder / (load or "opened.hfa")
            if not (opened.is_file() and opened.suffix == ".hfa"):
                opened = folder / "opened.hfa"
            text = opened.read_text(encoding="utf-8", errors="replace") \
                if opened.is_file() else "behavior Opened;\n"
            uri = open_doc(client, opened, text)
            shown = (folder / file).as_uri()
        diagnostics = await (current(client, uri) if shown is None
                             else published(client, shown))
        if code not in {d.code for d in diagnostics}:
            failures.append(f"{name}: expected {code}, got {[d.code for d in diagnostics]}")
        # Every request on the broken text answers (empty or not), none fails.
        doc = t.TextDocumentIdentifier(uri)
        await client.text_document_hover_async(t.HoverParams(doc, t.Position(0, 3)))
        await client.text_document_completion_async(t.CompletionParams(doc, t.Position(0, 5)))
        await client.text_document_document_symbol_async(t.DocumentSymbolParams(doc))
        await client.text_document_formatting_async(t.DocumentFormattingParams(
            doc, t.FormattingOptions(tab_size=4, insert_spaces=True)))
        close(client, uri)
    assert not failures, "\n".join(failures)


async def test_random_edits_never_kill_the_server(client: Client, library: Path,
                                                  capsys: pytest.CaptureFixture[str],
                                                  tmp_path: Path) -> None:
    path = library / "forager.hfa"
    text = path.read_text(encoding="utf-8")
    uri = open_doc(client, path, text)
    await current(client, uri)
    rng = random.Random(24)
    pieces = ["{", "}", "(", ")", ";", '"', "/*", "//", "->", ":", "state", "hfa", "\x00",
              "\ud800", "é", "😀", "\r", "\t", "9" * 400, "not not", "=", ",", "\n"]
    doc = t.TextDocumentIdentifier(uri)
    edited = text
    for step in range(60):
        start = rng.randrange(len(edited) + 1)
        end = min(len(edited), start + rng.choice([0, 0, 1, 3, 20]))
        edited = edited[:start] + rng.choice(pieces + [""]) + edited[end:]
        change(client, uri, edited)
        if step % 3 == 0:  # a request on the text as it is now
            line = rng.randrange(edited.count("\n") + 1)
            at = t.Position(line, rng.randrange(0, 40))
            await client.text_document_hover_async(t.HoverParams(doc, at))
            await client.text_document_completion_async(t.CompletionParams(doc, at))
            await client.text_document_definition_async(t.DefinitionParams(doc, at))
            await client.text_document_document_symbol_async(t.DocumentSymbolParams(doc))
    # Settled: what it shows for the last text is what the validator says (from the same text
    # on disk; a lone surrogate cannot be written, so it is checked as U+FFFD, as the server does).
    change(client, uri, edited + "\n")
    got = await current(client, uri)
    copy = tmp_path / "forage"
    shutil.copytree(library, copy)
    saved = (edited + "\n").encode("utf-8", "surrogatepass").decode("utf-8", "replace")
    (copy / "forager.hfa").write_text(saved, encoding="utf-8", newline="")
    expected = [from_json(d) for d in validate_json(copy, capsys)
                if Path(d["path"]).name == "forager.hfa"]
    assert sorted(as_validated(d)[:5] for d in got) == sorted(e[:5] for e in expected)
    close(client, uri)
    # Still alive and answering.
    uri = open_doc(client, path, text)
    hover = await client.text_document_hover_async(t.HoverParams(
        t.TextDocumentIdentifier(uri), position(text, "hfa Goto", 5)))
    assert hover is not None
    close(client, uri)


async def test_hitab_lsp_is_in_the_cli() -> None:
    from click.testing import CliRunner

    from hitab_dsl.cli.main import cli

    result = CliRunner().invoke(cli, ["lsp", "--help"])
    assert result.exit_code == 0 and "language server" in result.output
    # Without pygls: one line saying what to install, exit 1, no traceback.
    missing = subprocess.run([sys.executable, "-c", "import sys; sys.modules['pygls'] = None; "
                              "from hitab_dsl.cli.main import main; sys.exit(main(['lsp']))"],
                             capture_output=True, text=True, stdin=subprocess.DEVNULL)
    assert missing.returncode == 1, missing.stderr
    assert "hitab_dsl[lsp]" in missing.stderr and "Traceback" not in missing.stderr


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
async def test_a_fifo_or_a_symlink_loop_in_the_folder_does_not_hang_the_server(
        client: Client, tmp_path: Path) -> None:
    os.mkfifo(tmp_path / "pipe.hfa")
    (tmp_path / "loop.hfa").symlink_to(tmp_path / "loop.hfa")
    (tmp_path / "folder.hfa").mkdir()
    uri = open_doc(client, tmp_path / "a.hfa", "behavior F;\n")
    await current(client, uri)
    pipe = await published(client, (tmp_path / "pipe.hfa").as_uri())
    assert [d.code for d in pipe] == ["E401"] and "FIFO" in pipe[0].message
    loop = await published(client, (tmp_path / "loop.hfa").as_uri())
    assert [d.code for d in loop] == ["E401"] and "symlink loop" in loop[0].message
    folder = await published(client, (tmp_path / "folder.hfa").as_uri())
    assert [d.code for d in folder] == ["E401"] and "directory" in folder[0].message
    close(client, uri)


async def test_ctrl_c_sigterm_and_a_closed_stdin_end_the_server_cleanly() -> None:
    """As every command (BAD-INPUTS 54): Ctrl-C exits 130, SIGTERM 143, within a second or two,
    one line and no traceback; the editor closing stdin ends it with 0."""
    import signal

    started = [subprocess.Popen([sys.executable, "-m", "hitab_dsl.cli.main", "lsp"],
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE) for _ in range(3)]
    for process in started:  # serving: it answered `initialize` (a signal in start-up is the CLI's)
        assert process.stdin is not None and process.stdout is not None
        body = json.dumps({"jsonrpc": "2.0", "id": 1, "method": "initialize",
                           "params": {"processId": None, "rootUri": None, "capabilities": {}}})
        process.stdin.write(f"Content-Length: {len(body)}\r\n\r\n{body}".encode())
        process.stdin.flush()
        length = 0
        while (header := process.stdout.readline().strip()):
            if header.lower().startswith(b"content-length:"):
                length = int(header.split(b":")[1])
        assert json.loads(process.stdout.read(length))["id"] == 1
    interrupted, terminated, closed = started
    interrupted.send_signal(signal.SIGINT)
    terminated.send_signal(signal.SIGTERM)
    assert closed.stdin is not None
    closed.stdin.close()
    for process, code, line in ((interrupted, 130, "interrupted"),
                                (terminated, 143, "terminated"), (closed, 0, "")):
        try:
            process.wait(timeout=5)
        finally:
            process.kill()
        assert process.stderr is not None
        stderr = process.stderr.read().decode()
        assert process.returncode == code, stderr
        assert stderr.strip() == line


async def test_a_replaced_check_leaves_no_cyclic_garbage() -> None:
    """The server freezes what checks leave and collects only when idle, so an old check must
    be freed by reference counting alone: `release` breaks the HFA -> library back-reference,
    the one cycle a check makes (without it: hundreds of objects a check, megabytes at 20,000
    lines, until a full collection)."""
    import gc

    from hitab_dsl.lsp.workspace import Checker, absolute, release

    checker = Checker()
    path = absolute(FORAGE / "forager.hfa")
    text = path.read_text(encoding="utf-8")
    old = checker.check(path, {path: text})
    gc.collect()
    new = checker.check(path, {path: text + "// edited\n"})
    assert new.library.hfa("Goto").library is new.library  # notebooks draw HFAs through it
    release(old)
    del old
    assert gc.collect() == 0


def apply(text: str, edit: t.TextEdit) -> str:
    """``text`` with one single-line edit applied (positions in UTF-16, as the tests' texts are
    ASCII on the edited lines)."""
    lines = text.split("\n")
    start, end = edit.range.start, edit.range.end
    assert start.line == end.line
    row = lines[start.line]
    lines[start.line] = row[: start.character] + edit.new_text + row[end.character:]
    return "\n".join(lines)


async def test_every_one_fix_hint_of_the_bad_inputs_is_a_quick_fix_that_fixes_it(
        client: Client, tmp_path: Path) -> None:
    """Each bad input whose hint names one fix gets a quick fix; applied, that mistake is gone."""
    fixed = 0
    for number, param in enumerate(GRAMMAR + SEMANTICS + LAYOUTS):
        source, code = param.values[0], param.values[1]
        if not isinstance(source, str):
            continue
        folder = tmp_path / f"case{number:03d}"
        folder.mkdir()
        uri = open_doc(client, folder / "t.hfa", source)
        diagnostics = await current(client, uri)
        for diagnostic in diagnostics:
            hint = (diagnostic.data or {}).get("hint") or ""
            if not re.fullmatch(r"(names are case-sensitive: )?did you mean `[^`]+`\?", hint):
                continue
            actions = await client.text_document_code_action_async(t.CodeActionParams(
                t.TextDocumentIdentifier(uri), diagnostic.range,
                t.CodeActionContext(diagnostics=[diagnostic])))
            assert actions and len(actions) == 1, (param.id, hint)
            (edit,) = actions[0].edit.changes[uri]  # type: ignore[union-attr]
            change(client, uri, apply(source, edit))
            after = await current(client, uri)
            assert not [d for d in after if d.code == diagnostic.code
                        and d.range.start == diagnostic.range.start], (param.id, after)
            fixed += 1
            break
        close(client, uri)
    assert fixed >= 15
