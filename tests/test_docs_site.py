"""The documentation site builds with ``mkdocs build --strict`` (mkdocs.yml, tools/docs_site.py):
no broken link or anchor, no missing API reference, no page left out of the navigation. Then a
few pages are read back: every docs/*.md and notebook is a page, the CLI reference lists every
``hitab`` command, the API page carries ``load_library``'s docstring, and ``hfa`` examples are
highlighted by the package's Pygments lexer."""

from __future__ import annotations

import html
import re
import subprocess
import sys
import time
from pathlib import Path

import click
import pytest

import hitab_dsl
from hitab_dsl.cli.main import cli

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("site")
    start = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--quiet",
         "-f", str(ROOT / "mkdocs.yml"), "-d", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=600,
        env={**__import__("os").environ, "NO_MKDOCS_2_WARNING": "1"})
    took = time.perf_counter() - start
    assert done.returncode == 0, f"mkdocs build --strict failed:\n{done.stdout}\n{done.stderr}"
    # Its time is printed, not asserted (15-25 s here alone; 144 s measured while two
    # full-size experiment workers and the engine check shared the 2 cores): a slow machine
    # is not a failing build. The timeout above catches a hang.
    print(f"site built in {took:.1f} s")
    return out


def page(site: Path, url: str) -> str:
    path = site / url / "index.html"
    assert path.is_file(), f"no page {url}/"
    return path.read_text(encoding="utf-8")


def text_of(page_html: str) -> str:
    body = page_html[page_html.find("<article"):]
    return html.unescape(re.sub(r"<[^>]+>", "", body))


def test_every_doc_and_notebook_is_a_page(site: Path) -> None:
    home = page(site, ".")
    assert "A tour" in home and "Write behaviors as text" in home  # the README
    for doc in sorted((ROOT / "docs").glob("*.md")):
        title = doc.read_text(encoding="utf-8").split("\n", 1)[0].lstrip("# ").strip()
        assert html.escape(title, quote=False) in page(site, doc.stem), doc.name
    for notebook in sorted((ROOT / "notebooks").glob("*.ipynb")):
        assert "jp-Cell" in page(site, f"notebooks/{notebook.stem}"), notebook.name
    assert "%%hfa" in text_of(page(site, "notebooks/01-language-tour"))
    for outside in ("library", "benchmarks"):
        page(site, outside)


def test_links_written_for_a_clone_lead_to_the_pages(site: Path) -> None:
    home = page(site, ".")
    assert 'href="language/"' in home  # docs/language.md in the README
    assert 'href="notebooks/01-language-tour/"' in home
    assert 'src="images/panel.png"' in home and (site / "images" / "panel.png").is_file()
    assert 'href="files/LICENSE"' in home and (site / "files" / "LICENSE").is_file()
    notebooks = page(site, "notebooks")
    assert 'href="01-language-tour/"' in notebooks  # ../notebooks/... in docs/notebooks.md


def test_the_cli_page_lists_every_command_with_its_help(site: Path) -> None:
    cli_page = page(site, "cli")
    ctx = click.Context(cli, info_name="hitab")
    names = []
    for name in cli.list_commands(ctx):
        command = cli.get_command(ctx, name)
        names.append(name)
        if isinstance(command, click.Group):
            names += [f"{name} {sub}" for sub in command.list_commands(ctx)]
    assert len(names) >= 12
    text = text_of(cli_page)
    for name in names:
        assert f'id="hitab-{name.replace(" ", "-")}"' in cli_page, name
        assert f"Usage: hitab {name} [OPTIONS]" in text, name
    assert "--strict" in text and "Treat warnings as errors." in text  # validate's option


def test_the_api_page_has_the_docstrings(site: Path) -> None:
    text = text_of(page(site, "api"))
    first = hitab_dsl.load_library.__doc__.strip().split("\n")[0]
    assert first in text, first
    assert "load_ipython_extension" in text and "%%hfa" in text
    # The docstrings' reStructuredText read as Markdown (tools/docs_site.py, RstDocstrings).
    assert ":func:" not in text and ":mod:" not in text and "pipeline::" not in text
    api = page(site, "api")
    assert re.search(r'<code>=+  =+\nnode attribute meaning', api)  # a table, aligned


def test_hfa_examples_are_highlighted(site: Path) -> None:
    language = page(site, "language")
    blocks = re.findall(r'<div class="language-hfa highlight">(.*?)</div>', language, re.S)
    assert len(blocks) >= 8, len(blocks)
    # Pygments' classes: kd a declaration keyword (hfa, state...), nc the name it declares.
    assert all('<span class="kd">' in block for block in blocks)
    assert '<span class="kd">hfa</span>' in language and '<span class="nc">' in language
    assert '<span class="err">' not in language  # no text the lexer could not read
    assert "gives E2" in language  # hfa-error examples, titled with their code
