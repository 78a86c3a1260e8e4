"""The language server in JupyterLab, in a real browser: a .hfa file opened in JupyterLab is
an HFA document (the hitab-hfa lab extension: its language and file type), jupyterlab-lsp
starts `hitab lsp` for it (the spec, hitab_dsl.lsp.jupyter, found through its entry point),
and a typo typed into the editor is underlined with the server's diagnostic, its message and
hint on hover; the server's hover describes a name; completion offers the library's names;
undoing the typo clears the diagnostic.

JupyterLab runs on 127.0.0.1 with a random port and token in a temporary folder holding a copy
of the forage library; Debian's Chromium is driven by Playwright (tests/test_browser.py's
helpers). A screenshot is kept as an artefact (out/test-artifacts/jupyterlab-lsp.png). Without
Chromium or Playwright the test fails saying how to install them; it is never skipped."""

from __future__ import annotations

import json
import re
import secrets
import shutil
from pathlib import Path

from hitab_dsl.language.highlight import reserved_words
from hitab_dsl.lsp.jupyter import MIME_TYPE, spec

from test_browser import (ARTIFACTS, CHROMIUM, CHROMIUM_ARGS, free_port, require_browser,
                          start_lab, stop_lab, wait_for_lab)

ROOT = Path(__file__).resolve().parents[1]
EXTENSION = ROOT / "editors" / "jupyterlab" / "hitab-hfa"
TYPO = "\nhfa Typo {\n    start state S: Wandr;\n}\n"


def test_the_spec_is_valid_for_jupyter_lsp_and_found_by_its_entry_point() -> None:
    from importlib.metadata import entry_points

    from jupyter_lsp.manager import LANGUAGE_SERVER_SPEC_MAP

    found = [e for e in entry_points(group="jupyter_lsp_spec_v1") if e.name == "hitab"]
    assert [e.value for e in found] == ["hitab_dsl.lsp.jupyter:spec"]
    specs = found[0].load()(None)
    assert list(LANGUAGE_SERVER_SPEC_MAP.iter_errors(specs)) == []
    assert specs == spec() and specs["hitab"]["mime_types"] == [MIME_TYPE]
    assert specs["hitab"]["argv"][1:] == ["-m", "hitab_dsl.cli.entry", "lsp"]


def test_the_lab_extensions_keywords_are_the_languages() -> None:
    source = (EXTENSION / "static" / "remoteEntry.js").read_text(encoding="utf-8")
    words = set()
    for name in ("DECLARATIONS", "TYPES", "CONSTANTS", "KEYWORDS"):
        listed = re.search(rf"var {name} = \[([^\]]*)\]", source)
        assert listed, name
        words |= set(re.findall(r'"([a-z]+)"', listed.group(1)))
    assert words == set(reserved_words())
    package = json.loads((EXTENSION / "package.json").read_text(encoding="utf-8"))
    assert package["jupyterlab"]["_build"] == {"load": "static/remoteEntry.js",
                                               "extension": "./extension"}
    assert f'var MIME = "{MIME_TYPE}"' in source


def test_a_typo_typed_in_jupyterlab_gets_the_servers_diagnostic(tmp_path: Path) -> None:
    require_browser()
    from playwright.sync_api import sync_playwright

    home = tmp_path / "lab"
    (home / "library").mkdir(parents=True)
    for path in (ROOT / "library" / "forage").glob("*.hfa"):
        shutil.copy(path, home / "library" / path.name)
    port, token = free_port(), secrets.token_hex(16)
    lab = start_lab(home, port, token)
    try:
        wait_for_lab(lab, port, token, home)
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=str(CHROMIUM), headless=True,
                                                 args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            page.set_default_timeout(90_000)
            page.goto(f"http://127.0.0.1:{port}/lab/tree/library/forager.hfa?token={token}")
            page.wait_for_selector(".cm-editor .cm-content")
            assert page.evaluate("window.jupyterapp.shell.currentWidget.content.model"
                                 ".mimeType") == MIME_TYPE  # the extension's language
            page.wait_for_function("() => { const s = document.querySelector("
                                   "'.lsp-status-message'); return s && "
                                   "s.textContent.includes('Fully initialized'); }")
            assert page.locator(".cm-lintRange-error").count() == 0  # the library is clean
            highlighted = page.locator(".cm-content span", has_text=re.compile(r"^hfa$"))
            assert highlighted.count() > 0  # keywords are their own spans: highlighted

            page.click(".cm-content")
            page.keyboard.press("Control+End")
            page.keyboard.insert_text(TYPO)
            underline = page.locator(".cm-lintRange-error")
            underline.first.wait_for()
            assert [t.strip() for t in underline.all_inner_texts()] == ["Wandr"]
            underline.first.hover()
            tooltip = page.locator(".cm-tooltip-lint")
            tooltip.wait_for()
            said = tooltip.inner_text()
            assert "unknown behavior or HFA `Wandr`" in said and "Wander" in said, said
            ARTIFACTS.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(ARTIFACTS / "jupyterlab-lsp.png"))

            # The server's hover (jupyterlab-lsp shows it with Control held): a declaration.
            box = page.evaluate("""() => {
                const view = window.jupyterapp.shell.currentWidget.content.editor.editor;
                const text = view.state.doc.toString();
                const at = text.indexOf('state Fetch: ReturnWithBox') + 'state Fetch: '.length;
                const c = view.coordsAtPos(at + 3);
                return {x: c.left, y: (c.top + c.bottom) / 2}; }""")
            page.keyboard.down("Control")
            page.mouse.move(box["x"], box["y"])
            hover = page.locator(".lsp-hover")
            hover.first.wait_for()
            page.keyboard.up("Control")
            assert "ReturnWithBox" in hover.first.inner_text()

            page.click(".cm-content")
            page.keyboard.press("Control+End")
            page.keyboard.insert_text("hfa Typo2 {\n    start state S: Wan")
            page.keyboard.press("Tab")  # jupyterlab-lsp's completer, from the server
            item = page.locator(".jp-Completer-item", has_text="Wander")
            item.first.wait_for()
            page.keyboard.press("Escape")

            for _ in range(2):  # undo both insertions: the file is as it was, and clean
                page.keyboard.press("Control+z")
            page.wait_for_function("() => !document.querySelector('.cm-lintRange-error')")
            browser.close()
    finally:
        stop_lab(lab)
