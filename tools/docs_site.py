"""MkDocs hooks of the documentation site (mkdocs.yml; `bash tools/bootstrap.sh docs`).

The site is the repository's own Markdown, nothing copied by hand:

- ``docs/*.md`` as they are (``docs/`` is the site's folder); the README as the home page,
  ``library/README.md`` and ``benchmarks/README.md`` beside them, and every notebook under
  ``notebooks/`` (rendered by mkdocs-jupyter, never executed), all read in place;
- the CLI reference, generated at build time from the ``hitab`` click commands' own help, and
  the Python API page, whose ``:::`` blocks mkdocstrings fills from the docstrings;
- links are written for a clone (``docs/language.md`` in the README, ``../notebooks/...`` in
  ``docs/``); each is rewritten to where that file is on the site, and any other file of the
  repository a page links to (``LICENSE``, the grammar, a result's figure) is copied in under
  ``files/``. A link to nothing stays as written, so ``mkdocs build --strict`` fails on it;
- ``hfa-error CODE`` examples (which tests/test_docs.py checks give CODE) highlight as ``hfa``.
"""

from __future__ import annotations

import posixpath
import re
from pathlib import Path

import griffe
from mkdocs.plugins import event_priority
from mkdocs.structure.files import File, Files

ROOT = Path(__file__).resolve().parents[1]

#: Pages outside docs/: repository path -> where it is on the site.
OUTSIDE = {"README.md": "index.md", "library/README.md": "library.md",
           "benchmarks/README.md": "benchmarks.md"}
LINK = re.compile(r"(!?\[[^\]]*\]\()([^)\s]+)(\))")
ERROR_FENCE = re.compile(r"^```hfa-error ([EW]\d{3})$", re.M)

#: site path -> repository path of every page and copied file (filled by on_files).
_repo_of: dict[str, str] = {}


def _site_of(repo: str) -> str | None:
    if repo in OUTSIDE:
        return OUTSIDE[repo]
    if repo.startswith("docs/"):
        return repo[len("docs/"):]
    if repo.startswith("notebooks/") and repo.endswith(".ipynb"):
        return repo
    return None


def _links(text: str, page_repo: str) -> list[str]:
    """The repository paths of the relative links of ``text`` (a page at ``page_repo``)."""
    found = []
    for match in LINK.finditer(text):
        target = match.group(2).split("#", 1)[0]
        if not target or ":" in target:
            continue
        found.append(posixpath.normpath(posixpath.join(posixpath.dirname(page_repo), target)))
    return found


@event_priority(100)  # before mkdocs-jupyter's, which turns the notebooks added here into pages
def on_files(files: Files, config) -> Files:
    _repo_of.clear()
    for file in files:
        _repo_of[file.src_uri] = "docs/" + file.src_uri
    for repo, site in OUTSIDE.items():
        files.append(File.generated(config, site, abs_src_path=str(ROOT / repo)))
        _repo_of[site] = repo
    # The notebooks as plain files of a source folder (the checkout): mkdocs-jupyter reads a
    # notebook from its source folder, which a generated file does not have.
    for notebook in sorted((ROOT / "notebooks").glob("*.ipynb")):
        repo = notebook.relative_to(ROOT).as_posix()
        files.append(File(repo, src_dir=str(ROOT), dest_dir=config["site_dir"],
                          use_directory_urls=config["use_directory_urls"]))
        _repo_of[repo] = repo
    # Files of the repository that pages link to and the site has no place for: copied in.
    pages = [repo for repo in _repo_of.values() if repo.endswith(".md")]
    for page in pages:
        text = (ROOT / page).read_text(encoding="utf-8")
        for repo in _links(text, page):
            if _site_of(repo) is None and (ROOT / repo).is_file() \
                    and f"files/{repo}" not in _repo_of:
                files.append(File.generated(config, f"files/{repo}",
                                            abs_src_path=str(ROOT / repo)))
                _repo_of[f"files/{repo}"] = repo
    files.append(File.generated(config, "cli.md", content=cli_markdown()))
    files.append(File.generated(config, "api.md", content=api_markdown()))
    return files


def on_page_markdown(markdown: str, page, config, files: Files) -> str:
    here = page.file.src_uri
    page_repo = _repo_of.get(here)
    if page_repo is None:  # a generated page: its links are the site's already
        return markdown
    where = {repo: site for site, repo in _repo_of.items()}

    def rewrite(match: re.Match) -> str:
        target = match.group(2)
        path, _, anchor = target.partition("#")
        if not path or ":" in path:
            return match.group(0)
        repo = posixpath.normpath(posixpath.join(posixpath.dirname(page_repo), path))
        site = _site_of(repo) or where.get(repo)
        if site is None:
            return match.group(0)  # left for mkdocs to report
        relative = posixpath.relpath(site, posixpath.dirname(here) or ".")
        return match.group(1) + relative + (f"#{anchor}" if anchor else "") + match.group(3)

    markdown = LINK.sub(rewrite, markdown)
    return ERROR_FENCE.sub(lambda m: f'```hfa title="gives {m.group(1)}"', markdown)


# ---- the generated pages ------------------------------------------------------------------


def cli_markdown() -> str:
    """Every command of ``hitab``, with the help ``hitab COMMAND --help`` prints."""
    import click

    from hitab_dsl.cli.main import cli

    out = ["# Command-line reference", "",
           "Every `hitab` command with the help it prints (`hitab COMMAND --help`), generated "
           "from the commands themselves each time the site is built.", ""]

    def walk(command: click.Command, name: str, parent: click.Context | None) -> None:
        settings = {"terminal_width": 100, "max_content_width": 100,
                    **command.context_settings}  # `-h, --help` as the command has them
        ctx = click.Context(command, info_name=name.split()[-1], parent=parent, **settings)
        out.extend([f"## `{name}`", "", "```text", command.get_help(ctx), "```", ""])
        if isinstance(command, click.Group):
            for sub in command.list_commands(ctx):
                child = command.get_command(ctx, sub)
                if child is not None and not child.hidden:
                    walk(child, f"{name} {sub}", ctx)

    walk(cli, "hitab", None)
    return "\n".join(out)


#: Modules of the API page besides those the package re-exports from (hitab_dsl._EXPORTS).
API_MODULES = ["hitab_dsl.runtime.session", "hitab_dsl.worlds.config",
               "hitab_dsl.notebook.panel", "hitab_dsl.notebook.magic"]


def api_markdown() -> str:
    """The API page: the package's public names, by the module that defines them, then the
    modules the README and the notebooks use; mkdocstrings fills each ``:::`` block."""
    import hitab_dsl

    by_module: dict[str, list[str]] = {}
    for name, module in hitab_dsl._EXPORTS.items():
        by_module.setdefault(module, []).append(name)
    out = ["# Python API", "",
           "Generated from the docstrings when the site is built. `import hitab_dsl as hd` "
           "gives the names of the first sections (`hd.load_library`, `hd.show`...).", "",
           "::: hitab_dsl", "    options:", "      members: [load_ipython_extension]", ""]
    for module, names in by_module.items():
        out += [f"## `{module}`", "", f"::: {module}", "    options:",
                f"      members: [{', '.join(sorted(names))}]", "      show_root_heading: false",
                ""]
    for module in API_MODULES:
        out += [f"## `{module}`", "", f"::: {module}", "    options:",
                "      show_root_heading: false", ""]
    return "\n".join(out)



# ---- docstrings: the package writes them in reStructuredText, the site reads Markdown ----------

ROLE = re.compile(r":(?:func|class|mod|meth|data|attr|exc|obj):`~?([^`]+)`")
TABLE_RULE = re.compile(r"^\s*=+(?:\s+=+)+\s*$")


def markdown_docstring(text: str) -> str:
    """The few reStructuredText forms the package's docstrings use, as Markdown: roles
    (``:func:`x` `` -> `` `x` ``), literal blocks after ``::`` and simple tables (as code
    blocks, so their columns stay aligned)."""
    text = ROLE.sub(lambda m: f"`{m.group(1)}`", text)
    lines = text.split("\n")
    out: list[str] = []
    index = 0
    while index < len(lines):
        line = lines[index]
        if TABLE_RULE.match(line):  # a simple table: three rules (top, under the head, bottom)
            end, rules = index, 0
            while end < len(lines) and rules < 3:
                rules += bool(TABLE_RULE.match(lines[end]))
                end += 1
            out += ["```text", *lines[index:end], "```"]
            index = end
            continue
        if line.rstrip().endswith("::") and index + 1 < len(lines):
            out.append(line.rstrip()[:-1])  # "the API::" reads "the API:"
            block = index + 1
            while block < len(lines) and not lines[block].strip():
                block += 1
            indent = len(lines[block]) - len(lines[block].lstrip()) if block < len(lines) else 0
            end = block
            while end < len(lines) and (not lines[end].strip() or
                                        len(lines[end]) - len(lines[end].lstrip()) >= indent > 0):
                end += 1
            if indent > 0:
                while end > block and not lines[end - 1].strip():
                    end -= 1
                out += ["", "```", *(ln[indent:] for ln in lines[block:end]), "```", ""]
                index = end
                continue
            index += 1
            continue
        out.append(line)
        index += 1
    return "\n".join(out)


class RstDocstrings(griffe.Extension):
    """The griffe extension (mkdocs.yml) that gives mkdocstrings :func:`markdown_docstring`."""

    def on_package(self, *, pkg: griffe.Module, **kwargs: object) -> None:
        # Once the whole package is loaded: every object once (aliases are their targets').
        todo: list[griffe.Object] = [pkg]
        while todo:
            obj = todo.pop()
            if obj.docstring is not None:
                obj.docstring.value = markdown_docstring(obj.docstring.value)
            todo += [m for m in obj.members.values() if not m.is_alias]
